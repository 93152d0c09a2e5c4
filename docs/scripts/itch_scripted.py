"""The scripted itch scratcher's success table (docs/assistive.md, tests/test_itch_scripted.py).

    python docs/scripts/itch_scripted.py [--episodes 200] [--seed 1]

Per itch mode (exposed, line, two_point), episode length (100, 200) and human (static: the
human holds its start posture, `hold_still`; random: uniform [-0.3, 0.3] joint actions each
step, seeded): the success rate (>= 25 scratches) and mean scratches of
`hrirobust.envs.assistive.itch_expert.scripted_robot_action` over the episodes, and the
controller's milliseconds per row and step.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from hrirobust.envs.assistive.itch import ItchScratchingVecEnv
from hrirobust.envs.assistive.itch_expert import scripted_robot_action


def run(mode: str, steps: int, n: int, seed: int, human: str) -> tuple[float, float, float]:
    env = ItchScratchingVecEnv(n, max_episode_steps=steps, autoreset=False, itch_mode=mode)
    if human == "static":
        env.hold_still("human")
    rng = np.random.default_rng(seed + 1)
    obs, _ = env.reset(seed=seed)
    spent = 0.0
    for _ in range(steps):
        t0 = time.perf_counter()
        a = scripted_robot_action(obs["robot"])
        spent += time.perf_counter() - t0
        a_h = np.zeros((n, 10)) if human == "static" else rng.uniform(-0.3, 0.3, (n, 10))
        obs, _, _, _, info = env.step({"robot": a, "human": a_h})
    env.close()
    return float(info["success"].mean()), float(info["scratches"].mean()), 1e3 * spent / (steps * n)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=200)
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    print("| itch_mode | human | steps | success | mean scratches | controller ms / row-step |")
    print("|---|---|---|---|---|---|")
    for human in ("static", "random"):
        for mode in ("two_point", "line", "exposed"):
            for steps in (100, 200):
                s, k, ms = run(mode, steps, args.episodes, args.seed, human)
                print(f"| {mode} | {human} | {steps} | {s:.2f} | {k:.1f} | {ms:.3f} |", flush=True)


if __name__ == "__main__":
    main()
