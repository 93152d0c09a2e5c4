"""`hrirobust bench ird-serve`: the designer page's latency, measured through its HTTP API.

Runs `ird-serve`'s app (`hrirobust.ird.serve`) under starlette's TestClient on a one-design
joint history with the belief and proposal at 500 particles x 64 candidates (quick: 100 x 16)
and the compiled planner, then times what a designer waits for: a slider move (POST /api/plan
with new weights, until the plan of every environment of the round is back), the "why this
environment" samples, and Accept (POST /api/accept until the next round is open: history write,
belief update, information gain over the candidates, the round's artifacts). The peer of a
slider move is the bare planner call on the same environments and weights, in the same run:
the difference is the API's cost. Compile time is reported apart (once per process).
"""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path

import numpy as np

NAME = "ird-serve"
DESCRIPTION = "ird-serve page latency via its HTTP API: slider move -> plan, accept -> next proposal (500 x 64)"
PHASES = {"updating the belief": "belief", "choosing the next environment": "propose", "saving": "artifacts",
          "finding where each weight changes the plan (the sliders' ranges)": "slider_ranges"}
ENV = {"car0": [0.0, 0.75], "car1": [-0.13, 1.0], "cone0": [0.13, 0.5], "cone1": [-0.13, 1.5]}


def _ms(xs: list[float]) -> dict:
    a = np.asarray(xs) * 1000
    return {"median": round(float(np.median(a)), 1), "p95": round(float(np.percentile(a, 95)), 1),
            "max": round(float(a.max()), 1), "n": len(xs)}


def run(quick: bool = False) -> dict:
    import torch
    import yaml
    from starlette.testclient import TestClient

    from hrirobust.envs.driving import core
    from hrirobust.ird.loop import DesignConfig, weights_tensor
    from hrirobust.ird.planner import plan_batch
    from hrirobust.ird.serve import create_app
    from hrirobust.ird.session import DesignSession

    particles, candidates = (100, 16) if quick else (500, 64)
    moves, accepts = (8, 1) if quick else (40, 3)
    cfg = DesignConfig(particles=particles, candidates=candidates)
    rng = np.random.default_rng(0)
    out: dict = {"particles": particles, "candidates": candidates, "torch_threads": torch.get_num_threads(),
                 "load_average_1min": round(os.getloadavg()[0], 2)}
    with tempfile.TemporaryDirectory() as tmp:
        hist = Path(tmp) / "design.yaml"
        hist.write_text(yaml.safe_dump({"mode": "joint", "designs": [{"env": ENV, "weights": dict(core.TRUE_WEIGHTS)}]}))
        session = DesignSession(hist, cfg, "infogain", Path(tmp) / "design.proposal", seed=0)
        t0 = time.perf_counter()
        with TestClient(create_app(session)) as client:
            st = session.wait_open(0, timeout=3600)
            out["first_proposal_seconds"] = round(time.perf_counter() - t0, 2)  # includes compiling
            names = [n for n in st["names"] if n != st["unit"]]
            lo, hi = np.log(st["range"])
            w = dict(st["start"])
            client.post("/api/plan", json={"round": st["round"], "weights": w})  # warm
            api, lib = [], []
            for i in range(moves):
                n = names[i % len(names)]
                w[n] = float(np.exp(np.clip(np.log(w[n]) + rng.normal(0, 1.0), lo, hi)))
                t1 = time.perf_counter()
                r = client.post("/api/plan", json={"round": st["round"], "weights": w})
                api.append(time.perf_counter() - t1)
                assert r.status_code == 200, r.text
                envs = session._open.query.envs
                t1 = time.perf_counter()
                plan_batch(weights_tensor(w), envs, cfg.planner())
                lib.append(time.perf_counter() - t1)
            out["slider_envs"] = len(st["envs"])
            out.update({f"slider_ms_{k}": v for k, v in _ms(api).items() if k != "n"})
            out.update({f"planner_ms_{k}": v for k, v in _ms(lib).items() if k != "n"})
            out["slider_moves"] = moves
            t1 = time.perf_counter()
            assert client.get(f"/api/why?round={st['round']}").status_code == 200
            out["why_ms"] = round((time.perf_counter() - t1) * 1000, 1)
            waits, phases = [], {}
            for _ in range(accepts):
                t1 = time.perf_counter()
                r = client.post("/api/accept", json={"round": st["round"], "weights": st["start"]})
                assert r.status_code == 200, r.text
                phase, since = "updating the belief", t1
                while True:  # as the page does: poll the state until the next round is open
                    nxt = client.get("/api/state").json()
                    now = time.perf_counter()
                    if nxt["phase"] != phase:  # seconds in each phase the page shows, summed
                        key = PHASES.get(phase.split(":")[0].split(" round")[0], phase)
                        phases[key] = phases.get(key, 0.0) + now - since
                        phase, since = nxt["phase"], now
                    if not nxt["busy"] and nxt["round"] > st["round"]:
                        break
                    if nxt["error"]:
                        raise RuntimeError(nxt["error"])
                    time.sleep(0.02)
                waits.append(now - t1)
                st = nxt
            out.update({f"accept_{k}_seconds_mean": round(v / accepts, 2) for k, v in phases.items()})
            out["accept_seconds"] = [round(x, 2) for x in waits]
            out["accept_seconds_median"] = round(float(np.median(waits)), 2)
            out["designs_at_end"] = st["designs"]
    return out
