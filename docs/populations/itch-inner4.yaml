# The four inner-side members of the home-start D2 population (docs/palm.md, "D2 with the
# presenting posture"), each starting in the posture that turns its itch to the robot.
env: hrirobust/ItchScratching-v0
env_kwargs: {max_episode_steps: 100, human_start: present}
members:
  - {name: q1-3-cp3-s0, params: {itch_s: 0.1517, itch_theta: 1.442}, c_p: 3, seed: 0}
  - {name: q2-4-cp3-s0, params: {itch_s: 0.2838, itch_theta: 1.3917}, c_p: 3, seed: 0}
  - {name: q3-4-cp3-s0, params: {itch_s: 0.6126, itch_theta: 1.8619}, c_p: 3, seed: 0}
  - {name: q4-0-cp3-s0, params: {itch_s: 0.8601, itch_theta: 2.8563}, c_p: 3, seed: 0}
