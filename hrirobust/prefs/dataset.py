"""Preference datasets: trajectories stored once, pairs as indices into them.

A dataset holds one `Trajectories` set and three disjoint splits of it (train, validation,
test). Every unordered pair of trajectories inside a split is a query; the teacher's answer is
`label` = probability that the second trajectory of the pair is preferred. Pairs never cross
splits, so no test trajectory is seen in training. The splits are stratified by noise level
(`stratum_counts`): each holds equal numbers of trajectories per epsilon, as far as divisibility
allows. The held-out splits (val, test) are labelled by the oracle by default
(`heldout_labels="oracle"`, as the papers evaluate), or by the training teacher.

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
from hrirobust.core.trajectories import Trajectories, trajectories_from_npz
from hrirobust.prefs.teachers import Teacher

KIND = "preferences"
SCHEMA = 1
SPLITS = ("train", "val", "test")
HELDOUT = ("val", "test")
HELDOUT_LABELS = ("oracle", "teacher")
"""Who labels the held-out splits: the rational oracle (default) or the training teacher."""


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
    heldout_labels: str = "teacher"
    """Who labelled val and test: "oracle" or "teacher" (artifacts made before the choice existed
    were labelled by the teacher)."""
    heldout_from: str | None = None
    """The preference set val and test were taken from (prefs-generate --heldout-from), if any."""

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


def split_counts(n: int, k: int, start: int = 0) -> list[int]:
    """n items over k groups as evenly as possible: the n % k left over go one each to groups
    start, start + 1, ... (cyclically)."""
    return [n // k + ((i - start) % k < n % k) for i in range(k)]


def stratum_counts(n_val: int, n_test: int, n_train: int, k: int) -> dict[str, list[int]]:
    """Trajectories per split and stratum (noise level, or checkpoint) for k strata.

    Each split is spread over the strata as evenly as divisibility allows. The remainders go round
    the strata in turn: val's to strata 0, 1, ..., test's to the strata after those, train's to the
    ones after test's, so every stratum's total also differs from the others' by at most one (the
    first n_total % k strata hold one more) and the held-out counts do not depend on n_train.
    """
    return {"val": split_counts(n_val, k), "test": split_counts(n_test, k, n_val % k),
            "train": split_counts(n_train, k, (n_val + n_test) % k)}


def strata_of(trajs: Trajectories) -> np.ndarray:
    """(n,) each trajectory's stratum: its noise level (one stratum when unknown)."""
    return np.zeros(len(trajs)) if trajs.epsilon is None else np.asarray(trajs.epsilon, np.float64)


def stratified_split(strata: np.ndarray, n_val: int, n_test: int,
                     rng: np.random.Generator) -> dict[str, np.ndarray]:
    """Disjoint val/test/train indices with `stratum_counts` held-out trajectories per stratum
    (strata in sorted order), drawn at random inside each stratum; train takes the rest of each
    stratum (balanced when the strata are)."""
    n = len(strata)
    keys = np.unique(strata)
    counts = stratum_counts(n_val, n_test, n - n_val - n_test, len(keys))
    parts: dict[str, list[np.ndarray]] = {name: [] for name in SPLITS}
    for j, key in enumerate(keys):
        members = rng.permutation(np.flatnonzero(strata == key))
        nv, nt = counts["val"][j], counts["test"][j]
        if nv + nt > len(members):
            raise UsageError(
                f"noise level {key:g} has {len(members)} trajectories, fewer than the {nv + nt} held out "
                "from it (splits are balanced across noise levels); lower --val/--test or raise --size"
            )
        parts["val"].append(members[:nv])
        parts["test"].append(members[nv:nv + nt])
        parts["train"].append(members[nv + nt:])
    return {name: np.sort(np.concatenate(v)).astype(np.int64) for name, v in parts.items()}


def check_split_sizes(n: int, n_val: int, n_test: int) -> None:
    if n_val < 2 or n_test < 2 or n - n_val - n_test < 2:
        raise UsageError(
            f"{n} trajectories cannot be split into train, --val {n_val} and --test {n_test} "
            "with at least 2 each; lower --val/--test or raise --size"
        )


def build_dataset(trajs: Trajectories, n_val: int, n_test: int, teacher: Teacher,
                  rng: np.random.Generator, heldout_labels: str = "oracle") -> PreferenceDataset:
    """Split `trajs` into disjoint train/val/test trajectory sets, stratified by noise level
    (`stratified_split`), and label all pairs in each (`label_splits`)."""
    check_split_sizes(len(trajs), n_val, n_test)
    split_rng, heldout_rng, train_rng = rng.spawn(3)
    parts = stratified_split(strata_of(trajs), n_val, n_test, split_rng)
    return label_splits(trajs, parts, teacher, heldout_rng, train_rng, heldout_labels)


def label_splits(trajs: Trajectories, parts: dict[str, np.ndarray], teacher: Teacher,
                 heldout_rng: np.random.Generator, train_rng: np.random.Generator,
                 heldout_labels: str = "oracle") -> PreferenceDataset:
    """Label all pairs inside each split of `parts` ({split: trajectory indices}).

    Training pairs are labelled by `teacher` from `train_rng`; val and test by the oracle
    (`heldout_labels="oracle"`) or by `teacher` from `heldout_rng` (val first, then test), so the
    held-out labels do not depend on the training set. The skip and equal thresholds are scaled
    by the mean true return of the trajectories being labelled: the training ones for training
    pairs, the held-out (val + test) ones for held-out pairs.
    """
    if heldout_labels not in HELDOUT_LABELS:
        raise UsageError(f"--heldout-labels {heldout_labels!r} is not one of {', '.join(HELDOUT_LABELS)}")
    parts = {name: np.asarray(parts[name]) for name in SPLITS}
    returns = trajs.returns
    mean_return = float(returns[parts["train"]].mean())
    heldout_mean = float(returns[np.concatenate([parts[h] for h in HELDOUT])].mean())
    splits = {}
    for name in SPLITS:
        idx = parts[name].astype(np.int32)
        pairs = all_pairs(idx)
        if name == "train" or heldout_labels == "teacher":
            held = name != "train"
            label, oracle, keep = label_pairs(trajs, pairs, teacher, heldout_rng if held else train_rng,
                                              heldout_mean if held else mean_return)
        else:  # the oracle draws nothing: its labels are its own oracle column
            label, oracle, keep = label_pairs(trajs, pairs, Teacher(), heldout_rng, heldout_mean)
        splits[name] = PairSet(index=idx, pairs=pairs[keep], label=label[keep], oracle=oracle[keep])
    if teacher.skip_threshold is not None and mean_return < 0 and teacher.skip_threshold < 1:
        n_pairs = sum(len(all_pairs(parts[name])) for name in SPLITS)
        kept = sum(len(s) for s in splits.values())
        warn(f"skip: the mean true return is negative ({mean_return:.3g}), so skip_threshold "
             f"{teacher.skip_threshold:g} x mean = {teacher.skip_threshold * mean_return:.3g} keeps only pairs "
             f"whose better return is above it ({kept} of {n_pairs} kept); B-Pref's tasks have positive "
             "returns. To drop only the worst pairs here, use --skip-threshold above 1 (docs/prefs.md)")
    record = dataclasses.asdict(teacher) | {"mean_return": mean_return, "heldout_mean_return": heldout_mean,
                                            "name": teacher.name}
    return PreferenceDataset(trajectories=trajs, splits=splits, teacher=record, heldout_labels=heldout_labels)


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
        w.meta["heldout_labels"] = ds.heldout_labels
        if ds.heldout_from is not None:
            w.meta["heldout_from"] = ds.heldout_from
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
    trajs = trajectories_from_npz(art.load_npz("trajectories.npz"), art.meta, f"{what} {path}/trajectories.npz")
    if env_id is not None and trajs.env_id != env_id:
        raise UsageError(
            f"{what} {path} holds preferences for {trajs.env_id!r}, not {env_id!r}; "
            f"generate them with prefs-generate --env {env_id}"
        )
    z = art.load_npz("pairs.npz")
    check_pairs(z, len(trajs), f"{what} {path}/pairs.npz")
    splits = {name: PairSet(index=z[f"{name}_index"], pairs=z[f"{name}_pairs"],
                            label=z[f"{name}_label"], oracle=z[f"{name}_oracle"]) for name in SPLITS}
    return PreferenceDataset(trajectories=trajs, splits=splits, teacher=art.meta.get("teacher", {}),
                             heldout_labels=art.meta.get("heldout_labels", "teacher"),
                             heldout_from=art.meta.get("heldout_from"))


def check_pairs(z: dict[str, np.ndarray], n: int, where: str) -> None:
    """The arrays of `pairs.npz` against each other and the `n` trajectories, before any training:
    per split, `index` (n_split,) distinct trajectory indices in [0, n), `pairs` (m, 2) indices of
    that split's trajectories (so a cut-short `index` shows), `label` and `oracle` (m,) in [0, 1];
    the splits disjoint. A UsageError naming the file and the arrays (a local check until
    `core.artifacts` has a generic one)."""
    seen: dict[str, np.ndarray] = {}
    for name in SPLITS:
        keys = {k: f"{name}_{k}" for k in ("index", "pairs", "label", "oracle")}
        for key in keys.values():
            if key not in z:
                raise UsageError(f"{where}: no array '{key}'; re-create the dataset (prefs-generate)")
            if z[key].dtype.kind not in ("iu" if key.endswith(("_index", "_pairs")) else "biuf"):
                raise UsageError(f"{where}: array '{key}' holds {z[key].dtype} values; re-create the dataset")
        index, pairs, label, oracle = (z[k] for k in keys.values())
        if index.ndim != 1 or (index.size and (index.min() < 0 or index.max() >= n)) or len(np.unique(index)) != len(index):
            raise UsageError(f"{where}: array '{keys['index']}' (shape {index.shape}) must list distinct trajectory "
                             f"indices in [0, {n}); re-create the dataset")
        if pairs.ndim != 2 or pairs.shape[1] != 2:
            raise UsageError(f"{where}: array '{keys['pairs']}' has shape {pairs.shape}, not (pairs, 2); "
                             "re-create the dataset")
        m = pairs.shape[0]
        for k in ("label", "oracle"):
            a = z[keys[k]]
            if a.shape != (m,):
                raise UsageError(f"{where}: array '{keys[k]}' has shape {a.shape} but '{keys['pairs']}' has {m} "
                                 f"pairs: they must agree; re-create the dataset")
            if m and not (np.isfinite(a).all() and a.min() >= 0 and a.max() <= 1):
                raise UsageError(f"{where}: array '{keys[k]}' holds values outside [0, 1] (probabilities); "
                                 "re-create the dataset")
        if m and not np.isin(pairs, index).all():
            raise UsageError(f"{where}: array '{keys['pairs']}' names trajectories that are not in "
                             f"'{keys['index']}' ({len(index)} trajectories): the arrays disagree; re-create the dataset")
        for other, idx in seen.items():
            if np.intersect1d(idx, index).size:
                raise UsageError(f"{where}: arrays '{other}_index' and '{keys['index']}' share trajectories "
                                 "(splits must be disjoint); re-create the dataset")
        seen[name] = index
