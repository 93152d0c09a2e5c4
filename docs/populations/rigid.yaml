# RIGID's setting (thesis §6.6): two-point itch, rigid reward preset, 100-step episodes.
# Three members of different seeds: member s0 is the synthetic human + expert of the vanilla
# robot; the three together are Gleave et al.'s 3 humans.
env: hrirobust/ItchScratching-v0
env_kwargs: {itch_mode: two_point, reward_weights: rigid, max_episode_steps: 100, robot_observes_target: false}
members:
  - {name: s0, params: {}, c_p: 3, seed: 0}
  - {name: s1, params: {}, c_p: 3, seed: 1}
  - {name: s2, params: {}, c_p: 3, seed: 2}
