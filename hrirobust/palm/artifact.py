"""The palm-model artifact: writing and loading a trained (or adapted) PALM robot.

One concern: the artifact's format (kind "palm-model", schema 1): `policy.safetensors`, the
policy spec, the learner env (`env_id`, `env_kwargs`, `window`, `human_signal`) and the training
members in the manifest's meta (a model written before `human_signal` was recorded read the
human's action: "action"), and `train.csv` (one row per PPO iteration). Readers (`palm-eval`,
`palm-adapt`, `hrirobust.palm.load_model`) load robots here without importing the trainer.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from hrirobust.palm.history import HistoryVecEnv
from hrirobust.palm.model import PalmPolicy, palm_policy_from_spec

KIND = "palm-model"
SCHEMA = 1


def save_model(out, policy: PalmPolicy, cfg: Any, env_id: str, env_kwargs: dict, members: list[dict],
               history: list[dict], metrics: dict) -> None:
    """Write the palm-model artifact of `policy`, trained by `cfg` (a `hrirobust.palm.train.PalmConfig`,
    taken as it is so that this module needs no trainer) on `members`."""
    from hrirobust.core.artifacts import write_artifact

    with write_artifact(out, KIND, SCHEMA, config=cfg, inputs=[cfg.population]) as w:
        w.save_tensors(policy.state_dict(), "policy.safetensors")
        w.meta.update({"env_id": env_id, "env_kwargs": env_kwargs, "window": cfg.window,
                       "human_signal": cfg.human_signal, "method": cfg.method,
                       "ablation": cfg.ablation, "c_kl": cfg.weights().c_kl, "spec": policy.spec(), "seed": cfg.seed,
                       "label": cfg.label,
                       "population": str(cfg.population),
                       "train_members": [{"name": m["name"], "params": m["params"], "c_p": m["c_p"]} for m in members]})
        w.metrics.update(metrics)
        if history:
            w.save_csv(list(history), "train.csv")


def save_adapted(out, source: str | Path, policy: PalmPolicy, metrics: dict) -> None:
    """Write `policy`, adapted from the palm-model at `source` (palm-adapt), as a palm-model at
    `out`: the source's config and meta with the new weights and spec, its metrics with
    `metrics` added; the source model and its population are the inputs."""
    from hrirobust.core.artifacts import load_artifact, write_artifact

    art = load_artifact(source, KIND, SCHEMA, what="--model")
    inputs = [p for p in (art.meta.get("population"),) if p and Path(p).is_dir()] + [source]
    with write_artifact(out, KIND, SCHEMA, config=art.config, inputs=inputs) as w:
        w.save_tensors(policy.state_dict(), "policy.safetensors")
        w.meta.update({**art.meta, "spec": policy.spec()})
        w.metrics.update({**art.metrics, **metrics})


def human_signal_of(meta: dict) -> str:
    """What the model's window records as the human's action (`hrirobust.palm.history`); models
    written before it was recorded read the action ("action")."""
    return str(meta.get("human_signal", "action"))


def load_model(path: str | Path, what: str = "--model"):
    """A palm-model artifact: (policy, wrap, meta). `wrap(env)` gives a two-agent env the window
    the policy reads (`HistoryVecEnv(env, window, human_signal)`); `meta` holds `env_id` and
    `env_kwargs`."""
    from hrirobust.core.artifacts import load_artifact

    art = load_artifact(path, KIND, SCHEMA, what=what)
    meta = dict(art.meta)
    art.need("meta.env_id", str)
    window = art.need("meta.window", int)
    state = art.load_tensors("policy.safetensors")
    with art.reading("meta.spec"):
        policy = palm_policy_from_spec(art.need("meta.spec", dict), state, str(art.path / "policy.safetensors"))
    policy.env_id, policy.agent = meta["env_id"], "robot"
    policy.deployed = True  # consumers give it the window alone (`obs_dim`)

    def wrap(env):
        return HistoryVecEnv(env, window, human_signal_of(meta))

    return policy, wrap, meta
