description: >
  Thesis Fig. 6.10's comparison, all four rows, on the RIGID reacher case (docs/populations/
  rigid-reacher3.yaml: the 2-D assistive reacher with dynamics hold, where the robot must carry
  the human; a robot that does nothing earns clearly less): three co-optimised pairs of different
  seeds -> the vanilla robot (PPO + BC towards s0's expert), Gleave et al.'s (one robot with the
  three humans, no BC) and PALM's (palm-train on the three humans: history 4, latent 4) -> canonical
  data of each with the synthetic human s0 -> frontiers at the thesis' protocol (3 rounds x 6
  lambdas x 3 seeds over [1e-5, 10]), all on one return range, the vanilla pair's (natural: its
  canonical mean return; worst: s0 with a robot that does nothing) -> Robust GT (the vanilla robot
  continued with its frontier's adversaries of naturalness in [0.2, 0.8] and lowest robot return,
  15% of episodes) and its frontier -> the table of Fig. 6.10 (rigid-compare) beside the thesis'
  itch values. Not the thesis' task (itch, recipes/rigid.yaml); its cheap analogue.
vars:
  out: runs/rigid-reacher
  population: docs/populations/rigid-reacher3.yaml
  pop_steps: 500000
  robot_steps: 400000
  gleave_steps: 400000
  palm_steps: 400000
  robust_steps: 200000
  adv_steps: 160000
  rounds: 3
  per_round: 6
  seeds: 3
  jobs: 2
  seed: 0
steps:
  - name: pop
    run: hrirobust human-cooptimize --population {population!q} --steps {pop_steps} --num-envs 16 --set ppo.n_steps=40 --set ppo.minibatch_size=320 --set ppo.epochs=10 --eval-episodes 100 --jobs {jobs} --seed {seed} --out {out!q}/pop
    deps: ["{population}"]
    outs: ["{out}/pop"]

  - name: vanilla
    run: hrirobust rigid-personalize --human {out!q}/pop#s0 --steps {robot_steps} --seed {seed} --out {out!q}/vanilla
    deps: [pop]
    outs: ["{out}/vanilla"]

  - name: gleave
    run: hrirobust rigid-personalize --human {out!q}/pop#s0 --human {out!q}/pop#s1 --human {out!q}/pop#s2 --set bc_weight=0 --steps {gleave_steps} --seed {seed} --out {out!q}/gleave
    deps: [pop]
    outs: ["{out}/gleave"]

  - name: palm
    run: hrirobust palm-train --population {out!q}/pop --method palm --steps {palm_steps} --set enc_hidden=24 --seed {seed} --out {out!q}/palm
    deps: [pop]
    outs: ["{out}/palm"]

  - name: canonical
    run: hrirobust pair-rollout --robot {out!q}/vanilla --human {out!q}/pop#s0 --episodes 40 --sample --seed {seed} --out {out!q}/canonical
    deps: [vanilla]
    outs: ["{out}/canonical"]

  - name: canonical-gleave
    run: hrirobust pair-rollout --robot {out!q}/gleave --human {out!q}/pop#s0 --episodes 40 --sample --seed {seed} --out {out!q}/canonical-gleave
    deps: [gleave]
    outs: ["{out}/canonical-gleave"]

  - name: canonical-palm
    run: hrirobust pair-rollout --robot {out!q}/palm --human {out!q}/pop#s0 --episodes 40 --sample --seed {seed} --out {out!q}/canonical-palm
    deps: [palm]
    outs: ["{out}/canonical-palm"]

  - name: frontier-vanilla
    run: hrirobust rigid-frontier --robot {out!q}/vanilla --human {out!q}/pop#s0 --canonical {out!q}/canonical --rounds {rounds} --per-round {per_round} --seeds {seeds} --steps {adv_steps} --no-videos --jobs {jobs} --seed {seed} --out {out!q}/frontier-vanilla
    deps: [vanilla, canonical]
    outs: ["{out}/frontier-vanilla"]

  - name: robust-gt
    run: hrirobust rigid-robustify --robot {out!q}/vanilla --frontier {out!q}/frontier-vanilla --human {out!q}/pop#s0 --rate 0.15 --steps {robust_steps} --seed {seed} --out {out!q}/robust-gt
    deps: [frontier-vanilla]
    outs: ["{out}/robust-gt"]

  - name: frontier-robust-gt
    run: hrirobust rigid-frontier --robot {out!q}/robust-gt --human {out!q}/pop#s0 --canonical {out!q}/canonical --rounds {rounds} --per-round {per_round} --seeds {seeds} --steps {adv_steps} --no-videos --jobs {jobs} --seed {seed} --out {out!q}/frontier-robust-gt
    deps: [robust-gt, canonical]
    outs: ["{out}/frontier-robust-gt"]

  - name: frontier-gleave
    run: hrirobust rigid-frontier --robot {out!q}/gleave --human {out!q}/pop#s0 --canonical {out!q}/canonical-gleave --set adversary.range_from={out!q}/canonical --rounds {rounds} --per-round {per_round} --seeds {seeds} --steps {adv_steps} --no-videos --jobs {jobs} --seed {seed} --out {out!q}/frontier-gleave
    deps: [gleave, canonical-gleave, canonical]
    outs: ["{out}/frontier-gleave"]

  - name: frontier-palm
    run: hrirobust rigid-frontier --robot {out!q}/palm --human {out!q}/pop#s0 --canonical {out!q}/canonical-palm --set adversary.range_from={out!q}/canonical --rounds {rounds} --per-round {per_round} --seeds {seeds} --steps {adv_steps} --no-videos --jobs {jobs} --seed {seed} --out {out!q}/frontier-palm
    deps: [palm, canonical-palm, canonical]
    outs: ["{out}/frontier-palm"]

  - name: table
    run: hrirobust rigid-compare --frontier vanilla={out!q}/frontier-vanilla --frontier gleave={out!q}/frontier-gleave --frontier palm={out!q}/frontier-palm --frontier robust-gt={out!q}/frontier-robust-gt --out {out!q}/table.md
    deps: [frontier-vanilla, frontier-gleave, frontier-palm, frontier-robust-gt]
    outs: ["{out}/table.md", "{out}/table.png"]
