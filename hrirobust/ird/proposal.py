"""The "ird-proposal" artifact: the next environment, ready for the designer's weights.

Files: `proposal.yaml` (the new history entry, its weights pre-filled with the MAP estimate),
`proposal.png` (the environment with the MAP plan), `posterior.json` (the belief's summary),
`scores.csv` (every candidate's acquisition score) and `history.yaml` (the designs so far).
"""

from __future__ import annotations

import os
from pathlib import Path

import torch
import yaml

from hrirobust.core.artifacts import write_artifact
from hrirobust.envs.driving.render import render_png
from hrirobust.ird.history import env_to_dict, history_to_yaml
from hrirobust.ird.loop import DesignState, Proposal, weights_tensor
from hrirobust.ird.planner import plan_batch

KIND = "ird-proposal"
SCHEMA = 1
PICTURE = "proposal.png"


def write_proposal(out: str | os.PathLike, state: DesignState, proposal: Proposal, method: str,
                   extra_meta: dict | None = None) -> Path:
    """Write `proposal` (made from `state` by `method`) as an ird-proposal artifact at `out`.

    Returns the path of the proposal's picture in the written artifact.
    """
    plan = plan_batch(weights_tensor(proposal.map_weights), proposal.env[None], state.cfg.planner())
    entry = {"env": env_to_dict(proposal.env),
             "weights": {k: float(f"{v:.4g}") for k, v in proposal.map_weights.items()}}
    with write_artifact(out, KIND, SCHEMA, config=state.cfg) as w:
        w.save_text("# The proposed environment. Edit the weights (they start at the robot's MAP\n"
                    "# estimate) and append this entry to the 'designs' list of your history.\n"
                    + yaml.safe_dump([entry], sort_keys=False, default_flow_style=None), "proposal.yaml")
        w.save_text(history_to_yaml(state.history), "history.yaml")
        render_png(w.file(PICTURE), proposal.env, [plan.states[0]], ["MAP plan"], title=f"{method} proposal")
        w.save_json(state.belief.summary(), "posterior.json")
        rows = [{"score": float(s), **{f"{k}_{a}": v for k, xy in env_to_dict(c).items() for a, v in zip("xy", xy)}}
                for c, s in zip(proposal.candidates, proposal.scores)]
        w.save_csv(rows, "scores.csv")
        w.meta.update({"method": method, "mode": state.mode, "designs": len(state.history.designs),
                       "env": env_to_dict(proposal.env), "map": proposal.map_weights,
                       "best_score": float(torch.max(proposal.scores)), **(extra_meta or {})})
    return Path(out) / PICTURE


class Rounds:
    """Where a design session keeps its proposals: `--out` holds the latest, `OUT.rounds/roundNNN`
    every round's. The one round naming of `ird-propose --interactive` (the terminal) and
    `ird-serve` (the page); numbering goes on after the rounds a folder already holds, so a
    session started again never writes over an earlier session's rounds."""

    def __init__(self, out: str | os.PathLike):
        self.out = Path(out)
        self.dir = self.out.parent / f"{self.out.name}.rounds"
        self.number = max((int(p.name[5:]) for p in self.dir.iterdir()
                           if p.name.startswith("round") and p.name[5:].isdigit()), default=0) if self.dir.is_dir() else 0

    def save(self, state: DesignState, proposal: Proposal, method: str) -> Path:
        """Write the next round's proposal and the latest at `out`; returns the round's picture."""
        self.number += 1
        picture = write_proposal(self.dir / f"round{self.number:03d}", state, proposal, method)
        write_proposal(self.out, state, proposal, method)
        return picture
