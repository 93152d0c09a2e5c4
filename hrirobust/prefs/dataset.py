"""Preference datasets: trajectories stored once, pairs as indices into them.

A dataset holds one `Trajectories` set and three disjoint splits of it (train, validation,
test). Every unordered pair of trajectories inside a split is a query; the teacher's answer is
`label` = probability that the second trajectory of the pair is preferred. Pairs never cross
splits, so no test trajectory is seen in training.

Artifact kind "preferences": `trajectories.npz` (the Trajectories arrays) and `pairs.npz`
(`{split}_pairs` (m, 2) int32, `{split}_label` (m,) float32, `{split}_oracle` (m,) float32 and
`{split}_index` (n_split,) int32 for split in train, val, test).
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Iterable
from typing import Any

import numpy as np

from hrirobust.core.artifacts import load_artifact, write_artifact
from hrirobust.core.errors import UsageError, warn
from hrirobust.core.trajectories import Trajectories
from hrirobust.prefs.teachers import Teacher

KIND = "preferences"
SCHEMA = 1
SPLITS = ("train", "val", "test")


@dataclasses.dataclass(frozen=True)
class PairSet:
    """The labelled queries of one split."""

    index: np.ndarray
    """(n_split,) indices of this split's trajectories in the dataset."""
    pairs: np.ndarray
    """(m, 2) int indices (i, j) into the dataset's trajectories."""
    label: np.ndarray
    """(m,) float32 teacher's probability that trajectory j is preferred to i."""
    oracle: np.ndarray
    """(m,) float32 the rational teacher's label for the same pairs."""

    def __post_init__(self):
        m = self.pairs.shape[0]
        if self.pairs.ndim != 2 or self.pairs.shape[1] != 2:
            raise ValueError(f"pairs has shape {self.pairs.shape}, expected (m, 2)")
        if self.label.shape != (m,) or self.oracle.shape != (m,):
            raise ValueError("label and oracle must have shape (m,)")

    def __len__(self) -> int:
        return self.pairs.shape[0]

    @property
    def disagreement(self) -> float:
        """Fraction of labels that disagree with the oracle (soft labels count half)."""
        return float(np.abs(self.label - self.oracle).mean()) if len(self) else 0.0


@dataclasses.dataclass(frozen=True)
class PreferenceDataset:
    trajectories: Trajectories
    splits: dict[str, PairSet]
    teacher: dict[str, Any]
    """The teacher's parameters, for the record."""

    @property
    def env_id(self) -> str:
        return self.trajectories.env_id


def all_pairs(index: np.ndarray) -> np.ndarray:
    """(n*(n-1)/2, 2) every unordered pair (i < j position-wise) of the given indices."""
    i, j = np.triu_indices(len(index), k=1)
    return np.stack([index[i], index[j]], axis=1).astype(np.int32)


def label_pairs(trajs: Trajectories, pairs: np.ndarray, teacher: Teacher,
                rng: np.random.Generator, mean_return: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Teacher labels, oracle labels and the keep mask for `pairs` of `trajs`."""
    r, m = trajs.rewards, trajs.mask
    a, b = pairs[:, 0], pairs[:, 1]
    ans = teacher.respond(r[a], r[b], m[a], m[b], rng, mean_return=mean_return)
    oracle = Teacher().respond(r[a], r[b], m[a], m[b], rng, mean_return=mean_return).label
    return ans.label, oracle, ans.keep


def build_dataset(trajs: Trajectories, n_val: int, n_test: int, teacher: Teacher,
                  rng: np.random.Generator) -> PreferenceDataset:
    """Split `trajs` into disjoint train/val/test trajectory sets and label all pairs in each.

    The split is a random permutation (so every split mixes all noise levels); the skip and
    equal thresholds are scaled by the mean true return of all trajectories.
    """
    n = len(trajs)
    if n_val < 2 or n_test < 2 or n - n_val - n_test < 2:
        raise UsageError(
            f"{n} trajectories cannot be split into train, --val {n_val} and --test {n_test} "
            "with at least 2 each; lower --val/--test or raise --size"
        )
    perm = rng.permutation(n)
    parts = {"val": np.sort(perm[:n_val]), "test": np.sort(perm[n_val:n_val + n_test]),
             "train": np.sort(perm[n_val + n_test:])}
    mean_return = float(trajs.returns.mean())
    splits = {}
    for name in SPLITS:
        idx = parts[name].astype(np.int32)
        pairs = all_pairs(idx)
        label, oracle, keep = label_pairs(trajs, pairs, teacher, rng, mean_return)
        splits[name] = PairSet(index=idx, pairs=pairs[keep], label=label[keep], oracle=oracle[keep])
    if teacher.skip_threshold is not None and mean_return < 0 and teacher.skip_threshold < 1:
        n_pairs = sum(len(all_pairs(parts[name])) for name in SPLITS)
        kept = sum(len(s) for s in splits.values())
        warn(f"skip: the mean true return is negative ({mean_return:.3g}), so skip_threshold "
             f"{teacher.skip_threshold:g} x mean = {teacher.skip_threshold * mean_return:.3g} keeps only pairs "
             f"whose better return is above it ({kept} of {n_pairs} kept); B-Pref's tasks have positive "
             "returns. To drop only the worst pairs here, use --skip-threshold above 1 (docs/prefs.md)")
    return PreferenceDataset(trajectories=trajs, splits=splits,
                             teacher=dataclasses.asdict(teacher) | {"mean_return": mean_return, "name": teacher.name})


def save_dataset(out: str | os.PathLike, ds: PreferenceDataset, config: Any = None,
                 inputs: Iterable[Any] = ()) -> None:
    arrays = {}
    for name, s in ds.splits.items():
        arrays.update({f"{name}_index": s.index, f"{name}_pairs": s.pairs,
                       f"{name}_label": s.label, f"{name}_oracle": s.oracle})
    with write_artifact(out, KIND, SCHEMA, config=config, inputs=inputs) as w:
        w.save_npz(ds.trajectories.arrays(), "trajectories.npz")
        w.save_npz(arrays, "pairs.npz")
        w.meta.update(ds.trajectories.meta())
        w.meta["teacher"] = {k: (str(v) if isinstance(v, float) and not np.isfinite(v) else v)
                             for k, v in ds.teacher.items()}
        for name, s in ds.splits.items():
            w.metrics[f"{name}/trajectories"] = len(s.index)
            w.metrics[f"{name}/pairs"] = len(s)
            w.metrics[f"{name}/disagree_oracle"] = s.disagreement
        returns = ds.trajectories.returns
        w.metrics["true_return/mean"] = float(returns.mean())
        w.metrics["true_return/min"] = float(returns.min())
        w.metrics["true_return/max"] = float(returns.max())


def load_dataset(path: str | os.PathLike, what: str = "--prefs", env_id: str | None = None) -> PreferenceDataset:
    """Load a "preferences" artifact; with `env_id`, a dataset of another env is a UsageError."""
    art = load_artifact(path, KIND, SCHEMA, what=what)
    trajs = Trajectories.from_arrays(art.load_npz("trajectories.npz"), art.meta)
    if env_id is not None and trajs.env_id != env_id:
        raise UsageError(
            f"{what} {path} holds preferences for {trajs.env_id!r}, not {env_id!r}; "
            f"generate them with prefs-generate --env {env_id}"
        )
    z = art.load_npz("pairs.npz")
    splits = {name: PairSet(index=z[f"{name}_index"], pairs=z[f"{name}_pairs"],
                            label=z[f"{name}_label"], oracle=z[f"{name}_oracle"]) for name in SPLITS}
    return PreferenceDataset(trajectories=trajs, splits=splits, teacher=art.meta.get("teacher", {}))
