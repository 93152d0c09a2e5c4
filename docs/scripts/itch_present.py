"""The scripted scratcher from home and from the presenting posture (docs/palm.md, "D² with the
presenting posture").

    python docs/scripts/itch_present.py [--episodes 20] [--seed 1]

Per itch (s, theta in degrees): the success rate (>= 25 scratches) and mean scratches of
`hrirobust.envs.assistive.itch_expert.scripted_robot_action` over the episodes, with the human
holding its start posture (`hold_still`), at 100 and 200 steps, from the home posture and from
`human_start="present"` (`hrirobust.envs.assistive.itch_posture`).
"""

from __future__ import annotations

import argparse

import numpy as np

from hrirobust.envs.assistive.itch import ItchScratchingVecEnv
from hrirobust.envs.assistive.itch_expert import scripted_robot_action

ITCHES = ((0.28, 80), (0.28, 150), (0.8, 90), (0.8, 170), (0.4, -170), (0.6, 30), (0.9, 120), (0.5, 180))


def run(s: float, theta_deg: float, start: str, steps: int, n: int, seed: int) -> tuple[float, float]:
    env = ItchScratchingVecEnv(n, max_episode_steps=steps, autoreset=False, itch_mode="around", itch_s=s,
                               itch_theta=float(np.deg2rad(theta_deg)), human_start=start)
    env.hold_still("human")
    obs, _ = env.reset(seed=seed)
    for _ in range(steps):
        obs, _, _, _, info = env.step({"robot": scripted_robot_action(obs["robot"]), "human": np.zeros((n, 10))})
    env.close()
    return float(info["success"].mean()), float(info["scratches"].mean())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    print("| itch (s, theta) | home, 100 steps | home, 200 | present, 100 | present, 200 |")
    print("|---|---|---|---|---|")
    for s, theta in ITCHES:
        cells = [run(s, theta, start, steps, args.episodes, args.seed) for start in ("home", "present")
                 for steps in (100, 200)]
        print(f"| {s}, {theta} | " + " | ".join(f"{a:.2f} ({k:.0f})" for a, k in cells) + " |", flush=True)


if __name__ == "__main__":
    main()
