# c_p axis check (issue 13): one itch position, five action penalties, each pair trained from scratch
env: hrirobust/ItchScratching-v0
env_kwargs: {max_episode_steps: 200}
penalties: [0.0, 3.0, 3.5, 4.0, 10.0]
seeds: [0]
itch: {mode: line, per_region: 1, regions: [q2]}
splits: {train: [q2]}
