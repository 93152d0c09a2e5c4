description: >
  Thesis ch. 6 (RIGID) on the two-point itch task (§6.6: rigid reward preset, 100-step episodes):
  three co-optimised pairs of different seeds -> the personalised robot of the first (vanilla RL:
  PPO + BC towards its co-optimised expert) and Gleave et al.'s robot (one robot with the three
  humans) -> canonical data (40 x 100 steps of the synthetic human with the vanilla robot) -> the
  vanilla robot's natural-adversarial frontier -> Robust GT (the vanilla robot continued with the
  frontier's adversaries of naturalness in [0.2, 0.8] and lowest robot reward, 15% of episodes)
  -> the frontier of Robust GT on the same canonical data, and of Gleave et al. on canonical data
  of its own robot with the synthetic human (the key features include the robot's pose: on the
  vanilla robot's data every state of that robot is unnatural) -> the AUC / success
  table of Fig. 6.10 beside the thesis' and the overlaid frontiers (table.png), with PALM's row:
  a PALM robot (palm-train on the three humans; history 4, GRU encoder of 24, latent 4) and its
  frontier on canonical data of its own, on the vanilla pair's range. Each frontier
  holds frontier.png and MP4s of its Pareto points (videos/P<i>.mp4: the worst natural failures
  are among them). The frontier schedule is the thesis' (rounds 3, per_round 6,
  seeds 3: 54 runs per curve) over its lambda range [1e-5, 10]: the adversary's reward is the
  robot's return divided by the return range's width (scale-free), and every frontier uses one
  range, the vanilla pair's (natural: its canonical mean return; worst: the synthetic human with a
  robot that does nothing), so that their AUCs compare. Replicates (var replicates, name: seed):
  the whole chain again with its own seed, each in {out}/NAME (pop@r0, frontier-vanilla@r1, ...);
  the table reads every replicate folder of {out}, and with more than one its rows are mean ± std
  over them and its orderings paired tests (docs/rigid.md), e.g. --set 'replicates={{r0: 0, r1: 1,
  r2: 2}}'; give a run with fewer replicates its own out.
vars:
  out: runs/rigid
  population: docs/populations/rigid.yaml
  pop_steps: 1200000
  pop_log_std: -1.5
  min_success: 0.8
  retries: 3
  robot_steps: 400000
  robot_log_std: -1.5
  gleave_steps: 1200000
  palm_steps: 1200000
  robust_steps: 200000
  adv_steps: 160000
  lam_max: 10
  rounds: 3
  per_round: 6
  seeds: 3
  jobs: 2
  replicates: {r0: 0}
steps:
  - name: pop
    foreach: "{replicates}"
    run: hrirobust human-cooptimize --population {population!q} --steps {pop_steps} --num-envs 16 --set ppo.n_steps=100 --set ppo.minibatch_size=400 --set ppo.hidden=64,64 --set ppo.max_log_std_start={pop_log_std} --set ppo.max_log_std={pop_log_std} --eval-episodes 100 --min-success {min_success} --retries {retries} --jobs {jobs} --seed {item} --out {out!q}/{key}/pop
    deps: ["{population}"]
    outs: ["{out}/{key}/pop"]

  - name: vanilla
    foreach: "{replicates}"
    run: hrirobust rigid-personalize --human {out!q}/{key}/pop#s0 --steps {robot_steps} --set ppo.max_log_std_start={robot_log_std} --set ppo.max_log_std={robot_log_std} --seed {item} --out {out!q}/{key}/vanilla
    deps: ["pop@{key}"]
    outs: ["{out}/{key}/vanilla"]

  - name: gleave
    foreach: "{replicates}"
    run: hrirobust rigid-personalize --human {out!q}/{key}/pop#s0 --human {out!q}/{key}/pop#s1 --human {out!q}/{key}/pop#s2 --set bc_weight=0 --steps {gleave_steps} --set ppo.max_log_std_start={robot_log_std} --set ppo.max_log_std={robot_log_std} --seed {item} --out {out!q}/{key}/gleave
    deps: ["pop@{key}"]
    outs: ["{out}/{key}/gleave"]

  - name: canonical
    foreach: "{replicates}"
    run: hrirobust pair-rollout --robot {out!q}/{key}/vanilla --human {out!q}/{key}/pop#s0 --episodes 40 --steps 100 --sample --seed {item} --out {out!q}/{key}/canonical
    deps: ["vanilla@{key}"]
    outs: ["{out}/{key}/canonical"]

  - name: canonical-gleave
    foreach: "{replicates}"
    run: hrirobust pair-rollout --robot {out!q}/{key}/gleave --human {out!q}/{key}/pop#s0 --episodes 40 --steps 100 --sample --seed {item} --out {out!q}/{key}/canonical-gleave
    deps: ["gleave@{key}"]
    outs: ["{out}/{key}/canonical-gleave"]

  - name: frontier-vanilla
    foreach: "{replicates}"
    run: hrirobust rigid-frontier --robot {out!q}/{key}/vanilla --human {out!q}/{key}/pop#s0 --canonical {out!q}/{key}/canonical --rounds {rounds} --per-round {per_round} --seeds {seeds} --steps {adv_steps} --set lam_max={lam_max} --jobs {jobs} --seed {item} --out {out!q}/{key}/frontier-vanilla
    deps: ["vanilla@{key}", "canonical@{key}"]
    outs: ["{out}/{key}/frontier-vanilla"]

  - name: robust-gt
    foreach: "{replicates}"
    run: hrirobust rigid-robustify --robot {out!q}/{key}/vanilla --frontier {out!q}/{key}/frontier-vanilla --human {out!q}/{key}/pop#s0 --rate 0.15 --steps {robust_steps} --set ppo.max_log_std_start={robot_log_std} --set ppo.max_log_std={robot_log_std} --seed {item} --out {out!q}/{key}/robust-gt
    deps: ["frontier-vanilla@{key}"]
    outs: ["{out}/{key}/robust-gt"]

  - name: frontier-gleave
    foreach: "{replicates}"
    run: hrirobust rigid-frontier --robot {out!q}/{key}/gleave --human {out!q}/{key}/pop#s0 --canonical {out!q}/{key}/canonical-gleave --rounds {rounds} --per-round {per_round} --seeds {seeds} --steps {adv_steps} --set lam_max={lam_max} --set adversary.range_from={out!q}/{key}/canonical --jobs {jobs} --seed {item} --out {out!q}/{key}/frontier-gleave
    deps: ["gleave@{key}", "canonical-gleave@{key}", "canonical@{key}"]
    outs: ["{out}/{key}/frontier-gleave"]

  - name: frontier-robust-gt
    foreach: "{replicates}"
    run: hrirobust rigid-frontier --robot {out!q}/{key}/robust-gt --human {out!q}/{key}/pop#s0 --canonical {out!q}/{key}/canonical --rounds {rounds} --per-round {per_round} --seeds {seeds} --steps {adv_steps} --set lam_max={lam_max} --jobs {jobs} --seed {item} --out {out!q}/{key}/frontier-robust-gt
    deps: ["robust-gt@{key}", "canonical@{key}"]
    outs: ["{out}/{key}/frontier-robust-gt"]

  - name: palm
    foreach: "{replicates}"
    run: hrirobust palm-train --population {out!q}/{key}/pop --method palm --steps {palm_steps} --set enc_hidden=24 --set ppo.max_log_std_start={robot_log_std} --set ppo.max_log_std={robot_log_std} --seed {item} --out {out!q}/{key}/palm
    deps: ["pop@{key}"]
    outs: ["{out}/{key}/palm"]

  - name: canonical-palm
    foreach: "{replicates}"
    run: hrirobust pair-rollout --robot {out!q}/{key}/palm --human {out!q}/{key}/pop#s0 --episodes 40 --steps 100 --sample --seed {item} --out {out!q}/{key}/canonical-palm
    deps: ["palm@{key}"]
    outs: ["{out}/{key}/canonical-palm"]

  - name: frontier-palm
    foreach: "{replicates}"
    run: hrirobust rigid-frontier --robot {out!q}/{key}/palm --human {out!q}/{key}/pop#s0 --canonical {out!q}/{key}/canonical-palm --rounds {rounds} --per-round {per_round} --seeds {seeds} --steps {adv_steps} --set lam_max={lam_max} --set adversary.range_from={out!q}/{key}/canonical --jobs {jobs} --seed {item} --out {out!q}/{key}/frontier-palm
    deps: ["palm@{key}", "canonical-palm@{key}", "canonical@{key}"]
    outs: ["{out}/{key}/frontier-palm"]

  - name: table
    run: hrirobust rigid-compare --frontier vanilla={out!q}'/*/frontier-vanilla' --frontier gleave={out!q}'/*/frontier-gleave' --frontier palm={out!q}'/*/frontier-palm' --frontier robust-gt={out!q}'/*/frontier-robust-gt' --out {out!q}/table.md && cat {out!q}/table.md
    deps: [frontier-vanilla, frontier-gleave, frontier-palm, frontier-robust-gt]
    outs: ["{out}/table.md", "{out}/table.png"]
