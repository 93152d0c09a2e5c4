# The RIGID reacher case (docs/populations/rigid-reacher.yaml) with three seeds: s0 is the
# synthetic human and the vanilla robot's expert; the three together are Gleave et al.'s humans
# and PALM's training population (recipes/rigid-reacher.yaml).
env: hrirobust/AssistiveReacher-v0
env_kwargs: {dynamics: hold, human_step: 0.03}
members:
  - {name: s0, params: {alpha_h: 0.5, k_h: 1.0}, c_p: 0.5, seed: 0}
  - {name: s1, params: {alpha_h: 0.5, k_h: 1.0}, c_p: 0.5, seed: 1}
  - {name: s2, params: {alpha_h: 0.5, k_h: 1.0}, c_p: 0.5, seed: 2}
