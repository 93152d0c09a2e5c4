"""Iterative (online) preference learning, thesis §3.6 and Fig. 3.15 (after Christiano et al. 2017).

Start from an offline preference set, a reward fitted to it and a policy optimised for that
reward. Every round: sample `new` trajectories from the latest policy, label every pair between
them and the training trajectories (offline and earlier rounds') and among themselves, append
those pairs to the training split, fine-tune the reward for `reward_epochs` epochs (warm start,
best validation epoch kept) and the policy for `policy_iterations` iterations of its learner (warm
start: PPO's batch or SAC's `iteration_steps` per iteration; SAC's replay buffer starts empty every
round and fills from the warm-started policy's own actions), then record the test error on the
fixed test split and the policy's true return and success. The thesis: 10 trajectories, 10
epochs, 100 iterations, 50 rounds, PPO for the assistive tasks and SAC for Reacher.

Acquisition `all` labels all those pairs (the thesis). `disagreement` labels only the `queries`
new pairs on which an ensemble of `ensemble` reward nets (fitted on the current training pairs
with different seeds) disagrees most (std of their P(j preferred)), the ensemble-disagreement
query selection of PEBBLE / B-Pref and imitation's preference comparisons.

Resumable: after every round (round 0: the start) `OUT/round-K/state` (kind
"reward-iterate-round") is written, after the round's reward and policy: the round's new
trajectories and the pairs it appended to the training split (pairs, teacher and oracle labels),
the numpy generator's state after the round, the round's record, and the run's key (the config
less `rounds`, the fit config, the policy sets and digests of the three inputs). The reward and
policy after round K are `OUT/round-K/{reward,policy}`; no optimiser state outlives a round
(each round's fits start a fresh Adam from the warm-started weights) and the torch generators
are seeded per round from `seed + K`, so the numpy generator is the only randomness carried
from round to round. `iterate` on an OUT that holds such states replays them (the dataset grows
by the saved trajectories and pairs exactly as it grew) and goes on from the last one: the
resumed run equals the uninterrupted one bit for bit. A kill mid-round loses that round only
(its partial reward or policy is rewritten when the round is redone); a state of another key is
refused. Rounds may be added (a larger `rounds` continues a finished run); a run with all its
rounds is not rerun.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch

from hrirobust.core import progress
from hrirobust.core.artifacts import artifact_kind, load_artifact, manifest_sha256, write_artifact
from hrirobust.core.config import check_positive
from hrirobust.core.errors import UsageError
from hrirobust.core.trajectories import Trajectories
from hrirobust.prefs.dataset import PairSet, PreferenceDataset, label_pairs
from hrirobust.prefs.teachers import make_teacher
from hrirobust.reward.fit import FitConfig, evaluate_pairs, fit_bradley_terry, prepare
from hrirobust.reward.model import LoadedReward, save_reward

ACQUISITIONS = ("all", "disagreement")
KIND = "reward-iterate"
SCHEMA = 1
STATE_KIND = "reward-iterate-round"
STATE_SCHEMA = 1
NOT_IN_KEY = ("rounds",)
"""IterateConfig keys a resumed run may change: more rounds continue a run."""


@dataclasses.dataclass(frozen=True)
class IterateConfig:
    rounds: int = 50
    """Rounds of (sample, label, fine-tune reward, fine-tune policy) (thesis: 50)."""
    new: int = 10
    """Trajectories sampled from the latest policy per round (thesis: 10)."""
    reward_epochs: int = 10
    """Reward fine-tuning epochs per round (thesis: 10)."""
    policy_iterations: int = 100
    """Learner iterations of policy fine-tuning per round (thesis: 100)."""
    algo: str | None = None
    """The policy's learner, ppo or sac (None: that of the starting policy; each round warm-starts
    from the last round's policy, so a given one must match it)."""
    acquisition: str = "all"
    """all: label every new pair (thesis); disagreement: the `queries` pairs an ensemble disagrees on most."""
    queries: int = 200
    """Pairs labelled per round under acquisition=disagreement."""
    ensemble: int = 3
    """Reward nets in the disagreement ensemble."""
    eval_episodes: int = 100
    """Deterministic evaluation episodes of each round's policy."""
    seed: int = 0
    """Seeds sampling, labelling and the fits."""

    def __post_init__(self):
        check_positive(self, "rounds", "new", "reward_epochs", "policy_iterations", "queries", "ensemble",
                       "eval_episodes")
        if self.algo is not None and self.algo not in ("ppo", "sac"):
            raise UsageError(f"--algo {self.algo!r}: use ppo or sac")
        if self.acquisition not in ACQUISITIONS:
            raise UsageError(f"--acquisition {self.acquisition!r}: use one of {', '.join(ACQUISITIONS)}")


def new_pairs(train_index: np.ndarray, new_index: np.ndarray) -> np.ndarray:
    """(m, 2) every pair (old, new) and every pair inside `new_index`."""
    a, b = np.meshgrid(train_index, new_index, indexing="ij")
    cross = np.stack([a.ravel(), b.ravel()], axis=1)
    i, j = np.triu_indices(len(new_index), k=1)
    inside = np.stack([new_index[i], new_index[j]], axis=1)
    return np.concatenate([cross, inside]).astype(np.int32)


def extend(ds: PreferenceDataset, new: Trajectories, pairs_fn, rng: np.random.Generator) -> PreferenceDataset:
    """`ds` with `new` appended to its trajectories and the pairs `pairs_fn(train_index, new_index)`
    labelled by its teacher appended to the training split (val and test unchanged)."""
    n0 = len(ds.trajectories)
    trajs = Trajectories.concat([ds.trajectories, new])
    new_index = np.arange(n0, n0 + len(new), dtype=np.int32)
    tr = ds.splits["train"]
    pairs = pairs_fn(tr.index, new_index)
    t = {k: v for k, v in ds.teacher.items() if k != "mean_return"}
    teacher = make_teacher(t.get("kind", "oracle"), **{k: t.get(k) for k in
                                                      ("beta", "gamma", "skip_threshold", "equal_threshold", "mistake_eps")
                                                      if isinstance(t.get(k), (int, float))})
    label, oracle, keep = label_pairs(trajs, pairs, teacher, rng, float(ds.teacher.get("mean_return", trajs.returns.mean())))
    return append_round(ds, new, pairs[keep], label[keep], oracle[keep])


def append_round(ds: PreferenceDataset, new: Trajectories, pairs: np.ndarray, label: np.ndarray,
                 oracle: np.ndarray) -> PreferenceDataset:
    """`ds` with `new` appended to its trajectories and to the training split's index, and the
    labelled `pairs` appended to the training split's pairs (what `extend` does after labelling,
    and what a resumed run replays from a round's state)."""
    n0 = len(ds.trajectories)
    trajs = Trajectories.concat([ds.trajectories, new])
    new_index = np.arange(n0, n0 + len(new), dtype=np.int32)
    tr = ds.splits["train"]
    train = PairSet(index=np.concatenate([tr.index, new_index]), pairs=np.concatenate([tr.pairs, pairs]),
                    label=np.concatenate([tr.label, label]), oracle=np.concatenate([tr.oracle, oracle]))
    return dataclasses.replace(ds, trajectories=trajs, splits={**ds.splits, "train": train})


def disagreement_pairs(ds: PreferenceDataset, columns: np.ndarray, fit_cfg: FitConfig, cfg: IterateConfig,
                       candidates: np.ndarray, rng_seed: int) -> np.ndarray:
    """The `cfg.queries` candidate pairs with the largest std of P(j preferred) across an ensemble."""
    if len(candidates) <= cfg.queries:
        return candidates
    x, mask = prepare(ds, columns)
    probs = []
    for k in range(cfg.ensemble):
        member = fit_bradley_terry(ds, columns, dataclasses.replace(fit_cfg, seed=rng_seed * 97 + k,
                                                                    max_epochs=cfg.reward_epochs))
        with torch.no_grad():
            ret = member.net.returns(x, mask).numpy()
        d = ret[candidates[:, 1]] - ret[candidates[:, 0]]
        probs.append(1.0 / (1.0 + np.exp(-np.clip(d, -50, 50))))
    score = np.std(np.stack(probs), axis=0)
    return candidates[np.argsort(-score, kind="stable")[:cfg.queries]]


def iterate(ds: PreferenceDataset, reward_dir: str | os.PathLike, policy_dir: str | os.PathLike,
            fit_cfg: FitConfig, cfg: IterateConfig, out: str | os.PathLike, policy_sets: list[str] = (),
            on_round: Callable[[list[dict]], None] | None = None) -> list[dict]:
    """Run the loop; round k's reward and policy artifacts go to OUT/round-k/{reward,policy}, its
    resumable state to OUT/round-k/state (module docstring).

    Returns one record per round (round 0: the starting reward and policy): pairs, test
    accuracy and error, the policy's learned and true return and success. `on_round` is called
    with the records so far after round 0 (or the last round a resumed run found) and after every
    round (the CLI rewrites its summary there, so a stopped run keeps the rounds it finished).
    An OUT that holds the states of an earlier run of the same key is resumed from its last
    round; one whose states have another key, or that has all `cfg.rounds` rounds, is a UsageError.
    """
    from hrirobust.rl.policies import load_policy
    from hrirobust.rl.rollout import evaluate, rollout
    from hrirobust.rl.train import resolve_train_config, train_policy

    out = Path(out)
    rew = LoadedReward(reward_dir)
    rew.check_env(ds.env_id)
    rew.check_features(ds.trajectories.feature_names)
    cols = rew.columns
    net = rew.net
    pol_path = str(policy_dir)
    pol = load_policy(pol_path)
    if pol.env_id != ds.env_id:
        raise UsageError(f"--policy {policy_dir} acts in {pol.env_id}, not the preferences' {ds.env_id}")
    algo = pol.spec().get("algo", "ppo")
    if cfg.algo is not None and cfg.algo != algo:
        raise UsageError(f"--algo {cfg.algo}: --policy {policy_dir} is a {algo} policy, and every round warm-starts "
                         f"from the last; give a {cfg.algo} policy (policy-train --algo {cfg.algo}) or --algo {algo}")
    rng = np.random.default_rng(cfg.seed)
    fit_cfg = dataclasses.replace(fit_cfg, max_epochs=cfg.reward_epochs, patience=cfg.reward_epochs)
    key = run_key(ds, reward_dir, policy_dir, fit_cfg, cfg, algo, policy_sets)
    if is_run(out):
        ds, records = resume_rounds(out, ds, key, rng, cfg.rounds)
        done = records[-1]["round"]
        if done:
            rdir = out / f"round-{done}" / "reward"
            net = LoadedReward(rdir, what="round state").net
            pol_path = str(out / f"round-{done}" / "policy")
            pol = load_policy(pol_path)
    else:
        x, mask = prepare(ds, cols)
        ev = evaluate(pol, ds.env_id, cfg.eval_episodes, np.random.default_rng(cfg.seed + 1),
                      reward_fn=rew.reward_fn())
        records = [_record(0, ds, net, x, mask, ev)]
        save_round_state(out, 0, key, records[-1], rng, None, None)
    if on_round is not None:
        on_round(records)
    first = records[-1]["round"] + 1
    with progress.task("reward-iterate", total=cfg.rounds) as bar:
        bar.advance(first - 1)
        for k in range(first, cfg.rounds + 1):
            new = rollout(pol, ds.env_id, cfg.new, rng, deterministic=False)
            n_train = len(ds.splits["train"])
            if cfg.acquisition == "all":
                ds = extend(ds, new, new_pairs, rng)
            else:
                grown = extend(ds, new, lambda a, b: np.zeros((0, 2), np.int32), rng)
                n0 = len(ds.trajectories)
                cand = new_pairs(grown.splits["train"].index[:-cfg.new], np.arange(n0, n0 + cfg.new, dtype=np.int32))
                chosen = disagreement_pairs(grown, cols, fit_cfg, cfg, cand, cfg.seed + k)
                ds = extend(ds, new, lambda a, b, c=chosen: c, rng)
            res = fit_bradley_terry(ds, cols, dataclasses.replace(fit_cfg, seed=cfg.seed + k), init=net)
            rdir = out / f"round-{k}" / "reward"
            save_reward(rdir, res.net, cols, fit_cfg.hidden, ds.trajectories, config=fit_cfg, inputs=[reward_dir],
                        metrics=res.metrics, history=res.history, meta=res.meta)
            # the saved weights go on, so a resumed run (which has only those) continues the same
            net = LoadedReward(rdir).net
            # the warm start fixes the net's shape; the env preset gives the learner's iteration
            shape = {"hidden": tuple(pol.hidden), "activation": pol.activation}
            probe = resolve_train_config(None, list(policy_sets), env=ds.env_id, algo=algo, **shape)
            per_iter = probe.sac.batch_steps if algo == "sac" else probe.ppo.batch_size
            pcfg = resolve_train_config(None, list(policy_sets), env=ds.env_id, algo=algo, reward=str(rdir),
                                        init=pol_path, total_steps=cfg.policy_iterations * per_iter,
                                        seed=cfg.seed + k, eval_episodes=cfg.eval_episodes, **shape)
            pdir = out / f"round-{k}" / "policy"
            train_policy(pcfg, pdir, fresh=True, reward_fn=LoadedReward(rdir).reward_fn())
            pol_path = str(pdir)
            pol = load_policy(pol_path)
            x, mask = prepare(ds, cols)
            ev = evaluate(pol, ds.env_id, cfg.eval_episodes, np.random.default_rng(cfg.seed + 1),
                          reward_fn=LoadedReward(rdir).reward_fn())
            records.append(_record(k, ds, net, x, mask, ev))
            tr = ds.splits["train"]
            save_round_state(out, k, key, records[-1], rng, new,
                             (tr.pairs[n_train:], tr.label[n_train:], tr.oracle[n_train:]))
            if on_round is not None:
                on_round(records)
            bar.advance(1, test_err=records[-1]["test_error"], success=records[-1]["success"])
    return records


def round_state_path(out: str | os.PathLike, k: int) -> Path:
    """Where round `k`'s resumable state lives: OUT/round-k/state."""
    return Path(out) / f"round-{k}" / "state"


def is_run(out: str | os.PathLike) -> bool:
    """Whether `out` holds a reward-iterate run's states (its round 0 state at least)."""
    return artifact_kind(round_state_path(out, 0)) == STATE_KIND


def last_round(out: str | os.PathLike) -> int | None:
    """The last round K with a state in `out` (states 0..K, none missing), None when there is none."""
    k = -1
    while artifact_kind(round_state_path(out, k + 1)) == STATE_KIND:
        k += 1
    return None if k < 0 else k


def _dataset_digest(ds: PreferenceDataset) -> str:
    """sha256 of a preference set's trajectories, splits and teacher: the run's starting data."""
    h = hashlib.sha256()
    for name, a in sorted(ds.trajectories.arrays().items()):
        h.update(name.encode())
        h.update(np.ascontiguousarray(a).tobytes())
    for split in sorted(ds.splits):
        ps = ds.splits[split]
        for a in (ps.index, ps.pairs, ps.label, ps.oracle):
            h.update(split.encode())
            h.update(np.ascontiguousarray(a).tobytes())
    h.update(json.dumps(ds.teacher, sort_keys=True, default=str).encode())
    return h.hexdigest()


def run_key(ds: PreferenceDataset, reward_dir, policy_dir, fit_cfg: FitConfig, cfg: IterateConfig, algo: str,
            policy_sets=()) -> dict:
    """What a resumed run must share with the run that wrote OUT's states: the config less
    `NOT_IN_KEY` (the learner resolved), the fit config, the policy sets and the three inputs."""
    it = {f.name: getattr(cfg, f.name) for f in dataclasses.fields(cfg) if f.name not in NOT_IN_KEY}
    it["algo"] = algo
    key = {"iterate": it, "fit": dataclasses.asdict(fit_cfg), "policy_sets": list(policy_sets),
           "prefs": _dataset_digest(ds), "reward": manifest_sha256(reward_dir),
           "policy": manifest_sha256(policy_dir)}
    return json.loads(json.dumps(key, default=str))


def save_round_state(out: str | os.PathLike, k: int, key: dict, record: dict, rng: np.random.Generator,
                     new: Trajectories | None, pairs: tuple[np.ndarray, np.ndarray, np.ndarray] | None) -> None:
    """Write round `k`'s state (atomically: a kill mid-write leaves the last round's intact)."""
    with write_artifact(round_state_path(out, k), STATE_KIND, STATE_SCHEMA, config=key) as w:
        if new is not None and pairs is not None:
            w.save_npz(new.arrays(), "trajectories.npz")
            w.meta["trajectories"] = new.meta()
            w.save_npz(dict(zip(("pairs", "label", "oracle"), pairs)), "pairs.npz")
        w.save_json({"round": k, "record": record, "numpy_rng": rng.bit_generator.state}, "state.json")
        w.meta["round"] = k


def _key_diff(saved: dict, now: dict, prefix: str = "") -> list[str]:
    keys = sorted(set(saved) | set(now))
    diff = []
    for k in keys:
        a, b = saved.get(k), now.get(k)
        if isinstance(a, dict) and isinstance(b, dict):
            diff += _key_diff(a, b, f"{prefix}{k}.")
        elif a != b:
            diff.append(f"{prefix}{k}")
    return diff


@dataclasses.dataclass(frozen=True)
class RoundState:
    """One round's state as `save_round_state` wrote it."""

    round: int
    key: dict
    """The run's key (`run_key`)."""
    record: dict
    numpy_rng: dict
    """The numpy generator's `bit_generator.state` after the round."""
    new: Trajectories | None
    """The round's new trajectories (None for round 0)."""
    pairs: tuple[np.ndarray, np.ndarray, np.ndarray] | None
    """(pairs, label, oracle) the round appended to the training split (None for round 0)."""


def load_round_state(path: str | os.PathLike) -> RoundState:
    """Read a round's state (kind "reward-iterate-round"); anything damaged is a UsageError."""
    from hrirobust.core.trajectories import trajectories_from_npz

    art = load_artifact(path, STATE_KIND, STATE_SCHEMA, what="round state")
    state = art.load_json("state.json")
    with art.reading("state.json"):
        k = int(state["round"])
        record = dict(state["record"])
        rng = np.random.default_rng(0)
        rng.bit_generator.state = state["numpy_rng"]  # refuses a damaged state here, not later
        if not isinstance(art.config, dict) or k < 0:
            raise ValueError("no key or a negative round")
    new = pairs = None
    if k:
        arrays = art.load_npz("pairs.npz", {"pairs": ("M", 2), "label": ("M",), "oracle": ("M",)})
        pairs = (arrays["pairs"], arrays["label"], arrays["oracle"])
        with art.reading("meta.trajectories"):
            new = trajectories_from_npz(art.load_npz("trajectories.npz"), art.meta["trajectories"],
                                        f"{art.path}/trajectories.npz")
    return RoundState(k, art.config, record, rng.bit_generator.state, new, pairs)


def resume_rounds(out: Path, ds: PreferenceDataset, key: dict, rng: np.random.Generator,
                  rounds: int) -> tuple[PreferenceDataset, list[dict]]:
    """Replay OUT's round states onto the starting `ds` and set `rng` to the last one's state;
    returns the grown dataset and the records of rounds 0..K. Another key, a state in the wrong
    folder or a run that already has `rounds` rounds is a UsageError saying what to do."""
    done = last_round(out) or 0
    records: list[dict] = []
    for k in range(done + 1):
        path = round_state_path(out, k)
        st = load_round_state(path)
        diff = _key_diff(st.key, key)
        if diff:
            raise UsageError(f"--out {out} holds a reward-iterate run started with other settings or inputs "
                             f"({', '.join(diff)} differ); rerun with the flags and inputs it was started with "
                             "to resume it, or give a new --out")
        if st.round != k:
            raise UsageError(f"{path} holds the state of round {st.round}, not {k}; it was moved or edited: "
                             "give a new --out")
        records.append(st.record)
        if st.new is not None and st.pairs is not None:
            if st.new.feature_names != ds.trajectories.feature_names:
                raise UsageError(f"{path}: its trajectories have other features than --prefs; give a new --out")
            ds = append_round(ds, st.new, *st.pairs)
        rng.bit_generator.state = st.numpy_rng
    if done >= rounds:
        raise UsageError(f"--out {out} holds a finished reward-iterate run ({done} rounds); choose a new folder, "
                         f"or give --rounds above {done} to continue it")
    return ds, records


def _record(k: int, ds: PreferenceDataset, net, x, mask, ev: dict[str, Any]) -> dict:
    te = evaluate_pairs(net, x, mask, ds.splits["test"])
    return {"round": k, "train_pairs": len(ds.splits["train"]), "test_accuracy": te["accuracy"],
            "test_error": 1.0 - te["accuracy"], "learned_return": ev.get("learned_return_mean"),
            "true_return": ev.get("true_return_mean"), "success": ev.get("success_rate")}


def write_summary(out: str | os.PathLike, records: list[dict], cfg: IterateConfig, fit_cfg: FitConfig,
                  inputs: tuple[Any, Any, Any]) -> None:
    """OUT/summary of the rounds so far (rounds.csv, rounds.png, the final reward and policy,
    `rounds_done`), rewritten after every round so a stopped run keeps the rounds it finished.
    `inputs`: the (prefs, reward, policy) the run started from."""
    out = Path(out)
    _, reward, policy = inputs
    last = records[-1]
    done = int(last["round"])
    with write_artifact(out / "summary", KIND, SCHEMA, config=cfg, inputs=list(inputs)) as w:
        w.save_csv(records, "rounds.csv")
        plot_rounds(records, w.file("rounds.png"))
        w.meta["final_reward"] = str(out / f"round-{done}" / "reward") if done else str(reward)
        w.meta["final_policy"] = str(out / f"round-{done}" / "policy") if done else str(policy)
        w.meta["schedule"] = fit_cfg.schedule
        w.metrics["rounds_done"] = done
        w.metrics.update({f"final/{k}": v for k, v in last.items() if k != "round"})
        w.metrics.update({f"start/{k}": v for k, v in records[0].items() if k != "round"})


def run_iterate(prefs: str | os.PathLike, reward: str | os.PathLike, policy: str | os.PathLike,
                cfg: IterateConfig, out: str | os.PathLike, schedule: str | None = None) -> list[dict]:
    """reward-iterate: the loop from the preference set, reward and policy at these paths, the
    reward fine-tuned as it was fitted (its features, width, lr, weight decay) with `schedule`
    (default batched); OUT/summary is rewritten after every round. An OUT with the round states
    of the same command (`is_run`) is resumed from its last round. Returns the round records."""
    from hrirobust.prefs.dataset import load_dataset

    out = Path(out)
    if out.exists() and (not out.is_dir() or (any(out.iterdir()) and not is_run(out))):
        raise UsageError(f"--out {out} exists and is not empty (and holds no reward-iterate run to resume); "
                         "choose a new folder")
    ds = load_dataset(prefs)
    start = load_artifact(reward, "reward", what="--reward")
    fc = start.config
    fit_cfg = FitConfig(features=fc.get("features", "full"), hidden=tuple(start.need("meta.hidden", list)),
                        lr=fc.get("lr", 1e-2), weight_decay=fc.get("weight_decay", 1e-4),
                        schedule=schedule or "batched", seed=cfg.seed)
    return iterate(ds, reward, policy, fit_cfg, cfg, out,
                   on_round=lambda records: write_summary(out, records, cfg, fit_cfg, (prefs, reward, policy)))


def plot_rounds(records: list[dict], path: str | os.PathLike) -> None:
    """Fig. 3.15's shape: test error, true return and success per round."""
    from hrirobust.core.plots import save_figure, subplots

    r = [rec["round"] for rec in records]
    fig, axes = subplots(1, 3, figsize=(11, 3.2))
    for ax, key, title in zip(axes, ("test_error", "true_return", "success"),
                              ("test error (1 - accuracy)", "true return", "success rate")):
        ax.plot(r, [rec[key] for rec in records], marker="o", ms=3)
        ax.set_xlabel("round")
        ax.set_title(title)
        ax.grid(alpha=0.3)
    save_figure(fig, path, dpi=120)
