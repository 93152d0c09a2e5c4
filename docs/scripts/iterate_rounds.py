"""Fig. 3.15's per-round record of a `reward-iterate` run read back from its round artifacts.

    .venv/bin/python docs/scripts/iterate_rounds.py RUN_OUT START_REWARD START_POLICY [PNG]

For a run stopped before it wrote OUT/summary (runs made before reward-iterate rewrote its
summary after every round): round k's test error comes from
OUT/round-k/reward (its test/accuracy), its true and learned return and success from the
deterministic evaluation policy-train ran at the end of OUT/round-k/policy (100 episodes, env
seed k + 1; the summary's own evaluation uses seed 1 for every round, so the two differ by
evaluation noise); round 0 from the starting reward and policy. Prints a markdown table and, with
PNG, draws the summary's plot (`hrirobust.reward.iterate.plot_rounds`).
"""

import json
import sys
from pathlib import Path


def _metrics(path: Path) -> dict:
    return json.loads((path / "manifest.json").read_text())["metrics"]


def _record(k: int, reward: Path, policy: Path) -> dict:
    r, p = _metrics(reward), _metrics(policy)
    return {"round": k, "test_error": 1.0 - r["test/accuracy"],
            "learned_return": p.get("eval_learned_return_mean"), "true_return": p["eval_true_return_mean"],
            "success": p.get("eval_success_rate")}


def main(out: str, start_reward: str, start_policy: str, png: str | None = None) -> None:
    out_p = Path(out)
    records = [_record(0, Path(start_reward), Path(start_policy))]
    k = 1
    while (out_p / f"round-{k}" / "policy" / "manifest.json").is_file():
        records.append(_record(k, out_p / f"round-{k}" / "reward", out_p / f"round-{k}" / "policy"))
        k += 1
    print("| round | test error | learned return | true return | success |")
    print("|---|---|---|---|---|")
    for r in records:
        print(f"| {r['round']} | {r['test_error']:.3f} | {r['learned_return'] or float('nan'):.2f} | "
              f"{r['true_return']:.2f} | {r['success']:.2f} |")
    if png:
        from hrirobust.reward.iterate import plot_rounds

        plot_rounds(records, png)


if __name__ == "__main__":
    main(*sys.argv[1:])
