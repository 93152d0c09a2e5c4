description: >
  A small run of every system that exists so far (make demo). Each step finishes in about a
  minute or less on a 2-core CPU; budgets are far below the experiments' (see the other recipes).
vars:
  out: runs/quickstart
steps:
  - name: info
    run: mkdir -p {out!q} && hrirobust info --format json > {out!q}/info.json
    outs: ["{out}/info.json"]

  # RL engine (thesis ch. 2-3): a short PPO run on Reacher, its evaluation and noisy rollouts
  - name: reacher-policy
    run: hrirobust policy-train --env hrirobust/Reacher-v0 --reward true --steps 40960 --num-envs 64 --set eval_episodes=20 --seed 0 --fresh --out {out!q}/reacher-policy
    outs: ["{out}/reacher-policy"]
  - name: reacher-policy-eval
    run: hrirobust policy-eval --policy {out!q}/reacher-policy --episodes 20 --seed 0 --out {out!q}/reacher-policy-eval.json
    deps: [reacher-policy]
    outs: ["{out}/reacher-policy-eval.json"]
  - name: reacher-rollouts
    run: hrirobust policy-rollout --policy {out!q}/reacher-policy --episodes 5 --epsilon 0,0.5,1 --seed 0 --out {out!q}/reacher-rollouts
    deps: [reacher-policy]
    outs: ["{out}/reacher-rollouts"]

  # Preference-based reward learning (ch. 3): preferences -> Bradley-Terry reward -> diagnostics
  - name: prefs-S
    run: hrirobust prefs-generate --env hrirobust/Reacher-v0 --policy {out!q}/reacher-policy --size S --val 10 --test 10 --teacher oracle --seed 0 --out {out!q}/prefs-S
    deps: [reacher-policy]
    outs: ["{out}/prefs-S"]
  - name: reward-S
    run: hrirobust reward-fit --prefs {out!q}/prefs-S --features causal --max-epochs 30 --seed 0 --out {out!q}/reward-S
    deps: [prefs-S]
    outs: ["{out}/reward-S"]
  - name: reward-eval-S
    run: hrirobust reward-eval returns --reward {out!q}/reward-S --trajectories {out!q}/reacher-policy --trajectories {out!q}/prefs-S --episodes 10 --seed 0 --out {out!q}/reward-eval-S
    deps: [reward-S, reacher-policy, prefs-S]
    outs: ["{out}/reward-eval-S"]

  # Assisted reward design (ch. 4): one iteration of the simulated-designer experiment
  - name: ird
    run: HRIROBUST_NO_COMPILE=1 hrirobust ird-experiment --methods infogain,random --mode joint --iterations 1 --seeds 1 --deploy 10 --particles 16 --candidates 4 --set design.plan_iterations=30 --set design.normalizers=8 --set designer_pool=16 --set ratio_particles=2 --set ratio_deploy=5 --out {out!q}/ird
    outs: ["{out}/ird"]

  # Simulated humans (ch. 5): a co-optimised population on the assistive reacher, and a video
  - name: assistive-population
    run: 'mkdir -p {out!q} && printf "env: hrirobust/AssistiveReacher-v0\nreacher: {{train: 1, test: 1}}\n" > {out!q}/reacher-pop.yaml && hrirobust human-cooptimize --population {out!q}/reacher-pop.yaml --steps 1600 --num-envs 8 --set ppo.n_steps=40 --eval-episodes 8 --out {out!q}/reacher-pop'
    outs: ["{out}/reacher-pop"]
  - name: assistive-render
    run: 'hrirobust render --env hrirobust/AssistiveReacher-v0 --robot {out!q}/reacher-pop#train0-cp0-s0 --human {out!q}/reacher-pop#train0-cp0-s0 --out {out!q}/reacher.gif'
    deps: [assistive-population]
    outs: ["{out}/reacher.gif"]
  # PALM (ch. 5): a PALM robot on that population's training human, evaluated and adapted
  - name: palm-train
    run: hrirobust palm-train --population {out!q}/reacher-pop --method palm --steps 3200 --num-envs 8 --set ppo.n_steps=40 --set ppo.minibatch_size=80 --seed 0 --out {out!q}/palm
    deps: [assistive-population]
    outs: ["{out}/palm"]
  - name: palm-eval
    run: hrirobust palm-eval --model {out!q}/palm --population {out!q}/reacher-pop --split test --adapt --episodes 4 --seed 0 --out {out!q}/palm-eval.json
    deps: [palm-train, assistive-population]
    outs: ["{out}/palm-eval.json"]

  # RIGID (ch. 6) on the RIGID reacher case (docs/populations/rigid-reacher.yaml: the robot must
  # carry the human): a co-optimised pair, canonical data of it and of a robot that does nothing,
  # a naturalness measure, one adversary, and small frontiers of both robots on one return range
  # (the static robot's AUC is the higher: it is the less robust)
  - name: rigid-pair
    run: hrirobust human-cooptimize --population docs/populations/rigid-reacher.yaml --steps 300000 --num-envs 16 --set ppo.n_steps=40 --set ppo.minibatch_size=320 --set ppo.epochs=10 --eval-episodes 40 --seed 0 --out {out!q}/rigid-pop
    deps: [docs/populations/rigid-reacher.yaml]
    outs: ["{out}/rigid-pop"]
  - name: rigid-canonical
    run: 'hrirobust pair-rollout --robot {out!q}/rigid-pop#s0 --human {out!q}/rigid-pop#s0 --episodes 40 --sample --seed 0 --out {out!q}/canonical && hrirobust pair-rollout --robot static --human {out!q}/rigid-pop#s0 --episodes 40 --sample --seed 0 --out {out!q}/canonical-static'
    deps: [rigid-pair]
    outs: ["{out}/canonical", "{out}/canonical-static"]
  - name: rigid-naturalness
    run: hrirobust rigid-naturalness --canonical {out!q}/canonical --method lsgan --steps 200 --seed 0 --out {out!q}/naturalness
    deps: [rigid-canonical]
    outs: ["{out}/naturalness"]
  - name: rigid-adversary
    run: 'hrirobust rigid-adversary --robot {out!q}/rigid-pop#s0 --human {out!q}/rigid-pop#s0 --canonical {out!q}/canonical --lambda 0.1 --set ppo.total_steps=32000 --seed 0 --out {out!q}/adversary'
    deps: [rigid-canonical]
    outs: ["{out}/adversary"]
  - name: rigid-frontiers
    run: 'hrirobust rigid-frontier --robot {out!q}/rigid-pop#s0 --human {out!q}/rigid-pop#s0 --canonical {out!q}/canonical --rounds 1 --per-round 3 --seeds 1 --steps 32000 --no-videos --seed 0 --out {out!q}/frontier && hrirobust rigid-frontier --robot static --human {out!q}/rigid-pop#s0 --canonical {out!q}/canonical-static --set adversary.range_from={out!q}/canonical --rounds 1 --per-round 3 --seeds 1 --steps 32000 --no-videos --seed 0 --out {out!q}/frontier-static && hrirobust rigid-compare --frontier co-optimised={out!q}/frontier --frontier static={out!q}/frontier-static --out {out!q}/rigid-table.md'
    deps: [rigid-canonical]
    outs: ["{out}/frontier", "{out}/frontier-static", "{out}/rigid-table.md"]
  - name: bench-envs
    run: hrirobust bench envs --quick --json > {out!q}/bench-envs.json
    outs: ["{out}/bench-envs.json"]

  # Context steering (ch. 7): the same prompt at four lambdas on the default LLM (SmolLM2-135M)
  - name: cos-generate
    run: >-
      hrirobust cos-generate --context "I am a toddler." --prompt "Explain Newton's second law."
      --lambda=-1,0,1,3 --max-new-tokens 48 --greedy
      --out {out!q}/cos/toddler.jsonl --markdown {out!q}/cos/toddler.md
    outs: ["{out}/cos/toddler.jsonl", "{out}/cos/toddler.md"]
