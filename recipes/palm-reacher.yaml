description: >
  Thesis ch. 5, Table 5.1 (assistive reacher column) and Fig. 5.7: a population of reacher humans
  (36 train with alpha_H in [-pi, pi/2], 12 held-out with alpha_H in [pi/2, pi], k_H in [0.5,
  1.5]), scripted as in thesis §5.4 (dynamics hold, human_step 0: the human does not walk, it
  pushes once held, so c_p {c_p} and the human policy have no effect), each with its own expert
  robot (human-cooptimize --expert {expert}: scripted, the privileged controller that knows the
  member's alpha_H and k_H; cooptimized, a shared base pair then a fine-tune per member; best, the
  better of the two) -> PALM, its ablations
  (no L_pred, c_KL = 0, frozen encoder) and the baselines of thesis §5.4 (RMA-Param, RMA-Onehot,
  MLP, RNN, LILI, RILI), {steps} PPO steps each (gamma {gamma}; thesis: 200 iterations x 19,200),
  3 seeds -> in-distribution (train humans) and out-of-distribution (test humans) normalised
  reward (R - R_random) / (R_expert - R_random), PALM also after test-time adaptation (Alg. 4:
  {adapt_episodes} episodes, {adapt_steps} steps, lr {adapt_lr}) -> table.md in the shape of Table
  5.1 (from every palm-eval JSON in {out}/eval), with the thesis' orderings tested over seeds, and
  latent-*.png (Fig. 5.7). Five seeds as docs/palm.md's 2026-12-24 run: --set 'seeds={{s0: 0, s1: 1,
  s2: 2, s3: 3, s4: 4}}'. Every (method, seed) is its own step (a matrix: train@palm-s0,
  eval@mlp-s2, ...), so --jobs N / --executor ray fan them out. Smaller run (docs/palm.md): --set
  n_train=12 --set n_test=4 --set pop_base_steps=500000 --set pop_steps=200000 --set steps=100000
  --set episodes=10.
vars:
  out: runs/palm-reacher
  n_train: 36
  n_test: 12
  c_p: 0.0
  gamma: 0.95
  pop_base_steps: 1000000
  pop_steps: 200000
  pop_jobs: 2
  steps: 300000
  num_envs: 32
  episodes: 20
  adapt_episodes: 25
  adapt_steps: 5
  adapt_lr: 1e-4
  title: reacher
  # each member's expert (human-cooptimize --expert): scripted (the privileged controller, success
  # 1.00; trains nothing), cooptimized (the co-optimised robot of docs/palm.md's earlier runs) or best
  expert: scripted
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
      mkdir -p {out!q} &&
      printf '%s\n' 'env: hrirobust/AssistiveReacher-v0' 'env_kwargs: {{dynamics: hold, human_step: 0.0}}' 'penalties: [{c_p}]' 'seeds: [0]' 'reacher:'
      '  train: {n_train}' '  test: {n_test}' > {out!q}/pop.yaml &&
      hrirobust human-cooptimize --population {out!q}/pop.yaml --base-steps {pop_base_steps} --steps {pop_steps}
      --num-envs 16 --set ppo.n_steps=80 --set ppo.minibatch_size=320 --set ppo.gamma={gamma} --eval-episodes 50 --expert {expert} --jobs {pop_jobs} --format json --out {out!q}/pop
    outs: ["{out}/pop.yaml", "{out}/pop"]
  - name: train
    matrix:
      model: {models}
      seed: {seeds}
    run: >-
      hrirobust palm-train --population {out!q}/pop {item.model}
      --steps {steps} --num-envs {num_envs} --set ppo.gamma={gamma} --seed {item.seed} --format json --out {out!q}/models/{key}
    deps: [population]
    outs: ["{out}/models/{key}"]
  - name: eval-palm
    foreach: {seeds}
    run: >-
      hrirobust palm-eval --model {out!q}/models/palm-{key} --population {out!q}/pop --split train --episodes {episodes} --seed {item} --format json --out {out!q}/eval/palm-{key}-id.json &&
      hrirobust palm-eval --model {out!q}/models/palm-{key} --population {out!q}/pop --split test --episodes {episodes} --seed {item} --format json --out {out!q}/eval/palm-{key}-ood.json &&
      hrirobust palm-eval --model {out!q}/models/palm-{key} --population {out!q}/pop --split test --adapt --adapt-episodes {adapt_episodes} --adapt-steps {adapt_steps} --adapt-lr {adapt_lr} --episodes {episodes} --seed {item} --format json --out {out!q}/eval/palm+adapt-{key}-ood.json
    deps: ["train@palm-{key}"]
    outs: ["{out}/eval/palm-{key}-id.json", "{out}/eval/palm-{key}-ood.json", "{out}/eval/palm+adapt-{key}-ood.json"]
  - name: eval
    matrix:
      model: {others}
      seed: {seeds}
    run: >-
      hrirobust palm-eval --model {out!q}/models/{key} --population {out!q}/pop --split train --episodes {episodes} --seed {item.seed} --format json --out {out!q}/eval/{key}-id.json &&
      hrirobust palm-eval --model {out!q}/models/{key} --population {out!q}/pop --split test --episodes {episodes} --seed {item.seed} --format json --out {out!q}/eval/{key}-ood.json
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
