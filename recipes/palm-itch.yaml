description: >
  Thesis ch. 5, Table 5.1 (itch scratching columns) and Figs. 5.8-5.9: the 48-member itch
  population of §5.4 (12 humans in each of the four arm portions, q1-q3 train, q4 held out;
  D1: itch on the lateral line, c_p 3; D2: --set itch_mode=around; D3: --set itch_mode=around
  --set penalties="3.0, 3.5, 4.0" --set pop_seeds="0, 1" --set per_region=2) -> PALM, ablations and
  baselines as in palm-reacher.yaml, {steps} PPO steps each, 3 seeds -> table.md and latent-*.png.
  The robot does not observe the itch; each member's co-optimised expert did, and is queried with
  its observation rebuilt from the itch position (hrirobust.palm.train.expert_obs).
  Reduced budget: --set steps=100000 --set episodes=5 --set num_envs=16. Reuse a population built
  before: --set pop_from=DIR (copied, not co-optimised again).
vars:
  out: runs/palm-itch
  itch_mode: line
  per_region: 12
  penalties: "3.0"
  pop_seeds: "0"
  # the population as docs/assistive.md measured it (48 members, one call, 53 min on 2 cores; every
  # member 0.96-1.00 with mean actions): a shared 2 M-step base pair, 120 k steps per member, both
  # agents' action log std held at -1.5
  pop_base_steps: 2000000
  pop_steps: 120000
  pop_log_std: -1.5
  pop_eval_episodes: 100
  pop_jobs: 2
  # a population built before (a human-cooptimize artifact, e.g. of this recipe's spec): copied to
  # {out}/pop instead of co-optimising again (the 48-member one takes ~54 min on 2 cores)
  pop_from: ""
  steps: 300000
  num_envs: 32
  episodes: 10
  adapt_episodes: 25
  adapt_steps: 5
  adapt_lr: 1e-4
  title: itch
  # mean actions (as palm-reacher.yaml): the population's experts scratch with them (success
  # 0.99-1.00, their action log std held at -1.5), while a PALM learner's std is not held, so
  # sampling scored learners on noise (docs/palm.md); --set eval_actions=--sample samples both
  eval_actions: ""
  # more palm-train options for every training, e.g. the population's log-std ceiling for the
  # learner too: --set "train_args=--set ppo.max_log_std_start=-1.5 --set ppo.max_log_std=-1.5"
  # (docs/palm.md: at 100 k steps it takes PALM's success from 0.00 to 0.43 in distribution)
  train_args: ""
steps:
  - name: population
    run: >-
      mkdir -p {out!q} &&
      printf '%s\n' 'env: hrirobust/ItchScratching-v0' 'env_kwargs: {{max_episode_steps: 200}}'
      'penalties: [{penalties}]' 'seeds: [{pop_seeds}]'
      'itch: {{mode: {itch_mode}, per_region: {per_region}, regions: [q1, q2, q3, q4]}}'
      'splits: {{train: [q1, q2, q3], test: [q4]}}' > {out!q}/pop.yaml &&
      if [ -n {pop_from!q} ]; then
      hrirobust inspect {pop_from!q} --format json > /dev/null && rm -rf {out!q}/pop.tmp &&
      cp -r {pop_from!q} {out!q}/pop.tmp && rm -rf {out!q}/pop && mv {out!q}/pop.tmp {out!q}/pop;
      else
      hrirobust human-cooptimize --population {out!q}/pop.yaml --base-steps {pop_base_steps} --steps {pop_steps}
      --num-envs 16 --set ppo.n_steps=200 --set ppo.minibatch_size=512 --set ppo.hidden=64,64
      --set ppo.max_log_std_start={pop_log_std} --set ppo.max_log_std={pop_log_std}
      --eval-episodes {pop_eval_episodes} --jobs {pop_jobs} --format json --out {out!q}/pop;
      fi
    outs: ["{out}/pop.yaml", "{out}/pop"]
  - name: train-palm-s0
    run: >-
      hrirobust palm-train --population {out!q}/pop --method palm --ablation none
      --steps {steps} --num-envs {num_envs} --seed 0 {train_args} --format json --out {out!q}/models/palm-s0
    deps: [population]
    outs: ["{out}/models/palm-s0"]
  - name: eval-palm-s0
    run: >-
      hrirobust palm-eval --model {out!q}/models/palm-s0 --population {out!q}/pop --split train --episodes {episodes} {eval_actions} --seed 0 --format json --out {out!q}/eval/palm-s0-id.json &&
      hrirobust palm-eval --model {out!q}/models/palm-s0 --population {out!q}/pop --split test --episodes {episodes} {eval_actions} --seed 0 --format json --out {out!q}/eval/palm-s0-ood.json &&
      hrirobust palm-eval --model {out!q}/models/palm-s0 --population {out!q}/pop --split test --adapt --adapt-episodes {adapt_episodes} --adapt-steps {adapt_steps} --adapt-lr {adapt_lr} --episodes {episodes} {eval_actions} --seed 0 --format json --out {out!q}/eval/palm+adapt-s0-ood.json
    deps: [train-palm-s0]
    outs: ["{out}/eval/palm-s0-id.json", "{out}/eval/palm-s0-ood.json", "{out}/eval/palm+adapt-s0-ood.json"]
  - name: train-palm-no-pred-s0
    run: >-
      hrirobust palm-train --population {out!q}/pop --method palm --ablation no-pred
      --steps {steps} --num-envs {num_envs} --seed 0 {train_args} --format json --out {out!q}/models/palm-no-pred-s0
    deps: [population]
    outs: ["{out}/models/palm-no-pred-s0"]
  - name: eval-palm-no-pred-s0
    run: >-
      hrirobust palm-eval --model {out!q}/models/palm-no-pred-s0 --population {out!q}/pop --split train --episodes {episodes} {eval_actions} --seed 0 --format json --out {out!q}/eval/palm-no-pred-s0-id.json &&
      hrirobust palm-eval --model {out!q}/models/palm-no-pred-s0 --population {out!q}/pop --split test --episodes {episodes} {eval_actions} --seed 0 --format json --out {out!q}/eval/palm-no-pred-s0-ood.json
    deps: [train-palm-no-pred-s0]
    outs: ["{out}/eval/palm-no-pred-s0-id.json", "{out}/eval/palm-no-pred-s0-ood.json"]
  - name: train-palm-no-kl-s0
    run: >-
      hrirobust palm-train --population {out!q}/pop --method palm --ablation no-kl
      --steps {steps} --num-envs {num_envs} --seed 0 {train_args} --format json --out {out!q}/models/palm-no-kl-s0
    deps: [population]
    outs: ["{out}/models/palm-no-kl-s0"]
  - name: eval-palm-no-kl-s0
    run: >-
      hrirobust palm-eval --model {out!q}/models/palm-no-kl-s0 --population {out!q}/pop --split train --episodes {episodes} {eval_actions} --seed 0 --format json --out {out!q}/eval/palm-no-kl-s0-id.json &&
      hrirobust palm-eval --model {out!q}/models/palm-no-kl-s0 --population {out!q}/pop --split test --episodes {episodes} {eval_actions} --seed 0 --format json --out {out!q}/eval/palm-no-kl-s0-ood.json
    deps: [train-palm-no-kl-s0]
    outs: ["{out}/eval/palm-no-kl-s0-id.json", "{out}/eval/palm-no-kl-s0-ood.json"]
  - name: train-palm-frozen-s0
    run: >-
      hrirobust palm-train --population {out!q}/pop --method palm --ablation frozen
      --steps {steps} --num-envs {num_envs} --seed 0 {train_args} --format json --out {out!q}/models/palm-frozen-s0
    deps: [population]
    outs: ["{out}/models/palm-frozen-s0"]
  - name: eval-palm-frozen-s0
    run: >-
      hrirobust palm-eval --model {out!q}/models/palm-frozen-s0 --population {out!q}/pop --split train --episodes {episodes} {eval_actions} --seed 0 --format json --out {out!q}/eval/palm-frozen-s0-id.json &&
      hrirobust palm-eval --model {out!q}/models/palm-frozen-s0 --population {out!q}/pop --split test --episodes {episodes} {eval_actions} --seed 0 --format json --out {out!q}/eval/palm-frozen-s0-ood.json
    deps: [train-palm-frozen-s0]
    outs: ["{out}/eval/palm-frozen-s0-id.json", "{out}/eval/palm-frozen-s0-ood.json"]
  - name: train-rma-param-s0
    run: >-
      hrirobust palm-train --population {out!q}/pop --method rma-param --ablation none
      --steps {steps} --num-envs {num_envs} --seed 0 {train_args} --format json --out {out!q}/models/rma-param-s0
    deps: [population]
    outs: ["{out}/models/rma-param-s0"]
  - name: eval-rma-param-s0
    run: >-
      hrirobust palm-eval --model {out!q}/models/rma-param-s0 --population {out!q}/pop --split train --episodes {episodes} {eval_actions} --seed 0 --format json --out {out!q}/eval/rma-param-s0-id.json &&
      hrirobust palm-eval --model {out!q}/models/rma-param-s0 --population {out!q}/pop --split test --episodes {episodes} {eval_actions} --seed 0 --format json --out {out!q}/eval/rma-param-s0-ood.json
    deps: [train-rma-param-s0]
    outs: ["{out}/eval/rma-param-s0-id.json", "{out}/eval/rma-param-s0-ood.json"]
  - name: train-rma-onehot-s0
    run: >-
      hrirobust palm-train --population {out!q}/pop --method rma-onehot --ablation none
      --steps {steps} --num-envs {num_envs} --seed 0 {train_args} --format json --out {out!q}/models/rma-onehot-s0
    deps: [population]
    outs: ["{out}/models/rma-onehot-s0"]
  - name: eval-rma-onehot-s0
    run: >-
      hrirobust palm-eval --model {out!q}/models/rma-onehot-s0 --population {out!q}/pop --split train --episodes {episodes} {eval_actions} --seed 0 --format json --out {out!q}/eval/rma-onehot-s0-id.json &&
      hrirobust palm-eval --model {out!q}/models/rma-onehot-s0 --population {out!q}/pop --split test --episodes {episodes} {eval_actions} --seed 0 --format json --out {out!q}/eval/rma-onehot-s0-ood.json
    deps: [train-rma-onehot-s0]
    outs: ["{out}/eval/rma-onehot-s0-id.json", "{out}/eval/rma-onehot-s0-ood.json"]
  - name: train-mlp-s0
    run: >-
      hrirobust palm-train --population {out!q}/pop --method mlp --ablation none
      --steps {steps} --num-envs {num_envs} --seed 0 {train_args} --format json --out {out!q}/models/mlp-s0
    deps: [population]
    outs: ["{out}/models/mlp-s0"]
  - name: eval-mlp-s0
    run: >-
      hrirobust palm-eval --model {out!q}/models/mlp-s0 --population {out!q}/pop --split train --episodes {episodes} {eval_actions} --seed 0 --format json --out {out!q}/eval/mlp-s0-id.json &&
      hrirobust palm-eval --model {out!q}/models/mlp-s0 --population {out!q}/pop --split test --episodes {episodes} {eval_actions} --seed 0 --format json --out {out!q}/eval/mlp-s0-ood.json
    deps: [train-mlp-s0]
    outs: ["{out}/eval/mlp-s0-id.json", "{out}/eval/mlp-s0-ood.json"]
  - name: train-rnn-s0
    run: >-
      hrirobust palm-train --population {out!q}/pop --method rnn --ablation none
      --steps {steps} --num-envs {num_envs} --seed 0 {train_args} --format json --out {out!q}/models/rnn-s0
    deps: [population]
    outs: ["{out}/models/rnn-s0"]
  - name: eval-rnn-s0
    run: >-
      hrirobust palm-eval --model {out!q}/models/rnn-s0 --population {out!q}/pop --split train --episodes {episodes} {eval_actions} --seed 0 --format json --out {out!q}/eval/rnn-s0-id.json &&
      hrirobust palm-eval --model {out!q}/models/rnn-s0 --population {out!q}/pop --split test --episodes {episodes} {eval_actions} --seed 0 --format json --out {out!q}/eval/rnn-s0-ood.json
    deps: [train-rnn-s0]
    outs: ["{out}/eval/rnn-s0-id.json", "{out}/eval/rnn-s0-ood.json"]
  - name: train-lili-s0
    run: >-
      hrirobust palm-train --population {out!q}/pop --method lili --ablation none
      --steps {steps} --num-envs {num_envs} --seed 0 {train_args} --format json --out {out!q}/models/lili-s0
    deps: [population]
    outs: ["{out}/models/lili-s0"]
  - name: eval-lili-s0
    run: >-
      hrirobust palm-eval --model {out!q}/models/lili-s0 --population {out!q}/pop --split train --episodes {episodes} {eval_actions} --seed 0 --format json --out {out!q}/eval/lili-s0-id.json &&
      hrirobust palm-eval --model {out!q}/models/lili-s0 --population {out!q}/pop --split test --episodes {episodes} {eval_actions} --seed 0 --format json --out {out!q}/eval/lili-s0-ood.json
    deps: [train-lili-s0]
    outs: ["{out}/eval/lili-s0-id.json", "{out}/eval/lili-s0-ood.json"]
  - name: train-rili-s0
    run: >-
      hrirobust palm-train --population {out!q}/pop --method rili --ablation none
      --steps {steps} --num-envs {num_envs} --seed 0 {train_args} --format json --out {out!q}/models/rili-s0
    deps: [population]
    outs: ["{out}/models/rili-s0"]
  - name: eval-rili-s0
    run: >-
      hrirobust palm-eval --model {out!q}/models/rili-s0 --population {out!q}/pop --split train --episodes {episodes} {eval_actions} --seed 0 --format json --out {out!q}/eval/rili-s0-id.json &&
      hrirobust palm-eval --model {out!q}/models/rili-s0 --population {out!q}/pop --split test --episodes {episodes} {eval_actions} --seed 0 --format json --out {out!q}/eval/rili-s0-ood.json
    deps: [train-rili-s0]
    outs: ["{out}/eval/rili-s0-id.json", "{out}/eval/rili-s0-ood.json"]
  - name: train-palm-s1
    run: >-
      hrirobust palm-train --population {out!q}/pop --method palm --ablation none
      --steps {steps} --num-envs {num_envs} --seed 1 {train_args} --format json --out {out!q}/models/palm-s1
    deps: [population]
    outs: ["{out}/models/palm-s1"]
  - name: eval-palm-s1
    run: >-
      hrirobust palm-eval --model {out!q}/models/palm-s1 --population {out!q}/pop --split train --episodes {episodes} {eval_actions} --seed 1 --format json --out {out!q}/eval/palm-s1-id.json &&
      hrirobust palm-eval --model {out!q}/models/palm-s1 --population {out!q}/pop --split test --episodes {episodes} {eval_actions} --seed 1 --format json --out {out!q}/eval/palm-s1-ood.json &&
      hrirobust palm-eval --model {out!q}/models/palm-s1 --population {out!q}/pop --split test --adapt --adapt-episodes {adapt_episodes} --adapt-steps {adapt_steps} --adapt-lr {adapt_lr} --episodes {episodes} {eval_actions} --seed 1 --format json --out {out!q}/eval/palm+adapt-s1-ood.json
    deps: [train-palm-s1]
    outs: ["{out}/eval/palm-s1-id.json", "{out}/eval/palm-s1-ood.json", "{out}/eval/palm+adapt-s1-ood.json"]
  - name: train-palm-no-pred-s1
    run: >-
      hrirobust palm-train --population {out!q}/pop --method palm --ablation no-pred
      --steps {steps} --num-envs {num_envs} --seed 1 {train_args} --format json --out {out!q}/models/palm-no-pred-s1
    deps: [population]
    outs: ["{out}/models/palm-no-pred-s1"]
  - name: eval-palm-no-pred-s1
    run: >-
      hrirobust palm-eval --model {out!q}/models/palm-no-pred-s1 --population {out!q}/pop --split train --episodes {episodes} {eval_actions} --seed 1 --format json --out {out!q}/eval/palm-no-pred-s1-id.json &&
      hrirobust palm-eval --model {out!q}/models/palm-no-pred-s1 --population {out!q}/pop --split test --episodes {episodes} {eval_actions} --seed 1 --format json --out {out!q}/eval/palm-no-pred-s1-ood.json
    deps: [train-palm-no-pred-s1]
    outs: ["{out}/eval/palm-no-pred-s1-id.json", "{out}/eval/palm-no-pred-s1-ood.json"]
  - name: train-palm-no-kl-s1
    run: >-
      hrirobust palm-train --population {out!q}/pop --method palm --ablation no-kl
      --steps {steps} --num-envs {num_envs} --seed 1 {train_args} --format json --out {out!q}/models/palm-no-kl-s1
    deps: [population]
    outs: ["{out}/models/palm-no-kl-s1"]
  - name: eval-palm-no-kl-s1
    run: >-
      hrirobust palm-eval --model {out!q}/models/palm-no-kl-s1 --population {out!q}/pop --split train --episodes {episodes} {eval_actions} --seed 1 --format json --out {out!q}/eval/palm-no-kl-s1-id.json &&
      hrirobust palm-eval --model {out!q}/models/palm-no-kl-s1 --population {out!q}/pop --split test --episodes {episodes} {eval_actions} --seed 1 --format json --out {out!q}/eval/palm-no-kl-s1-ood.json
    deps: [train-palm-no-kl-s1]
    outs: ["{out}/eval/palm-no-kl-s1-id.json", "{out}/eval/palm-no-kl-s1-ood.json"]
  - name: train-palm-frozen-s1
    run: >-
      hrirobust palm-train --population {out!q}/pop --method palm --ablation frozen
      --steps {steps} --num-envs {num_envs} --seed 1 {train_args} --format json --out {out!q}/models/palm-frozen-s1
    deps: [population]
    outs: ["{out}/models/palm-frozen-s1"]
  - name: eval-palm-frozen-s1
    run: >-
      hrirobust palm-eval --model {out!q}/models/palm-frozen-s1 --population {out!q}/pop --split train --episodes {episodes} {eval_actions} --seed 1 --format json --out {out!q}/eval/palm-frozen-s1-id.json &&
      hrirobust palm-eval --model {out!q}/models/palm-frozen-s1 --population {out!q}/pop --split test --episodes {episodes} {eval_actions} --seed 1 --format json --out {out!q}/eval/palm-frozen-s1-ood.json
    deps: [train-palm-frozen-s1]
    outs: ["{out}/eval/palm-frozen-s1-id.json", "{out}/eval/palm-frozen-s1-ood.json"]
  - name: train-rma-param-s1
    run: >-
      hrirobust palm-train --population {out!q}/pop --method rma-param --ablation none
      --steps {steps} --num-envs {num_envs} --seed 1 {train_args} --format json --out {out!q}/models/rma-param-s1
    deps: [population]
    outs: ["{out}/models/rma-param-s1"]
  - name: eval-rma-param-s1
    run: >-
      hrirobust palm-eval --model {out!q}/models/rma-param-s1 --population {out!q}/pop --split train --episodes {episodes} {eval_actions} --seed 1 --format json --out {out!q}/eval/rma-param-s1-id.json &&
      hrirobust palm-eval --model {out!q}/models/rma-param-s1 --population {out!q}/pop --split test --episodes {episodes} {eval_actions} --seed 1 --format json --out {out!q}/eval/rma-param-s1-ood.json
    deps: [train-rma-param-s1]
    outs: ["{out}/eval/rma-param-s1-id.json", "{out}/eval/rma-param-s1-ood.json"]
  - name: train-rma-onehot-s1
    run: >-
      hrirobust palm-train --population {out!q}/pop --method rma-onehot --ablation none
      --steps {steps} --num-envs {num_envs} --seed 1 {train_args} --format json --out {out!q}/models/rma-onehot-s1
    deps: [population]
    outs: ["{out}/models/rma-onehot-s1"]
  - name: eval-rma-onehot-s1
    run: >-
      hrirobust palm-eval --model {out!q}/models/rma-onehot-s1 --population {out!q}/pop --split train --episodes {episodes} {eval_actions} --seed 1 --format json --out {out!q}/eval/rma-onehot-s1-id.json &&
      hrirobust palm-eval --model {out!q}/models/rma-onehot-s1 --population {out!q}/pop --split test --episodes {episodes} {eval_actions} --seed 1 --format json --out {out!q}/eval/rma-onehot-s1-ood.json
    deps: [train-rma-onehot-s1]
    outs: ["{out}/eval/rma-onehot-s1-id.json", "{out}/eval/rma-onehot-s1-ood.json"]
  - name: train-mlp-s1
    run: >-
      hrirobust palm-train --population {out!q}/pop --method mlp --ablation none
      --steps {steps} --num-envs {num_envs} --seed 1 {train_args} --format json --out {out!q}/models/mlp-s1
    deps: [population]
    outs: ["{out}/models/mlp-s1"]
  - name: eval-mlp-s1
    run: >-
      hrirobust palm-eval --model {out!q}/models/mlp-s1 --population {out!q}/pop --split train --episodes {episodes} {eval_actions} --seed 1 --format json --out {out!q}/eval/mlp-s1-id.json &&
      hrirobust palm-eval --model {out!q}/models/mlp-s1 --population {out!q}/pop --split test --episodes {episodes} {eval_actions} --seed 1 --format json --out {out!q}/eval/mlp-s1-ood.json
    deps: [train-mlp-s1]
    outs: ["{out}/eval/mlp-s1-id.json", "{out}/eval/mlp-s1-ood.json"]
  - name: train-rnn-s1
    run: >-
      hrirobust palm-train --population {out!q}/pop --method rnn --ablation none
      --steps {steps} --num-envs {num_envs} --seed 1 {train_args} --format json --out {out!q}/models/rnn-s1
    deps: [population]
    outs: ["{out}/models/rnn-s1"]
  - name: eval-rnn-s1
    run: >-
      hrirobust palm-eval --model {out!q}/models/rnn-s1 --population {out!q}/pop --split train --episodes {episodes} {eval_actions} --seed 1 --format json --out {out!q}/eval/rnn-s1-id.json &&
      hrirobust palm-eval --model {out!q}/models/rnn-s1 --population {out!q}/pop --split test --episodes {episodes} {eval_actions} --seed 1 --format json --out {out!q}/eval/rnn-s1-ood.json
    deps: [train-rnn-s1]
    outs: ["{out}/eval/rnn-s1-id.json", "{out}/eval/rnn-s1-ood.json"]
  - name: train-lili-s1
    run: >-
      hrirobust palm-train --population {out!q}/pop --method lili --ablation none
      --steps {steps} --num-envs {num_envs} --seed 1 {train_args} --format json --out {out!q}/models/lili-s1
    deps: [population]
    outs: ["{out}/models/lili-s1"]
  - name: eval-lili-s1
    run: >-
      hrirobust palm-eval --model {out!q}/models/lili-s1 --population {out!q}/pop --split train --episodes {episodes} {eval_actions} --seed 1 --format json --out {out!q}/eval/lili-s1-id.json &&
      hrirobust palm-eval --model {out!q}/models/lili-s1 --population {out!q}/pop --split test --episodes {episodes} {eval_actions} --seed 1 --format json --out {out!q}/eval/lili-s1-ood.json
    deps: [train-lili-s1]
    outs: ["{out}/eval/lili-s1-id.json", "{out}/eval/lili-s1-ood.json"]
  - name: train-rili-s1
    run: >-
      hrirobust palm-train --population {out!q}/pop --method rili --ablation none
      --steps {steps} --num-envs {num_envs} --seed 1 {train_args} --format json --out {out!q}/models/rili-s1
    deps: [population]
    outs: ["{out}/models/rili-s1"]
  - name: eval-rili-s1
    run: >-
      hrirobust palm-eval --model {out!q}/models/rili-s1 --population {out!q}/pop --split train --episodes {episodes} {eval_actions} --seed 1 --format json --out {out!q}/eval/rili-s1-id.json &&
      hrirobust palm-eval --model {out!q}/models/rili-s1 --population {out!q}/pop --split test --episodes {episodes} {eval_actions} --seed 1 --format json --out {out!q}/eval/rili-s1-ood.json
    deps: [train-rili-s1]
    outs: ["{out}/eval/rili-s1-id.json", "{out}/eval/rili-s1-ood.json"]
  - name: train-palm-s2
    run: >-
      hrirobust palm-train --population {out!q}/pop --method palm --ablation none
      --steps {steps} --num-envs {num_envs} --seed 2 {train_args} --format json --out {out!q}/models/palm-s2
    deps: [population]
    outs: ["{out}/models/palm-s2"]
  - name: eval-palm-s2
    run: >-
      hrirobust palm-eval --model {out!q}/models/palm-s2 --population {out!q}/pop --split train --episodes {episodes} {eval_actions} --seed 2 --format json --out {out!q}/eval/palm-s2-id.json &&
      hrirobust palm-eval --model {out!q}/models/palm-s2 --population {out!q}/pop --split test --episodes {episodes} {eval_actions} --seed 2 --format json --out {out!q}/eval/palm-s2-ood.json &&
      hrirobust palm-eval --model {out!q}/models/palm-s2 --population {out!q}/pop --split test --adapt --adapt-episodes {adapt_episodes} --adapt-steps {adapt_steps} --adapt-lr {adapt_lr} --episodes {episodes} {eval_actions} --seed 2 --format json --out {out!q}/eval/palm+adapt-s2-ood.json
    deps: [train-palm-s2]
    outs: ["{out}/eval/palm-s2-id.json", "{out}/eval/palm-s2-ood.json", "{out}/eval/palm+adapt-s2-ood.json"]
  - name: train-palm-no-pred-s2
    run: >-
      hrirobust palm-train --population {out!q}/pop --method palm --ablation no-pred
      --steps {steps} --num-envs {num_envs} --seed 2 {train_args} --format json --out {out!q}/models/palm-no-pred-s2
    deps: [population]
    outs: ["{out}/models/palm-no-pred-s2"]
  - name: eval-palm-no-pred-s2
    run: >-
      hrirobust palm-eval --model {out!q}/models/palm-no-pred-s2 --population {out!q}/pop --split train --episodes {episodes} {eval_actions} --seed 2 --format json --out {out!q}/eval/palm-no-pred-s2-id.json &&
      hrirobust palm-eval --model {out!q}/models/palm-no-pred-s2 --population {out!q}/pop --split test --episodes {episodes} {eval_actions} --seed 2 --format json --out {out!q}/eval/palm-no-pred-s2-ood.json
    deps: [train-palm-no-pred-s2]
    outs: ["{out}/eval/palm-no-pred-s2-id.json", "{out}/eval/palm-no-pred-s2-ood.json"]
  - name: train-palm-no-kl-s2
    run: >-
      hrirobust palm-train --population {out!q}/pop --method palm --ablation no-kl
      --steps {steps} --num-envs {num_envs} --seed 2 {train_args} --format json --out {out!q}/models/palm-no-kl-s2
    deps: [population]
    outs: ["{out}/models/palm-no-kl-s2"]
  - name: eval-palm-no-kl-s2
    run: >-
      hrirobust palm-eval --model {out!q}/models/palm-no-kl-s2 --population {out!q}/pop --split train --episodes {episodes} {eval_actions} --seed 2 --format json --out {out!q}/eval/palm-no-kl-s2-id.json &&
      hrirobust palm-eval --model {out!q}/models/palm-no-kl-s2 --population {out!q}/pop --split test --episodes {episodes} {eval_actions} --seed 2 --format json --out {out!q}/eval/palm-no-kl-s2-ood.json
    deps: [train-palm-no-kl-s2]
    outs: ["{out}/eval/palm-no-kl-s2-id.json", "{out}/eval/palm-no-kl-s2-ood.json"]
  - name: train-palm-frozen-s2
    run: >-
      hrirobust palm-train --population {out!q}/pop --method palm --ablation frozen
      --steps {steps} --num-envs {num_envs} --seed 2 {train_args} --format json --out {out!q}/models/palm-frozen-s2
    deps: [population]
    outs: ["{out}/models/palm-frozen-s2"]
  - name: eval-palm-frozen-s2
    run: >-
      hrirobust palm-eval --model {out!q}/models/palm-frozen-s2 --population {out!q}/pop --split train --episodes {episodes} {eval_actions} --seed 2 --format json --out {out!q}/eval/palm-frozen-s2-id.json &&
      hrirobust palm-eval --model {out!q}/models/palm-frozen-s2 --population {out!q}/pop --split test --episodes {episodes} {eval_actions} --seed 2 --format json --out {out!q}/eval/palm-frozen-s2-ood.json
    deps: [train-palm-frozen-s2]
    outs: ["{out}/eval/palm-frozen-s2-id.json", "{out}/eval/palm-frozen-s2-ood.json"]
  - name: train-rma-param-s2
    run: >-
      hrirobust palm-train --population {out!q}/pop --method rma-param --ablation none
      --steps {steps} --num-envs {num_envs} --seed 2 {train_args} --format json --out {out!q}/models/rma-param-s2
    deps: [population]
    outs: ["{out}/models/rma-param-s2"]
  - name: eval-rma-param-s2
    run: >-
      hrirobust palm-eval --model {out!q}/models/rma-param-s2 --population {out!q}/pop --split train --episodes {episodes} {eval_actions} --seed 2 --format json --out {out!q}/eval/rma-param-s2-id.json &&
      hrirobust palm-eval --model {out!q}/models/rma-param-s2 --population {out!q}/pop --split test --episodes {episodes} {eval_actions} --seed 2 --format json --out {out!q}/eval/rma-param-s2-ood.json
    deps: [train-rma-param-s2]
    outs: ["{out}/eval/rma-param-s2-id.json", "{out}/eval/rma-param-s2-ood.json"]
  - name: train-rma-onehot-s2
    run: >-
      hrirobust palm-train --population {out!q}/pop --method rma-onehot --ablation none
      --steps {steps} --num-envs {num_envs} --seed 2 {train_args} --format json --out {out!q}/models/rma-onehot-s2
    deps: [population]
    outs: ["{out}/models/rma-onehot-s2"]
  - name: eval-rma-onehot-s2
    run: >-
      hrirobust palm-eval --model {out!q}/models/rma-onehot-s2 --population {out!q}/pop --split train --episodes {episodes} {eval_actions} --seed 2 --format json --out {out!q}/eval/rma-onehot-s2-id.json &&
      hrirobust palm-eval --model {out!q}/models/rma-onehot-s2 --population {out!q}/pop --split test --episodes {episodes} {eval_actions} --seed 2 --format json --out {out!q}/eval/rma-onehot-s2-ood.json
    deps: [train-rma-onehot-s2]
    outs: ["{out}/eval/rma-onehot-s2-id.json", "{out}/eval/rma-onehot-s2-ood.json"]
  - name: train-mlp-s2
    run: >-
      hrirobust palm-train --population {out!q}/pop --method mlp --ablation none
      --steps {steps} --num-envs {num_envs} --seed 2 {train_args} --format json --out {out!q}/models/mlp-s2
    deps: [population]
    outs: ["{out}/models/mlp-s2"]
  - name: eval-mlp-s2
    run: >-
      hrirobust palm-eval --model {out!q}/models/mlp-s2 --population {out!q}/pop --split train --episodes {episodes} {eval_actions} --seed 2 --format json --out {out!q}/eval/mlp-s2-id.json &&
      hrirobust palm-eval --model {out!q}/models/mlp-s2 --population {out!q}/pop --split test --episodes {episodes} {eval_actions} --seed 2 --format json --out {out!q}/eval/mlp-s2-ood.json
    deps: [train-mlp-s2]
    outs: ["{out}/eval/mlp-s2-id.json", "{out}/eval/mlp-s2-ood.json"]
  - name: train-rnn-s2
    run: >-
      hrirobust palm-train --population {out!q}/pop --method rnn --ablation none
      --steps {steps} --num-envs {num_envs} --seed 2 {train_args} --format json --out {out!q}/models/rnn-s2
    deps: [population]
    outs: ["{out}/models/rnn-s2"]
  - name: eval-rnn-s2
    run: >-
      hrirobust palm-eval --model {out!q}/models/rnn-s2 --population {out!q}/pop --split train --episodes {episodes} {eval_actions} --seed 2 --format json --out {out!q}/eval/rnn-s2-id.json &&
      hrirobust palm-eval --model {out!q}/models/rnn-s2 --population {out!q}/pop --split test --episodes {episodes} {eval_actions} --seed 2 --format json --out {out!q}/eval/rnn-s2-ood.json
    deps: [train-rnn-s2]
    outs: ["{out}/eval/rnn-s2-id.json", "{out}/eval/rnn-s2-ood.json"]
  - name: train-lili-s2
    run: >-
      hrirobust palm-train --population {out!q}/pop --method lili --ablation none
      --steps {steps} --num-envs {num_envs} --seed 2 {train_args} --format json --out {out!q}/models/lili-s2
    deps: [population]
    outs: ["{out}/models/lili-s2"]
  - name: eval-lili-s2
    run: >-
      hrirobust palm-eval --model {out!q}/models/lili-s2 --population {out!q}/pop --split train --episodes {episodes} {eval_actions} --seed 2 --format json --out {out!q}/eval/lili-s2-id.json &&
      hrirobust palm-eval --model {out!q}/models/lili-s2 --population {out!q}/pop --split test --episodes {episodes} {eval_actions} --seed 2 --format json --out {out!q}/eval/lili-s2-ood.json
    deps: [train-lili-s2]
    outs: ["{out}/eval/lili-s2-id.json", "{out}/eval/lili-s2-ood.json"]
  - name: train-rili-s2
    run: >-
      hrirobust palm-train --population {out!q}/pop --method rili --ablation none
      --steps {steps} --num-envs {num_envs} --seed 2 {train_args} --format json --out {out!q}/models/rili-s2
    deps: [population]
    outs: ["{out}/models/rili-s2"]
  - name: eval-rili-s2
    run: >-
      hrirobust palm-eval --model {out!q}/models/rili-s2 --population {out!q}/pop --split train --episodes {episodes} {eval_actions} --seed 2 --format json --out {out!q}/eval/rili-s2-id.json &&
      hrirobust palm-eval --model {out!q}/models/rili-s2 --population {out!q}/pop --split test --episodes {episodes} {eval_actions} --seed 2 --format json --out {out!q}/eval/rili-s2-ood.json
    deps: [train-rili-s2]
    outs: ["{out}/eval/rili-s2-id.json", "{out}/eval/rili-s2-ood.json"]
  - name: table
    run: >-
      hrirobust palm-table --eval {out!q}/eval/palm-s0-id.json --eval {out!q}/eval/palm-s0-ood.json --eval {out!q}/eval/palm+adapt-s0-ood.json --eval {out!q}/eval/palm-no-pred-s0-id.json --eval {out!q}/eval/palm-no-pred-s0-ood.json --eval {out!q}/eval/palm-no-kl-s0-id.json --eval {out!q}/eval/palm-no-kl-s0-ood.json --eval {out!q}/eval/palm-frozen-s0-id.json --eval {out!q}/eval/palm-frozen-s0-ood.json --eval {out!q}/eval/rma-param-s0-id.json --eval {out!q}/eval/rma-param-s0-ood.json --eval {out!q}/eval/rma-onehot-s0-id.json --eval {out!q}/eval/rma-onehot-s0-ood.json --eval {out!q}/eval/mlp-s0-id.json --eval {out!q}/eval/mlp-s0-ood.json --eval {out!q}/eval/rnn-s0-id.json --eval {out!q}/eval/rnn-s0-ood.json --eval {out!q}/eval/lili-s0-id.json --eval {out!q}/eval/lili-s0-ood.json --eval {out!q}/eval/rili-s0-id.json --eval {out!q}/eval/rili-s0-ood.json --eval {out!q}/eval/palm-s1-id.json --eval {out!q}/eval/palm-s1-ood.json --eval {out!q}/eval/palm+adapt-s1-ood.json --eval {out!q}/eval/palm-no-pred-s1-id.json --eval {out!q}/eval/palm-no-pred-s1-ood.json --eval {out!q}/eval/palm-no-kl-s1-id.json --eval {out!q}/eval/palm-no-kl-s1-ood.json --eval {out!q}/eval/palm-frozen-s1-id.json --eval {out!q}/eval/palm-frozen-s1-ood.json --eval {out!q}/eval/rma-param-s1-id.json --eval {out!q}/eval/rma-param-s1-ood.json --eval {out!q}/eval/rma-onehot-s1-id.json --eval {out!q}/eval/rma-onehot-s1-ood.json --eval {out!q}/eval/mlp-s1-id.json --eval {out!q}/eval/mlp-s1-ood.json --eval {out!q}/eval/rnn-s1-id.json --eval {out!q}/eval/rnn-s1-ood.json --eval {out!q}/eval/lili-s1-id.json --eval {out!q}/eval/lili-s1-ood.json --eval {out!q}/eval/rili-s1-id.json --eval {out!q}/eval/rili-s1-ood.json --eval {out!q}/eval/palm-s2-id.json --eval {out!q}/eval/palm-s2-ood.json --eval {out!q}/eval/palm+adapt-s2-ood.json --eval {out!q}/eval/palm-no-pred-s2-id.json --eval {out!q}/eval/palm-no-pred-s2-ood.json --eval {out!q}/eval/palm-no-kl-s2-id.json --eval {out!q}/eval/palm-no-kl-s2-ood.json --eval {out!q}/eval/palm-frozen-s2-id.json --eval {out!q}/eval/palm-frozen-s2-ood.json --eval {out!q}/eval/rma-param-s2-id.json --eval {out!q}/eval/rma-param-s2-ood.json --eval {out!q}/eval/rma-onehot-s2-id.json --eval {out!q}/eval/rma-onehot-s2-ood.json --eval {out!q}/eval/mlp-s2-id.json --eval {out!q}/eval/mlp-s2-ood.json --eval {out!q}/eval/rnn-s2-id.json --eval {out!q}/eval/rnn-s2-ood.json --eval {out!q}/eval/lili-s2-id.json --eval {out!q}/eval/lili-s2-ood.json --eval {out!q}/eval/rili-s2-id.json --eval {out!q}/eval/rili-s2-ood.json --title {title!q} --out {out!q}/table.md &&
      hrirobust palm-table --eval {out!q}/eval/palm-s0-id.json --eval {out!q}/eval/palm-s0-ood.json --eval {out!q}/eval/palm+adapt-s0-ood.json --eval {out!q}/eval/palm-no-pred-s0-id.json --eval {out!q}/eval/palm-no-pred-s0-ood.json --eval {out!q}/eval/palm-no-kl-s0-id.json --eval {out!q}/eval/palm-no-kl-s0-ood.json --eval {out!q}/eval/palm-frozen-s0-id.json --eval {out!q}/eval/palm-frozen-s0-ood.json --eval {out!q}/eval/rma-param-s0-id.json --eval {out!q}/eval/rma-param-s0-ood.json --eval {out!q}/eval/rma-onehot-s0-id.json --eval {out!q}/eval/rma-onehot-s0-ood.json --eval {out!q}/eval/mlp-s0-id.json --eval {out!q}/eval/mlp-s0-ood.json --eval {out!q}/eval/rnn-s0-id.json --eval {out!q}/eval/rnn-s0-ood.json --eval {out!q}/eval/lili-s0-id.json --eval {out!q}/eval/lili-s0-ood.json --eval {out!q}/eval/rili-s0-id.json --eval {out!q}/eval/rili-s0-ood.json --eval {out!q}/eval/palm-s1-id.json --eval {out!q}/eval/palm-s1-ood.json --eval {out!q}/eval/palm+adapt-s1-ood.json --eval {out!q}/eval/palm-no-pred-s1-id.json --eval {out!q}/eval/palm-no-pred-s1-ood.json --eval {out!q}/eval/palm-no-kl-s1-id.json --eval {out!q}/eval/palm-no-kl-s1-ood.json --eval {out!q}/eval/palm-frozen-s1-id.json --eval {out!q}/eval/palm-frozen-s1-ood.json --eval {out!q}/eval/rma-param-s1-id.json --eval {out!q}/eval/rma-param-s1-ood.json --eval {out!q}/eval/rma-onehot-s1-id.json --eval {out!q}/eval/rma-onehot-s1-ood.json --eval {out!q}/eval/mlp-s1-id.json --eval {out!q}/eval/mlp-s1-ood.json --eval {out!q}/eval/rnn-s1-id.json --eval {out!q}/eval/rnn-s1-ood.json --eval {out!q}/eval/lili-s1-id.json --eval {out!q}/eval/lili-s1-ood.json --eval {out!q}/eval/rili-s1-id.json --eval {out!q}/eval/rili-s1-ood.json --eval {out!q}/eval/palm-s2-id.json --eval {out!q}/eval/palm-s2-ood.json --eval {out!q}/eval/palm+adapt-s2-ood.json --eval {out!q}/eval/palm-no-pred-s2-id.json --eval {out!q}/eval/palm-no-pred-s2-ood.json --eval {out!q}/eval/palm-no-kl-s2-id.json --eval {out!q}/eval/palm-no-kl-s2-ood.json --eval {out!q}/eval/palm-frozen-s2-id.json --eval {out!q}/eval/palm-frozen-s2-ood.json --eval {out!q}/eval/rma-param-s2-id.json --eval {out!q}/eval/rma-param-s2-ood.json --eval {out!q}/eval/rma-onehot-s2-id.json --eval {out!q}/eval/rma-onehot-s2-ood.json --eval {out!q}/eval/mlp-s2-id.json --eval {out!q}/eval/mlp-s2-ood.json --eval {out!q}/eval/rnn-s2-id.json --eval {out!q}/eval/rnn-s2-ood.json --eval {out!q}/eval/lili-s2-id.json --eval {out!q}/eval/lili-s2-ood.json --eval {out!q}/eval/rili-s2-id.json --eval {out!q}/eval/rili-s2-ood.json --title {title!q} --format json --out {out!q}/table.json
    deps: [eval-palm-s0, eval-palm-s1, eval-palm-s2, eval-palm-no-pred-s0, eval-palm-no-pred-s1, eval-palm-no-pred-s2, eval-palm-no-kl-s0, eval-palm-no-kl-s1, eval-palm-no-kl-s2, eval-palm-frozen-s0, eval-palm-frozen-s1, eval-palm-frozen-s2, eval-rma-param-s0, eval-rma-param-s1, eval-rma-param-s2, eval-rma-onehot-s0, eval-rma-onehot-s1, eval-rma-onehot-s2, eval-mlp-s0, eval-mlp-s1, eval-mlp-s2, eval-rnn-s0, eval-rnn-s1, eval-rnn-s2, eval-lili-s0, eval-lili-s1, eval-lili-s2, eval-rili-s0, eval-rili-s1, eval-rili-s2]
    outs: ["{out}/table.md", "{out}/table.json"]
  - name: latent-palm
    run: >-
      hrirobust palm-plot --eval {out!q}/eval/palm-s0-id.json --eval {out!q}/eval/palm-s0-ood.json
      --title palm --out {out!q}/latent-palm.png
    deps: [eval-palm-s0]
    outs: ["{out}/latent-palm.png"]
  - name: latent-palm-no-pred
    run: >-
      hrirobust palm-plot --eval {out!q}/eval/palm-no-pred-s0-id.json --eval {out!q}/eval/palm-no-pred-s0-ood.json
      --title palm-no-pred --out {out!q}/latent-palm-no-pred.png
    deps: [eval-palm-no-pred-s0]
    outs: ["{out}/latent-palm-no-pred.png"]
  - name: latent-palm-no-kl
    run: >-
      hrirobust palm-plot --eval {out!q}/eval/palm-no-kl-s0-id.json --eval {out!q}/eval/palm-no-kl-s0-ood.json
      --title palm-no-kl --out {out!q}/latent-palm-no-kl.png
    deps: [eval-palm-no-kl-s0]
    outs: ["{out}/latent-palm-no-kl.png"]
  - name: latent-palm-frozen
    run: >-
      hrirobust palm-plot --eval {out!q}/eval/palm-frozen-s0-id.json --eval {out!q}/eval/palm-frozen-s0-ood.json
      --title palm-frozen --out {out!q}/latent-palm-frozen.png
    deps: [eval-palm-frozen-s0]
    outs: ["{out}/latent-palm-frozen.png"]
  - name: latent-rma-param
    run: >-
      hrirobust palm-plot --eval {out!q}/eval/rma-param-s0-id.json --eval {out!q}/eval/rma-param-s0-ood.json
      --title rma-param --out {out!q}/latent-rma-param.png
    deps: [eval-rma-param-s0]
    outs: ["{out}/latent-rma-param.png"]
  - name: latent-rma-onehot
    run: >-
      hrirobust palm-plot --eval {out!q}/eval/rma-onehot-s0-id.json --eval {out!q}/eval/rma-onehot-s0-ood.json
      --title rma-onehot --out {out!q}/latent-rma-onehot.png
    deps: [eval-rma-onehot-s0]
    outs: ["{out}/latent-rma-onehot.png"]
  - name: latent-mlp
    run: >-
      hrirobust palm-plot --eval {out!q}/eval/mlp-s0-id.json --eval {out!q}/eval/mlp-s0-ood.json
      --title mlp --out {out!q}/latent-mlp.png
    deps: [eval-mlp-s0]
    outs: ["{out}/latent-mlp.png"]
  - name: latent-rnn
    run: >-
      hrirobust palm-plot --eval {out!q}/eval/rnn-s0-id.json --eval {out!q}/eval/rnn-s0-ood.json
      --title rnn --out {out!q}/latent-rnn.png
    deps: [eval-rnn-s0]
    outs: ["{out}/latent-rnn.png"]
  - name: latent-lili
    run: >-
      hrirobust palm-plot --eval {out!q}/eval/lili-s0-id.json --eval {out!q}/eval/lili-s0-ood.json
      --title lili --out {out!q}/latent-lili.png
    deps: [eval-lili-s0]
    outs: ["{out}/latent-lili.png"]
  - name: latent-rili
    run: >-
      hrirobust palm-plot --eval {out!q}/eval/rili-s0-id.json --eval {out!q}/eval/rili-s0-ood.json
      --title rili --out {out!q}/latent-rili.png
    deps: [eval-rili-s0]
    outs: ["{out}/latent-rili.png"]
  - name: latent-palm-adapt
    run: >-
      hrirobust palm-plot --eval {out!q}/eval/palm-s0-id.json --eval {out!q}/eval/palm+adapt-s0-ood.json
      --title palm+adapt --out {out!q}/latent-palm+adapt.png
    deps: [eval-palm-s0]
    outs: ["{out}/latent-palm+adapt.png"]
