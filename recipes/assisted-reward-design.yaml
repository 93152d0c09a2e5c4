description: >
  Thesis ch. 4, assisted reward design on the batched driving simulator: the simulated-designer
  experiment of §4.3 (information gain vs random vs difficulty, joint and independent design,
  relative regret of posterior samples, of the posterior mean and of the proxy on M_deploy,
  violations, the percentile of w* in the belief, edge-case ratio), then its summary table
  (final regret per method and mode, and one-sided paired tests of information gain against
  each baseline over seeds, per mode). Features, prior, M_devel, designer model and its
  inversion follow the authors' code (rdb-cl; docs/ird.md). Full settings: 9 iterations,
  5 seeds, 500 deployment environments, 500 particles x 64 candidates per proposal (about
  40 CPU-minutes; docs/ird.md records a reduced run). `--set designer=oracle` is the sanity
  mode; `--set designer_pool=512` gives the designer a pool larger than the normaliser.
vars:
  out: runs/assisted-reward-design
  iterations: 9
  seeds: 5
  deploy: 500
  particles: 500
  candidates: 64
  jobs: 2
  seed: 0
  # simulated designer rationality beta = designer_beta / |M| (thesis: 0.1); the inverse model
  # uses the same beta (matched)
  designer_beta: 0.1
  designer: simulated
steps:
  - name: experiment
    run: hrirobust ird-experiment --methods infogain,random,difficulty --mode both --iterations {iterations} --seeds {seeds} --deploy {deploy} --particles {particles} --candidates {candidates} --set designer_beta={designer_beta} --set designer={designer} --jobs {jobs} --seed {seed} --out {out!q}/experiment
    outs: ["{out}/experiment"]

  - name: summary
    run: cp {out!q}/experiment/summary.md {out!q}/summary.md && cat {out!q}/summary.md
    deps: [experiment]
    outs: ["{out}/summary.md"]
