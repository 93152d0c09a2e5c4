"""The design session behind the `ird-serve` page: the loop's thread, the open question, accept
and undo, and the history file they keep (thesis §4.4).

`design_loop` (`hrirobust.ird.loop`) runs unchanged in a background thread with a
`WebDesigner`, a `Designer` whose `respond` waits for the page's Accept, exactly as
`TerminalDesigner` waits for a line at the terminal.

Every accepted answer is appended to the history file (atomically, before the belief is
updated), so the file is loadable by `ird-propose` at every moment and a crash loses at most an
answer that was not accepted. Undo rewrites the file without the last design and asks about
that environment again. Each round's proposal is kept as an `ird-proposal` artifact.

Each request names the round it answers (a stale round, from another tab or a page left open,
is refused), and the history file must still be what the session last wrote; refusals are
`PageError`s (`hrirobust.ird.page`).
"""

from __future__ import annotations

import copy
import dataclasses
import logging
import secrets
import threading
import time
from pathlib import Path

import numpy as np
import torch

from hrirobust.ird.designer import DesignQuery
from hrirobust.ird.history import Design, History, env_to_dict, load_history, write_history
from hrirobust.ird.loop import DesignConfig, DesignState, Proposal, design_loop, weights_tensor
from hrirobust.ird.page import (
    PageError,
    check_page_weights,
    most_divergent,
    plan_json,
    slider_ranges,
    weight_range,
)
from hrirobust.ird.planner import FeatureSumCache, Plan, plan_batch
from hrirobust.ird.proposal import Rounds

log = logging.getLogger(__name__)

WHY_POOL = 32
"""Posterior samples planned for the "why this environment" panel (the MAP and a random subset)."""
WHY_SHOWN = 3
"""Samples shown: the most divergent plans among the pool."""


@dataclasses.dataclass
class _Open:
    """The question the page can answer now."""

    round: int
    query: DesignQuery
    proposal: Proposal | None
    start: dict[str, float]
    """Weights the sliders start at: the MAP estimate, or the undone answer."""
    picture: str | None
    sliders: dict[str, dict]
    """Per free weight, the range its slider spans (`page.slider_ranges` at `start`)."""


class DesignSession:
    """The design loop behind the page: its thread, the open question, accept and undo.

    Args:
        history_path: the history file; read at start, rewritten at every accept and undo.
        cfg: belief and proposal settings (`DesignConfig`).
        method: acquisition method choosing each proposal.
        out: artifact of the latest proposal; each round's is kept in `out.rounds/roundNNN`.
        seed: seeds the belief, the proposals and the samples shown.
    """

    def __init__(self, history_path: str | Path, cfg: DesignConfig, method: str, out: str | Path,
                 seed: int = 0):
        self.history_path = Path(history_path)
        self.cfg = cfg
        self.method = method
        self.out = Path(out)
        self.rounds = Rounds(self.out)
        self.rounds_dir = self.rounds.dir
        self.rng = np.random.default_rng(seed)
        self.seed = seed
        self.cache = FeatureSumCache(cfg.planner())
        self.state: DesignState | None = None
        self.phase = "starting: loading the history"
        self.busy_since = time.monotonic()
        self.error: str | None = None
        self.round = 0
        self._open: _Open | None = None
        self._cond = threading.Condition()
        self._compute = threading.Lock()
        """Held by whoever plans: torch.compile is not safe to enter from two threads at once."""
        self._action: tuple | None = None
        self._stopping = False
        self._stop_deadline = 0.0
        self.token = secrets.token_hex(4)
        """This server run's id: round numbers restart at 1 with every run, so a page names its
        round by (token, round) and a tab left open across a restart is refused, never recorded
        against the new run's environment."""
        self._snapshots: list[tuple[DesignState, _Open]] = []
        self._why: dict[int, dict] = {}
        self._last: Proposal | None = None
        self._picture: str | None = None
        self._start_weights: dict[str, float] | None = None
        self._file_bytes = self.history_path.read_bytes()
        self._thread: threading.Thread | None = None
        self.designer = WebDesigner(self)

    # ------------------------------------------------------------------ the loop's thread

    def start(self) -> None:
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name="ird-serve-loop", daemon=True)
            self._thread.start()

    def stop(self, timeout: float = 3.0) -> bool:
        """End the loop: a loop waiting for the page ends at once; one computing a proposal ends
        when that computation does. Returns whether its thread ended within `timeout` seconds,
        counted from the first call (the CLI calls it again after the server's shutdown).

        A False answer matters: a daemon thread still inside torch when the interpreter
        finalises is killed as it takes the GIL back, which unwinds through C++ and aborts the
        process ("terminate called without an active exception", exit 134), so the CLI then
        leaves without finalising (`cli.ird_serve._leave_now`)."""
        with self._cond:
            if not self._stopping:
                self._stop_deadline = time.monotonic() + timeout
            self._stopping = True
            self._action = ("stop",)
            self._cond.notify_all()
        if self._thread is not None:
            self._thread.join(max(0.0, self._stop_deadline - time.monotonic()))
        return not self.running

    @property
    def running(self) -> bool:
        """Whether the loop's thread is alive (after `stop`: still computing a proposal)."""
        return self._thread is not None and self._thread.is_alive()

    def _set_phase(self, text: str) -> None:
        with self._cond:
            if self.phase == "waiting":
                self.busy_since = time.monotonic()
            self.phase = text
            self._cond.notify_all()

    def _run(self) -> None:
        self._compute.acquire()
        try:
            hist = load_history(self.history_path)
            self._set_phase(f"building the belief from {len(hist.designs)} design(s)")
            state = DesignState.from_history(hist, self.cfg, self.rng, self.cache)
            first_env = None
            while True:
                self.state = state
                if first_env is None:
                    self._set_phase(f"choosing the first environment: scoring {self.cfg.candidates} "
                                    f"candidates by {self.method}")
                design_loop(self.designer, state, self.method, self.rng, 1 << 30, first_env=first_env,
                            on_proposal=self._on_proposal, on_answer=self._on_answer)
                with self._cond:
                    action, self._action = self._action, None
                if self._stopping or action is None or action[0] != "undo":
                    return
                state, first_env = self._undone(action[1])
        except Exception as e:  # shown on the page; the server keeps answering
            log.exception("the design loop stopped")
            with self._cond:
                self.error = f"the design loop stopped: {type(e).__name__}: {e}"
                self.phase = "stopped"
                self._open = None
                self._cond.notify_all()
        finally:
            self._compute.release()

    def _on_proposal(self, prop: Proposal) -> Path:
        self._set_phase(f"saving round {self.rounds.number + 1}")
        picture = self.rounds.save(self.state, prop, self.method)
        self._last = prop
        return picture

    def _on_answer(self, state: DesignState, _ess: float) -> None:
        self._set_phase(f"choosing the next environment: scoring {self.cfg.candidates} candidates by "
                        f"{self.method}")

    def _undone(self, removed: Design) -> tuple[DesignState, torch.Tensor]:
        """The state before the undone answer and its environment, to ask about again."""
        self._set_phase("undoing the last answer")
        if self._snapshots:
            state, opened = self._snapshots.pop()
            self._last = opened.proposal
            self._picture = opened.picture
        else:  # an answer from the file: rebuild the belief from the designs before it
            designs = self.state.history.designs[:-1]
            state = DesignState.from_history(History(self.state.history.mode, designs), self.cfg,
                                             self.rng, self.cache)
            self._last, self._picture = None, None
        self._start_weights = dict(removed.weights)
        return state, removed.env

    def publish(self, query: DesignQuery) -> tuple:
        """Open `query` to the page and wait, without the compute lock, for the page's action:
        ("accept", weights), ("undo", design) or ("stop",)."""
        prop = self._last if self._last is not None and torch.equal(self._last.env, query.envs[-1]) else None
        start = self._start_weights or query.suggestion or (prop.map_weights if prop else None) or {}
        self._start_weights = None
        picture = str(query.picture) if query.picture is not None else self._picture
        state = self.state
        start = {n: float(start.get(n, 1.0)) for n in query.names}
        self._set_phase("finding where each weight changes the plan (the sliders' ranges)")
        sliders = slider_ranges(query.envs[-1], start, query.names, query.unit, self.cfg)
        with self._cond:
            self.round += 1
            opened = _Open(self.round, query, prop, start, picture, sliders)
            self._open, self._picture = opened, picture
            self.phase = "waiting"
            self.error = None
            self._cond.notify_all()
            self._compute.release()
            try:
                while self._action is None:
                    self._cond.wait()
                action = self._action
                if action[0] == "accept":
                    self._action = None
                self._open = None
            except BaseException:
                self._compute.acquire()
                raise
        if action[0] == "accept":
            # the state before this answer, for Undo (the plan cache is shared, not copied)
            self._snapshots.append((copy.deepcopy(state, {id(self.cache): self.cache}), opened))
        self._compute.acquire()
        return action

    # ------------------------------------------------------------------ requests from the page

    def _current(self, round_id, token=None) -> _Open:
        """The open question if `round_id` (of the server run `token`, when the page sends it)
        names it, else a PageError (409) saying why not."""
        if isinstance(round_id, bool) or not isinstance(round_id, int):
            raise PageError(400, "'round' must be the integer round id the page shows")
        if token is not None and token != self.token:
            raise PageError(409, f"the server was restarted since this page showed round {round_id}: the answer "
                                 "is not recorded; the page now shows the round that is open")
        if self.error:
            raise PageError(409, self.error)
        if self._open is None:
            raise PageError(409, f"busy ({self.phase}); round {round_id} is closed: wait for the next proposal")
        if round_id != self._open.round:
            raise PageError(409, f"round {round_id} is no longer open (round {self._open.round} is): it was "
                                 "answered or undone, perhaps in another tab; the page now shows the open round")
        return self._open

    def _check_file(self) -> None:
        try:
            now = self.history_path.read_bytes()
        except OSError as e:
            raise PageError(409, f"cannot read the history file {self.history_path}: {e.strerror}; nothing was "
                                 "written") from None
        if now != self._file_bytes:
            raise PageError(409, f"the history file {self.history_path} was changed outside ird-serve since it "
                                 "was loaded; nothing was written: restart ird-serve to continue from the file")

    def _write(self, history: History) -> None:
        try:
            write_history(self.history_path, history)  # atomic: the old file stays on failure
            self._file_bytes = self.history_path.read_bytes()
        except OSError as e:
            raise PageError(500, f"could not write the history file {self.history_path} ({e.strerror}); "
                                 "it is as it was and nothing changed") from None

    def snapshot(self) -> dict:
        """What the page shows: the round, the phase, the open question."""
        with self._cond:
            op, state = self._open, self.state
            hist = state.history if state is not None else None
            out = {
                "round": op.round if op else None, "token": self.token, "phase": self.phase, "busy": op is None,
                "busy_seconds": round(time.monotonic() - self.busy_since, 1) if op is None else 0.0,
                "error": self.error, "method": self.method, "history": str(self.history_path),
                "rounds": str(self.rounds_dir), "designs": len(hist.designs) if hist else None,
                "mode": hist.mode if hist else None, "can_undo": bool(hist and hist.designs) and op is not None,
            }
            if op is not None:
                lo, hi = weight_range(self.cfg)
                out.update({
                    "names": list(op.query.names), "unit": op.query.unit, "range": [lo, hi],
                    "sliders": op.sliders,
                    "start": op.start, "map": op.proposal.map_weights if op.proposal else None,
                    "env": env_to_dict(op.query.envs[-1]),
                    "envs": [env_to_dict(e) for e in op.query.envs], "picture": op.picture,
                    "score": float(op.proposal.scores.max()) if op.proposal else None,
                    "reasked": op.proposal is None,
                })
        return out

    def plan(self, round_id, weights, token=None) -> dict:
        """Plan the open question's environments for the page's weights."""
        op = self._current(round_id, token)
        w = check_page_weights(weights, op.query.names, op.query.unit, self.cfg)
        full = weights_tensor(w)
        with self._compute:
            plan = plan_batch(full, op.query.envs, self.cfg.planner())
        return {"round": op.round, "weights": w, **plan_json(plan, op.query.envs, full)}

    def why(self, round_id, token=None) -> dict:
        """The posterior samples whose plans on the proposed environment diverge most."""
        op = self._current(round_id, token)
        if op.round in self._why:
            return self._why[op.round]
        state, env = self.state, op.query.envs[-1]
        with self._compute:
            parts = torch.unique(state.belief.particles, dim=0)
            rng = np.random.default_rng([self.seed, op.round])
            pick = rng.permutation(parts.shape[0])[:WHY_POOL - 1]
            pool = torch.cat([state.belief.map()[None], parts[torch.as_tensor(pick)]])
            full = state.space.full(pool).float()
            plan = plan_batch(full, env[None].expand(pool.shape[0], -1), self.cfg.planner())
        chosen = most_divergent(plan.states[:, 1:, :2], WHY_SHOWN)
        samples = []
        for i in chosen:
            one = plan_json(Plan(plan.controls[i:i + 1], plan.states[i:i + 1], plan.features[i:i + 1]),
                            env[None], full[i])
            samples.append({"weights": {n: float(v) for n, v in zip(state.space.names, pool[i])},
                            "map": i == 0, **one["plans"][0]})
        xy = plan.states[chosen, 1:, :2]
        spread = float((xy[:, None] - xy[None]).norm(dim=-1).mean(-1).max()) if len(chosen) > 1 else 0.0
        out = {"round": op.round, "samples": samples, "pool": int(pool.shape[0]), "spread": round(spread, 4)}
        self._why[op.round] = out
        return out

    def accept(self, round_id, weights, token=None) -> dict:
        """Append the answer to the history file, then hand it to the loop."""
        with self._cond:
            op = self._current(round_id, token)
            w = check_page_weights(weights, op.query.names, op.query.unit, self.cfg)
            self._check_file()
            self._write(self.state.history.with_design(Design(op.query.envs[-1], w)))
            self._action = ("accept", w)
            self._open = None  # closed now: a second Accept of this round is refused
            self.busy_since = time.monotonic()
            self.phase = "updating the belief"
            self._cond.notify_all()
            return {"accepted": op.round, "designs": len(self.state.history.designs) + 1, "weights": w}

    def undo(self, round_id, token=None) -> dict:
        """Remove the last design from the history file and ask about its environment again."""
        with self._cond:
            self._current(round_id, token)
            designs = self.state.history.designs
            if not designs:
                raise PageError(409, "nothing to undo: the history has no designs")
            self._check_file()
            self._write(History(self.state.history.mode, designs[:-1]))
            self._action = ("undo", designs[-1])
            self._open = None
            self.busy_since = time.monotonic()
            self.phase = "undoing the last answer"
            self._cond.notify_all()
            return {"undone": len(designs), "designs": len(designs) - 1}

    def wait_open(self, after: int = 0, timeout: float = 60.0) -> dict:
        """Block until a round later than `after` is open (or the loop stopped); the snapshot."""
        deadline = time.monotonic() + timeout
        with self._cond:
            while not (self._open is not None and self._open.round > after) and not self.error:
                left = deadline - time.monotonic()
                if left <= 0:
                    raise TimeoutError(f"no round after {after} within {timeout:g} s ({self.phase})")
                self._cond.wait(left)
        return self.snapshot()


class WebDesigner:
    """The designer at the page: `respond` opens the query to the page and returns its answer
    (None ends the loop: an Undo or the server stopping)."""

    def __init__(self, session: DesignSession):
        self.session = session

    def respond(self, query: DesignQuery) -> dict[str, float] | None:
        action = self.session.publish(query)
        return action[1] if action[0] == "accept" else None
