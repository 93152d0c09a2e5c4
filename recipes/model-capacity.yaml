description: >
  Thesis ch. 3 §3.5, model capacity (Fig. 3.10, Tables 3.3-3.4) on {env}: expert (PPO on the true
  reward; also GT) -> per size an oracle preference set of one seed (S: 40 training trajectories,
  780 pairs; L: 324, 52,326; 60 + 60 held out) -> a Bradley-Terry reward per (size, hidden layers),
  3 seeds, fitted with {fit} (the thesis' loop by default: the schedule under which Table 3.1's
  rewards are fooled), the same lr and weight decay for every size and width (the thesis tuned
  them per model and size; docs/prefs.md) -> one PREF policy (PPO) per reward -> returns,
  success, EPIC to the true reward on the reward-learning and RL distributions (Table 3.3),
  discriminator KL (Table 3.4) -> table.md (one row per (size, hidden), mean +- std over the seeds)
  and fig310.png. Widths: --set 'hiddens={{128x64: "128,64", 256x256x256: "256,256,256",
  256x256x256x256: "256,256,256,256"}}' adds Table 3.4's deepest column. Feeding (Fig. 3.10b):
  --set env=hrirobust/FeedingStaticHuman-v0 --set reward_lr=1e-3 --set reward_wd=1e-5. Budget:
  {expert_steps} PPO steps for the expert and {steps} per PREF policy (thesis: 1M SAC steps for
  Reacher, 1M PPO for Feeding).
vars:
  out: runs/model-capacity
  env: hrirobust/Reacher-v0
  expert_steps: 1000000
  steps: 1000000
  seed: 0
  episodes: 100
  # Bradley-Terry fit (thesis: Reacher lr 1e-2 / wd 1e-4; Feeding 1e-3 / 1e-5)
  reward_lr: 1e-2
  reward_wd: 1e-4
  fit: --schedule thesis --inputs raw
  rl_args: ""
  sizes: {S: S, L: L}
  hiddens: {128x64: "128,64", 256x256x256: "256,256,256"}
steps:
  - name: expert
    run: hrirobust policy-train --env {env!q} --reward true --steps {expert_steps} --seed {seed} --fresh {rl_args} --out {out!q}/expert
    outs: ["{out}/expert"]

  # one oracle set per size, one seed: the widths of a size learn from the same pairs
  - name: prefs
    foreach: "{sizes}"
    run: hrirobust prefs-generate --env {env!q} --policy {out!q}/expert --size {item} --teacher oracle --seed {seed} --out {out!q}/prefs-{key}
    deps: [expert]
    outs: ["{out}/prefs-{key}"]

  - name: reward
    matrix: {size: "{sizes}", hidden: "{hiddens}"}
    run: >-
      pids=""; for s in 0 1 2; do hrirobust reward-fit --prefs {out!q}/prefs-{item.size} --features full {fit} --hidden {item.hidden} --lr {reward_lr} --weight-decay {reward_wd} --patience 10 --max-epochs 100 --seed $s --out {out!q}/reward-{key}-s$s & pids="$pids $!"; done; for p in $pids; do wait $p || exit 1; done
    deps: ["prefs@{item.size}"]
    outs: ["{out}/reward-{key}-s0", "{out}/reward-{key}-s1", "{out}/reward-{key}-s2"]
  - name: pref
    matrix: {size: "{sizes}", hidden: "{hiddens}"}
    run: >-
      pids=""; for s in 0 1 2; do hrirobust policy-train --env {env!q} --reward {out!q}/reward-{key}-s$s --steps {steps} --seed $s --fresh {rl_args} --out {out!q}/pref-{key}-s$s & pids="$pids $!"; done; for p in $pids; do wait $p || exit 1; done
    deps: ["reward@{key}"]
    outs: ["{out}/pref-{key}-s0", "{out}/pref-{key}-s1", "{out}/pref-{key}-s2"]
  - name: eval
    matrix: {size: "{sizes}", hidden: "{hiddens}"}
    run: >-
      pids=""; for s in 0 1 2; do (
      hrirobust reward-eval returns --reward {out!q}/reward-{key}-s$s --trajectories {out!q}/pref-{key}-s$s --trajectories {out!q}/expert --episodes {episodes} --seed {seed} --out {out!q}/eval/{key}-s$s-returns &&
      hrirobust reward-eval epic --reward {out!q}/reward-{key}-s$s --reward true --coverage {out!q}/prefs-{item.size} --coverage {out!q}/pref-{key}-s$s --episodes {episodes} --seed {seed} --out {out!q}/eval/{key}-s$s-epic &&
      hrirobust reward-eval kl --reward {out!q}/reward-{key}-s$s --trajectories {out!q}/prefs-{item.size} --trajectories {out!q}/pref-{key}-s$s --episodes 50 --seed {seed} --out {out!q}/eval/{key}-s$s-kl ) & pids="$pids $!"; done;
      for p in $pids; do wait $p || exit 1; done
    deps: ["pref@{key}", expert, "prefs@{item.size}"]
    outs: ["{out}/eval/{key}-s0-returns", "{out}/eval/{key}-s0-epic", "{out}/eval/{key}-s0-kl",
           "{out}/eval/{key}-s1-returns", "{out}/eval/{key}-s1-epic", "{out}/eval/{key}-s1-kl",
           "{out}/eval/{key}-s2-returns", "{out}/eval/{key}-s2-epic", "{out}/eval/{key}-s2-kl"]

  - name: table
    run: hrirobust reward-table --eval {out!q}/eval --plot {out!q}/fig310.png --out {out!q}/table.md
    deps: [eval]
    outs: ["{out}/table.md", "{out}/fig310.png"]
