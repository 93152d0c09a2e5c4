# Thesis §5.4, D^1: 12 humans in each of the four arm portions (shoulder to wrist), itch on a
# line-shaped region, c_p = 3; three portions in distribution (train), the wrist-side one held out.
env: hrirobust/ItchScratching-v0
env_kwargs: {max_episode_steps: 200}
penalties: [3.0]
seeds: [0]
itch: {mode: line, per_region: 12, regions: [q1, q2, q3, q4]}
splits: {train: [q1, q2, q3], test: [q4]}
