description: >
  Thesis ch. 4, assisted reward design on the batched driving simulator: the simulated-designer
  experiment of §4.3 (information gain vs random vs difficulty, joint and independent design,
  relative regret of the posterior mean and of the proxy on M_deploy, violations, edge-case
  ratio), then its summary table (final regret per method and mode, and one-sided paired tests
  of information gain against each baseline over seeds). Full settings: 9 iterations, 5 seeds,
  500 deployment environments, 500 particles x 64 candidates per proposal: about 8 minutes on a
  quiet 2-core machine with jobs 2 (docs/ird.md records the figures for designer_beta 0.1 and 2;
  `--set designer_beta=2` gives the informative designer).
vars:
  out: runs/assisted-reward-design
  iterations: 9
  seeds: 5
  deploy: 500
  particles: 500
  candidates: 64
  jobs: 2
  seed: 0
  # simulated designer rationality beta = designer_beta / |M|; 0.1 is the thesis' value, but on
  # this simulator's reward scale it makes the designer's choice nearly uniform (docs/ird.md)
  designer_beta: 0.1
steps:
  - name: experiment
    run: hrirobust ird-experiment --methods infogain,random,difficulty --mode both --iterations {iterations} --seeds {seeds} --deploy {deploy} --particles {particles} --candidates {candidates} --set designer_beta={designer_beta} --jobs {jobs} --seed {seed} --out {out!q}/experiment
    outs: ["{out}/experiment"]

  - name: summary
    run: cp {out!q}/experiment/summary.md {out!q}/summary.md && cat {out!q}/summary.md
    deps: [experiment]
    outs: ["{out}/summary.md"]
