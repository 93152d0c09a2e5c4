description: >
  Thesis ch. 3 §3.5, noise in stated preferences (Figs. 3.11b and 3.12, Tables 3.5-3.7) on {env}:
  expert (PPO on the true reward; also GT) -> per (teacher, size) a preference set of one seed, so
  that the sets of one size hold the same trajectories and only their labels differ (oracle;
  stochastic, beta 1; myopic, gamma 0.99; skip; mistakes, eps 0.1: thesis eq. 3.4; val and test
  labelled by the oracle) -> a Bradley-Terry reward per set, 3 seeds, fitted with {fit} (the
  thesis' loop by default: the schedule under which Table 3.1's rewards are fooled) -> one PREF
  policy (PPO) per reward -> returns, success, EPIC to the true reward on the reward-learning and
  RL distributions (Table 3.7's first column), discriminator KL (Table 3.6) -> table.md (one row
  per set, mean +- std over the seeds; the share of training labels against the oracle per set:
  Table 3.5; EPIC between the stochastic and the oracle reward of each seed on the reward-learning
  set and on both RL distributions: Table 3.7's off-diagonal) and fig312.png (test accuracy, PREF's
  true return and success per set: Fig. 3.12's shape). Thesis Table 3.5/3.6 use sizes M and L:
  --set 'sizes={{M: M, L: L}}'. Feeding (Table 3.7, with distractors = the full view):
  --set env=hrirobust/FeedingStaticHuman-v0 --set reward_lr=1e-3 --set reward_wd=1e-5
  --set skip_threshold=0.1. Budget: {expert_steps} PPO steps for the expert and {steps} per PREF
  policy (thesis: 1M SAC steps for Reacher, 1M PPO for Feeding); 30 PREF policies at the defaults.
vars:
  out: runs/noisy-teachers
  env: hrirobust/Reacher-v0
  expert_steps: 1000000
  steps: 1000000
  seed: 0
  episodes: 100
  # Bradley-Terry fit (thesis: Reacher lr 1e-2 / wd 1e-4; Feeding 1e-3 / 1e-5)
  reward_lr: 1e-2
  reward_wd: 1e-4
  fit: --schedule thesis --inputs raw
  # skip a pair when both true returns are at or below this fraction of the mean true return:
  # Reacher's returns are negative, so 1.5 skips only the worst pairs (docs/prefs.md, "Teachers")
  skip_threshold: 1.5
  rl_args: ""
  teachers:
    oracle: --teacher oracle
    stochastic: --teacher stochastic --beta 1
    myopic: --teacher myopic --gamma 0.99
    skip: --teacher skip --skip-threshold {skip_threshold}
    mistakes: --teacher mistakes --mistake-eps 0.1
  sizes: {S: S, L: L}
steps:
  - name: expert
    run: hrirobust policy-train --env {env!q} --reward true --steps {expert_steps} --seed {seed} --fresh {rl_args} --out {out!q}/expert
    outs: ["{out}/expert"]

  # one seed for every set: the trajectories of a size are the same, only the labels differ
  - name: prefs
    matrix: {teacher: "{teachers}", size: "{sizes}"}
    run: hrirobust prefs-generate --env {env!q} --policy {out!q}/expert --size {item.size} {item.teacher} --seed {seed} --out {out!q}/prefs-{key}
    deps: [expert]
    outs: ["{out}/prefs-{key}"]

  - name: reward
    matrix: {teacher: "{teachers}", size: "{sizes}"}
    run: >-
      pids=""; for s in 0 1 2; do hrirobust reward-fit --prefs {out!q}/prefs-{key} --features full {fit} --hidden 128,64 --lr {reward_lr} --weight-decay {reward_wd} --patience 10 --max-epochs 100 --seed $s --out {out!q}/reward-{key}-s$s & pids="$pids $!"; done; for p in $pids; do wait $p || exit 1; done
    deps: ["prefs@{key}"]
    outs: ["{out}/reward-{key}-s0", "{out}/reward-{key}-s1", "{out}/reward-{key}-s2"]
  - name: pref
    matrix: {teacher: "{teachers}", size: "{sizes}"}
    run: >-
      pids=""; for s in 0 1 2; do hrirobust policy-train --env {env!q} --reward {out!q}/reward-{key}-s$s --steps {steps} --seed $s --fresh {rl_args} --out {out!q}/pref-{key}-s$s & pids="$pids $!"; done; for p in $pids; do wait $p || exit 1; done
    deps: ["reward@{key}"]
    outs: ["{out}/pref-{key}-s0", "{out}/pref-{key}-s1", "{out}/pref-{key}-s2"]
  - name: eval
    matrix: {teacher: "{teachers}", size: "{sizes}"}
    run: >-
      pids=""; for s in 0 1 2; do (
      hrirobust reward-eval returns --reward {out!q}/reward-{key}-s$s --trajectories {out!q}/pref-{key}-s$s --trajectories {out!q}/expert --episodes {episodes} --seed {seed} --out {out!q}/eval/{key}-s$s-returns &&
      hrirobust reward-eval epic --reward {out!q}/reward-{key}-s$s --reward true --coverage {out!q}/prefs-{key} --coverage {out!q}/pref-{key}-s$s --episodes {episodes} --seed {seed} --out {out!q}/eval/{key}-s$s-epic &&
      hrirobust reward-eval kl --reward {out!q}/reward-{key}-s$s --trajectories {out!q}/prefs-{key} --trajectories {out!q}/pref-{key}-s$s --episodes 50 --seed {seed} --out {out!q}/eval/{key}-s$s-kl ) & pids="$pids $!"; done;
      for p in $pids; do wait $p || exit 1; done
    deps: ["pref@{key}", expert, "prefs@{key}"]
    outs: ["{out}/eval/{key}-s0-returns", "{out}/eval/{key}-s0-epic", "{out}/eval/{key}-s0-kl",
           "{out}/eval/{key}-s1-returns", "{out}/eval/{key}-s1-epic", "{out}/eval/{key}-s1-kl",
           "{out}/eval/{key}-s2-returns", "{out}/eval/{key}-s2-epic", "{out}/eval/{key}-s2-kl"]

  # Table 3.7's off-diagonal: the stochastic reward against the oracle one, seed by seed, on the
  # reward-learning set and on the RL distribution of each
  - name: epic-pair
    foreach: "{sizes}"
    run: >-
      pids=""; for s in 0 1 2; do hrirobust reward-eval epic --reward {out!q}/reward-stochastic-{key}-s$s --reward {out!q}/reward-oracle-{key}-s$s --coverage {out!q}/prefs-oracle-{key} --coverage {out!q}/pref-stochastic-{key}-s$s --coverage {out!q}/pref-oracle-{key}-s$s --episodes {episodes} --seed {seed} --out {out!q}/eval/stochastic-vs-oracle-{key}-s$s-epic & pids="$pids $!"; done; for p in $pids; do wait $p || exit 1; done
    deps: ["pref@stochastic-{key}", "pref@oracle-{key}", "prefs@oracle-{key}"]
    outs: ["{out}/eval/stochastic-vs-oracle-{key}-s0-epic", "{out}/eval/stochastic-vs-oracle-{key}-s1-epic",
           "{out}/eval/stochastic-vs-oracle-{key}-s2-epic"]

  - name: table
    run: hrirobust reward-table --eval {out!q}/eval --plot {out!q}/fig312.png --out {out!q}/table.md
    deps: [eval, epic-pair]
    outs: ["{out}/table.md", "{out}/fig312.png"]
