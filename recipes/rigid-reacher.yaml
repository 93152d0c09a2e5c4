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
  itch values. Not the thesis' task (itch, recipes/rigid.yaml); its cheap analogue. Replicates
  (var replicates, name: seed): the whole chain again with its own seed, each in {out}/NAME
  (pop@r0, frontier-vanilla@r1, ...); the table reads every replicate folder of {out}, and with
  more than one its rows are mean ± std over them and its orderings paired tests (docs/rigid.md:
  one frontier's bootstrap understates the spread between runs), e.g. --set 'replicates={{r0: 0,
  r1: 1, r2: 2}}'; give a run with fewer replicates its own out.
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
  replicates: {r0: 0}
steps:
  - name: pop
    foreach: "{replicates}"
    run: hrirobust human-cooptimize --population {population!q} --steps {pop_steps} --num-envs 16 --set ppo.n_steps=40 --set ppo.minibatch_size=320 --set ppo.epochs=10 --eval-episodes 100 --jobs {jobs} --seed {item} --out {out!q}/{key}/pop
    deps: ["{population}"]
    outs: ["{out}/{key}/pop"]

  - name: vanilla
    foreach: "{replicates}"
    run: hrirobust rigid-personalize --human {out!q}/{key}/pop#s0 --steps {robot_steps} --seed {item} --out {out!q}/{key}/vanilla
    deps: ["pop@{key}"]
    outs: ["{out}/{key}/vanilla"]

  - name: gleave
    foreach: "{replicates}"
    run: hrirobust rigid-personalize --human {out!q}/{key}/pop#s0 --human {out!q}/{key}/pop#s1 --human {out!q}/{key}/pop#s2 --set bc_weight=0 --steps {gleave_steps} --seed {item} --out {out!q}/{key}/gleave
    deps: ["pop@{key}"]
    outs: ["{out}/{key}/gleave"]

  - name: palm
    foreach: "{replicates}"
    run: hrirobust palm-train --population {out!q}/{key}/pop --method palm --steps {palm_steps} --set enc_hidden=24 --seed {item} --out {out!q}/{key}/palm
    deps: ["pop@{key}"]
    outs: ["{out}/{key}/palm"]

  - name: canonical
    foreach: "{replicates}"
    run: hrirobust pair-rollout --robot {out!q}/{key}/vanilla --human {out!q}/{key}/pop#s0 --episodes 40 --sample --seed {item} --out {out!q}/{key}/canonical
    deps: ["vanilla@{key}"]
    outs: ["{out}/{key}/canonical"]

  - name: canonical-gleave
    foreach: "{replicates}"
    run: hrirobust pair-rollout --robot {out!q}/{key}/gleave --human {out!q}/{key}/pop#s0 --episodes 40 --sample --seed {item} --out {out!q}/{key}/canonical-gleave
    deps: ["gleave@{key}"]
    outs: ["{out}/{key}/canonical-gleave"]

  - name: canonical-palm
    foreach: "{replicates}"
    run: hrirobust pair-rollout --robot {out!q}/{key}/palm --human {out!q}/{key}/pop#s0 --episodes 40 --sample --seed {item} --out {out!q}/{key}/canonical-palm
    deps: ["palm@{key}"]
    outs: ["{out}/{key}/canonical-palm"]

  - name: frontier-vanilla
    foreach: "{replicates}"
    run: hrirobust rigid-frontier --robot {out!q}/{key}/vanilla --human {out!q}/{key}/pop#s0 --canonical {out!q}/{key}/canonical --rounds {rounds} --per-round {per_round} --seeds {seeds} --steps {adv_steps} --no-videos --jobs {jobs} --seed {item} --out {out!q}/{key}/frontier-vanilla
    deps: ["vanilla@{key}", "canonical@{key}"]
    outs: ["{out}/{key}/frontier-vanilla"]

  - name: robust-gt
    foreach: "{replicates}"
    run: hrirobust rigid-robustify --robot {out!q}/{key}/vanilla --frontier {out!q}/{key}/frontier-vanilla --human {out!q}/{key}/pop#s0 --rate 0.15 --steps {robust_steps} --seed {item} --out {out!q}/{key}/robust-gt
    deps: ["frontier-vanilla@{key}"]
    outs: ["{out}/{key}/robust-gt"]

  - name: frontier-robust-gt
    foreach: "{replicates}"
    run: hrirobust rigid-frontier --robot {out!q}/{key}/robust-gt --human {out!q}/{key}/pop#s0 --canonical {out!q}/{key}/canonical --rounds {rounds} --per-round {per_round} --seeds {seeds} --steps {adv_steps} --no-videos --jobs {jobs} --seed {item} --out {out!q}/{key}/frontier-robust-gt
    deps: ["robust-gt@{key}", "canonical@{key}"]
    outs: ["{out}/{key}/frontier-robust-gt"]

  - name: frontier-gleave
    foreach: "{replicates}"
    run: hrirobust rigid-frontier --robot {out!q}/{key}/gleave --human {out!q}/{key}/pop#s0 --canonical {out!q}/{key}/canonical-gleave --set adversary.range_from={out!q}/{key}/canonical --rounds {rounds} --per-round {per_round} --seeds {seeds} --steps {adv_steps} --no-videos --jobs {jobs} --seed {item} --out {out!q}/{key}/frontier-gleave
    deps: ["gleave@{key}", "canonical-gleave@{key}", "canonical@{key}"]
    outs: ["{out}/{key}/frontier-gleave"]

  - name: frontier-palm
    foreach: "{replicates}"
    run: hrirobust rigid-frontier --robot {out!q}/{key}/palm --human {out!q}/{key}/pop#s0 --canonical {out!q}/{key}/canonical-palm --set adversary.range_from={out!q}/{key}/canonical --rounds {rounds} --per-round {per_round} --seeds {seeds} --steps {adv_steps} --no-videos --jobs {jobs} --seed {item} --out {out!q}/{key}/frontier-palm
    deps: ["palm@{key}", "canonical-palm@{key}", "canonical@{key}"]
    outs: ["{out}/{key}/frontier-palm"]

  - name: table
    run: hrirobust rigid-compare --frontier vanilla={out!q}'/*/frontier-vanilla' --frontier gleave={out!q}'/*/frontier-gleave' --frontier palm={out!q}'/*/frontier-palm' --frontier robust-gt={out!q}'/*/frontier-robust-gt' --out {out!q}/table.md
    deps: [frontier-vanilla, frontier-gleave, frontier-palm, frontier-robust-gt]
    outs: ["{out}/table.md", "{out}/table.png"]
