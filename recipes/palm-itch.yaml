description: >
  Thesis ch. 5, Table 5.1 (itch scratching columns) and Figs. 5.8-5.9: the 48-member itch
  population of §5.4 (12 humans in each of the four arm portions, q1-q3 train, q4 held out;
  D1: itch on the lateral line, c_p 3; D2: --set itch_mode=around --set human_start=present (each
  human starts in the posture that turns its itch to the robot; from home or from it, 36-46 of 48
  experts miss the 0.95 gate, docs/palm.md); D3: D2's and --set penalties="3.0, 3.5, 4.0" --set
  pop_seeds="0, 1" --set per_region=2) -> PALM, ablations and baselines as in palm-reacher.yaml,
  {steps} PPO steps each, 3 seeds -> table.md and latent-*.png. The robot does not observe the
  itch; each member's co-optimised expert did, and is queried with its observation rebuilt from
  the itch position (hrirobust.palm.train.expert_obs). Reduced budget: --set steps=100000 --set
  episodes=5 --set num_envs=16. Reuse a population built before: --set pop_from=DIR.
vars:
  out: runs/palm-itch
  itch_mode: line
  human_start: home  # or present: the posture that turns the itch to the robot (envs.assistive.itch_posture)
  episode_steps: 100  # thesis §5.4 (200 until 2026-12-25, docs/assistive.md's population)
  per_region: 12
  penalties: "3.0"
  pop_seeds: "0"
  # docs/assistive.md's population: a 2 M-step base pair, 120 k steps a member, log std held at -1.5
  pop_base_steps: 2000000
  pop_steps: 120000
  pop_log_std: -1.5
  pop_eval_episodes: 100
  pop_jobs: 2
  # expert: the better of the co-optimised robot and the scripted scratcher; below min_success: marked
  expert: best
  min_success: 0.95
  retries: 2
  pop_from: ""  # a population built before, copied to {out}/pop instead of co-optimised again
  steps: 300000
  num_envs: 32
  episodes: 10
  adapt_episodes: 25
  adapt_steps: 5
  adapt_lr: 1e-4
  title: itch
  # mean actions (as palm-reacher.yaml; the experts scratch with them, their log std held at -1.5):
  # sampling scored learners on noise (docs/palm.md); --set eval_actions=--sample samples both
  eval_actions: ""
  # more palm-train options for every training. The learner's log std is held as the population's
  # (-1.5) by default (docs/palm.md); --set "train_args=--set learner_log_std=free" leaves it to PPO
  train_args: ""
  # palm-train's options for each model: PALM, its ablations (thesis §5.4) and the baselines
  models: {palm: --method palm --ablation none, palm-no-pred: --method palm --ablation no-pred,
    palm-no-kl: --method palm --ablation no-kl, palm-frozen: --method palm --ablation frozen,
    rma-param: --method rma-param --ablation none, rma-onehot: --method rma-onehot --ablation none,
    mlp: --method mlp --ablation none, rnn: --method rnn --ablation none,
    lili: --method lili --ablation none, rili: --method rili --ablation none}
  others: [palm-no-pred, palm-no-kl, palm-frozen, rma-param, rma-onehot, mlp, rnn, lili, rili]  # all but PALM (eval-palm adapts)
  seeds: {s0: 0, s1: 1, s2: 2}
steps:
  - name: population
    run: >-
      mkdir -p {out!q} && printf '%s\n' 'env: hrirobust/ItchScratching-v0' 'env_kwargs:' '  max_episode_steps: {episode_steps}'
      '  human_start: {human_start}'
      'penalties: [{penalties}]' 'seeds: [{pop_seeds}]' 'itch: {{mode: {itch_mode}, per_region: {per_region}, regions: [q1, q2, q3, q4]}}'
      'splits: {{train: [q1, q2, q3], test: [q4]}}' > {out!q}/pop.yaml &&
      if [ -n {pop_from!q} ]; then
      hrirobust inspect {pop_from!q} --format json > /dev/null && rm -rf {out!q}/pop.tmp &&
      cp -r {pop_from!q} {out!q}/pop.tmp && rm -rf {out!q}/pop && mv {out!q}/pop.tmp {out!q}/pop;
      else
      hrirobust human-cooptimize --population {out!q}/pop.yaml --base-steps {pop_base_steps} --steps {pop_steps}
      --num-envs 16 --set ppo.n_steps=200 --set ppo.minibatch_size=512 --set ppo.hidden=64,64
      --set ppo.max_log_std_start={pop_log_std} --set ppo.max_log_std={pop_log_std}
      --eval-episodes {pop_eval_episodes} --expert {expert} --min-success {min_success} --retries {retries}
      --set on_fail=mark --jobs {pop_jobs} --format json --out {out!q}/pop; fi
    outs: ["{out}/pop.yaml", "{out}/pop"]
  - name: train
    matrix:
      model: {models}
      seed: {seeds}
    run: >-
      hrirobust palm-train --population {out!q}/pop {item.model}
      --steps {steps} --num-envs {num_envs} --seed {item.seed} {train_args} --format json --out {out!q}/models/{key}
    deps: [population]
    outs: ["{out}/models/{key}"]
  - name: eval-palm
    foreach: {seeds}
    run: >-
      hrirobust palm-eval --model {out!q}/models/palm-{key} --population {out!q}/pop --split train --episodes {episodes} {eval_actions} --seed {item} --format json --out {out!q}/eval/palm-{key}-id.json &&
      hrirobust palm-eval --model {out!q}/models/palm-{key} --population {out!q}/pop --split test --episodes {episodes} {eval_actions} --seed {item} --format json --out {out!q}/eval/palm-{key}-ood.json &&
      hrirobust palm-eval --model {out!q}/models/palm-{key} --population {out!q}/pop --split test --adapt --adapt-episodes {adapt_episodes} --adapt-steps {adapt_steps} --adapt-lr {adapt_lr} --episodes {episodes} {eval_actions} --seed {item} --format json --out {out!q}/eval/palm+adapt-{key}-ood.json
    deps: ["train@palm-{key}"]
    outs: ["{out}/eval/palm-{key}-id.json", "{out}/eval/palm-{key}-ood.json", "{out}/eval/palm+adapt-{key}-ood.json"]
  - name: eval
    matrix:
      model: {others}
      seed: {seeds}
    run: >-
      hrirobust palm-eval --model {out!q}/models/{key} --population {out!q}/pop --split train --episodes {episodes} {eval_actions} --seed {item.seed} --format json --out {out!q}/eval/{key}-id.json &&
      hrirobust palm-eval --model {out!q}/models/{key} --population {out!q}/pop --split test --episodes {episodes} {eval_actions} --seed {item.seed} --format json --out {out!q}/eval/{key}-ood.json
    deps: ["train@{key}"]
    outs: ["{out}/eval/{key}-id.json", "{out}/eval/{key}-ood.json"]
  - name: table
    run: >-
      hrirobust palm-table --eval {out!q}/eval --title {title!q} --out {out!q}/table.md &&
      hrirobust palm-table --eval {out!q}/eval --title {title!q} --format json --out {out!q}/table.json
    deps: [eval-palm, eval]
    outs: ["{out}/table.md", "{out}/table.json"]
  - name: latent
    foreach: {others}
    run: >-
      hrirobust palm-plot --eval {out!q}/eval/{item}-s0-id.json --eval {out!q}/eval/{item}-s0-ood.json
      --title {item} --out {out!q}/latent-{item}.png
    deps: ["eval@{item}-s0"]
    outs: ["{out}/latent-{item}.png"]
  - name: latent-palm
    run: >-
      hrirobust palm-plot --eval {out!q}/eval/palm-s0-id.json --eval {out!q}/eval/palm-s0-ood.json
      --title palm --out {out!q}/latent-palm.png
    deps: [eval-palm@s0]
    outs: ["{out}/latent-palm.png"]
  - name: latent-palm-adapt
    run: >-
      hrirobust palm-plot --eval {out!q}/eval/palm-s0-id.json --eval {out!q}/eval/palm+adapt-s0-ood.json
      --title palm+adapt --out {out!q}/latent-palm+adapt.png
    deps: [eval-palm@s0]
    outs: ["{out}/latent-palm+adapt.png"]
