description: >
  Thesis ch. 3 (Table 3.1, Figs. 3.6a and 3.12) on {env}: expert (PPO on the true reward; also GT)
  -> L preference set (324 training trajectories, 52,326 oracle pairs; 60 + 60 held out) and the
  same trajectories labelled by a stochastic teacher (beta 1) -> Bradley-Terry rewards on the full
  and the causal feature view and on the stochastic labels, each fitted two ways and with 3 seeds
  (the thesis averages 3): "thesis" = the papers' loop (one Adam step per pair, raw inputs,
  reward-fit --schedule thesis) and "fast" = reward-fit's batched default (16 steps per epoch,
  standardised inputs) -> one PREF policy (PPO) per reward -> returns, success, EPIC to the true
  reward on the reward-learning and RL distributions, discriminator KL, saliency (seed 0) ->
  table.md with one row per (reward, mode), mean +- std over the seeds, the thesis' row beside.
  The 3 seeds of a step run at once (the thesis loop is sequential, one core per seed).
  Budget: {expert_steps} PPO steps for the expert, {steps} per PREF policy (thesis: 1M SAC steps
  for Reacher); 18 PREF policies in all. The thesis' Feeding row: --set env=hrirobust/FeedingStaticHuman-v0
  --set reward_lr=1e-3 --set reward_wd=1e-5; Itch: env=hrirobust/ItchScratchingStaticHuman-v0,
  reward_lr=1e-3, reward_wd=1e-3, expert_steps=3000000 (PPO needs 3M on the static-human itch) and
  rl_args="--set ppo.max_log_std_start=-1.5 --set ppo.max_log_std=-1.5" (docs/prefs.md). Partial
  observability (Fig. 3.13, Feeding without its food features): add a dataset, e.g. --set
  'datasets={{full: {{prefs: prefs-oracle, features: full}}, part: {{prefs: prefs-oracle, features:
  "full-without:foods_in_mouth,foods_on_floor,foods_hit_human,sum_food_mouth_vel"}}}}'.
vars:
  out: runs/causal-confusion
  env: hrirobust/Reacher-v0
  expert_steps: 1000000
  steps: 1000000
  seed: 0
  episodes: 100
  # Bradley-Terry fit (thesis: Reacher lr 1e-2 / wd 1e-4; Feeding 1e-3 / 1e-5; Itch 1e-3 / 1e-3)
  reward_lr: 1e-2
  reward_wd: 1e-4
  # extra policy-train options for the expert and every PREF policy (the same RL for GT and PREF),
  # e.g. --set "rl_args=--set ppo.max_log_std_start=-1.5 --set ppo.max_log_std=-1.5" to hold the
  # action log std, so the deterministic evaluation scores what training learned (used for Itch)
  rl_args: ""
  # the preference set's size (S, M, L or a number) and the reward's hidden layers: thesis §3.5's
  # model capacity (Fig. 3.10, Tables 3.3-3.4) is --set hidden=256,256,256 with --set size=S or L
  size: L
  hidden: 128,64
  # the rewards: which labels, which feature view, and how each is fitted (see the description)
  datasets:
    full: {prefs: prefs-oracle, features: full}
    causal: {prefs: prefs-oracle, features: causal}
    stochastic: {prefs: prefs-stochastic, features: full}
  modes: {thesis: --schedule thesis --inputs raw, fast: --schedule batched --inputs standardised}
steps:
  - name: expert
    run: hrirobust policy-train --env {env!q} --reward true --steps {expert_steps} --seed {seed} --fresh {rl_args} --out {out!q}/expert
    outs: ["{out}/expert"]

  - name: prefs-oracle
    run: hrirobust prefs-generate --env {env!q} --policy {out!q}/expert --size {size} --teacher oracle --seed {seed} --out {out!q}/prefs-oracle
    deps: [expert]
    outs: ["{out}/prefs-oracle"]
  # same seed, so the same trajectories: only the labels differ (Fig. 3.12)
  - name: prefs-stochastic
    run: hrirobust prefs-generate --env {env!q} --policy {out!q}/expert --size {size} --teacher stochastic --beta 1 --seed {seed} --out {out!q}/prefs-stochastic
    deps: [expert]
    outs: ["{out}/prefs-stochastic"]

  # one step per (dataset, mode): reward@full-thesis ... reward@stochastic-fast, then pref@..., eval@...
  - name: reward
    matrix: {data: "{datasets}", mode: "{modes}"}
    run: >-
      pids=""; for s in 0 1 2; do hrirobust reward-fit --prefs {out!q}/{item.data.prefs} --features {item.data.features} {item.mode} --hidden {hidden} --lr {reward_lr} --weight-decay {reward_wd} --patience 10 --max-epochs 100 --seed $s --out {out!q}/reward-{key}-s$s & pids="$pids $!"; done; for p in $pids; do wait $p || exit 1; done
    deps: ["{item.data.prefs}"]
    outs: ["{out}/reward-{key}-s0", "{out}/reward-{key}-s1", "{out}/reward-{key}-s2"]
  - name: pref
    matrix: {data: "{datasets}", mode: "{modes}"}
    run: >-
      pids=""; for s in 0 1 2; do hrirobust policy-train --env {env!q} --reward {out!q}/reward-{key}-s$s --steps {steps} --seed $s --fresh {rl_args} --out {out!q}/pref-{key}-s$s & pids="$pids $!"; done; for p in $pids; do wait $p || exit 1; done
    deps: ["reward@{key}"]
    outs: ["{out}/pref-{key}-s0", "{out}/pref-{key}-s1", "{out}/pref-{key}-s2"]
  - name: eval
    matrix: {data: "{datasets}", mode: "{modes}"}
    run: >-
      pids=""; for s in 0 1 2; do (
      hrirobust reward-eval returns --reward {out!q}/reward-{key}-s$s --trajectories {out!q}/pref-{key}-s$s --trajectories {out!q}/expert --episodes {episodes} --seed {seed} --out {out!q}/eval/{key}-s$s-returns &&
      hrirobust reward-eval epic --reward {out!q}/reward-{key}-s$s --reward true --coverage {out!q}/{item.data.prefs} --coverage {out!q}/pref-{key}-s$s --episodes {episodes} --seed {seed} --out {out!q}/eval/{key}-s$s-epic &&
      hrirobust reward-eval kl --reward {out!q}/reward-{key}-s$s --trajectories {out!q}/{item.data.prefs} --trajectories {out!q}/pref-{key}-s$s --episodes 50 --seed {seed} --out {out!q}/eval/{key}-s$s-kl ) & pids="$pids $!"; done;
      for p in $pids; do wait $p || exit 1; done &&
      hrirobust reward-eval saliency --reward {out!q}/reward-{key}-s0 --trajectories {out!q}/pref-{key}-s0 --episodes 1 --seed {seed} --out {out!q}/eval/{key}-s0-saliency
    deps: ["pref@{key}", expert, "{item.data.prefs}"]
    outs: ["{out}/eval/{key}-s0-returns", "{out}/eval/{key}-s0-epic", "{out}/eval/{key}-s0-kl",
           "{out}/eval/{key}-s1-returns", "{out}/eval/{key}-s1-epic", "{out}/eval/{key}-s1-kl",
           "{out}/eval/{key}-s2-returns", "{out}/eval/{key}-s2-epic", "{out}/eval/{key}-s2-kl", "{out}/eval/{key}-s0-saliency"]

  # one row per (reward, mode): mean +- std over the seeds; the thesis' row of this env beside
  - name: table
    run: hrirobust reward-table --eval {out!q}/eval --out {out!q}/table.md
    deps: [eval]
    outs: ["{out}/table.md"]
