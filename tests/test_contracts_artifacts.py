"""The artifact contract, over every kind the library writes.

The kinds are found in the source: every `write_artifact(out, KIND, SCHEMA, ...)` call under
`hrirobust/` (a string literal or a module constant). Each kind needs a builder below, which makes
the smallest real artifact with public functions or verbs, and the public function that reads it.
For every kind: write -> load round-trips, an artifact of another kind is refused, and one of a
newer schema is refused, each with a `UsageError` (DESIGN.md: loading checks kind and schema and
says what is wrong). A new kind fails `test_every_written_kind_has_a_builder` until it has one.
"""

from __future__ import annotations

import ast
import dataclasses
import json
import re
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
from helpers import tiny_cooptimize_args

import hrirobust
from hrirobust.core.artifacts import MANIFEST, load_artifact
from hrirobust.core.errors import UsageError

PKG = Path(hrirobust.__file__).parent
ENV = "hrirobust/Reacher-v0"


# --------------------------------------------------------------------------- discovery

def _assignments(tree: ast.Module) -> dict[str, ast.expr]:
    """Module-level NAME = expression assignments."""
    return {t.id: node.value for node in tree.body if isinstance(node, ast.Assign)
            for t in node.targets if isinstance(t, ast.Name)}


def _imports(tree: ast.Module) -> dict[str, tuple[str, str | None]]:
    """Local name -> (hrirobust module, imported name or None for a module)."""
    out: dict[str, tuple[str, str | None]] = {}
    for n in ast.walk(tree):
        if isinstance(n, ast.ImportFrom) and n.module and n.module.startswith("hrirobust"):
            for a in n.names:
                out[a.asname or a.name] = (n.module, a.name)
        elif isinstance(n, ast.Import):
            for a in n.names:
                if a.name.startswith("hrirobust"):
                    out[a.asname or a.name] = (a.name, None)
    return out


def _module_file(name: str) -> Path:
    rel = Path(*name.split(".")[1:])
    return PKG / rel / "__init__.py" if (PKG / rel).is_dir() else PKG / f"{rel}.py"


def _resolve(node: ast.expr, path: Path, where: str) -> Any:
    """The value of a literal, a module constant, or a constant imported from another module
    (following aliases such as `KIND = POPULATION_KIND`)."""
    if isinstance(node, ast.Constant):
        return node.value
    tree = ast.parse(path.read_text())
    assigned, imports = _assignments(tree), _imports(tree)
    if isinstance(node, ast.Name) and node.id in assigned:
        return _resolve(assigned[node.id], path, where)
    if isinstance(node, ast.Name) and node.id in imports:
        mod, attr = imports[node.id]
        other = _module_file(mod)
        if attr in _assignments(ast.parse(other.read_text())):
            return _resolve(ast.Name(attr), other, where)
        return _resolve(ast.Name(attr), _module_file(f"{mod}.{attr}"), where)
    if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id in imports:
        mod, attr = imports[node.value.id]
        return _resolve(ast.Name(node.attr), _module_file(f"{mod}.{attr}" if attr else mod), where)
    raise AssertionError(f"{where}: cannot resolve artifact kind/schema {ast.unparse(node)!r}; "
                         "use a string literal or a module constant")


def written_kinds() -> dict[str, int]:
    """kind -> schema of every `write_artifact` call in the package."""
    kinds: dict[str, int] = {}
    for path in sorted(PKG.rglob("*.py")):
        if path.name == "artifacts.py" and path.parent.name == "core":
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if not (isinstance(node, ast.Call) and getattr(node.func, "id", getattr(node.func, "attr", None))
                    == "write_artifact"):
                continue
            where = f"{path.relative_to(PKG.parent)}:{node.lineno}"
            args = list(node.args) + [None] * 3
            kw = {k.arg: k.value for k in node.keywords}
            kind = _resolve(kw.get("kind", args[1]), path, where)
            schema_node = kw.get("schema", args[2])
            schema = 1 if schema_node is None else _resolve(schema_node, path, where)
            assert kinds.get(kind, schema) == schema, f"{where}: kind {kind!r} written with two schemas"
            kinds[kind] = int(schema)
    return kinds


KINDS = written_kinds()


# --------------------------------------------------------------------------- builders

@dataclasses.dataclass
class Kind:
    build: Callable[[Path, Callable[[str], Path]], Any]
    """(dir, get) -> what was written; writes the artifact at dir / "art"; `get(kind)` is
    another kind's artifact path."""
    load: Callable[[Path], Any]
    """The public function that reads this kind."""
    same: Callable[[Any, Any], None] = lambda loaded, written: None
    """Asserts the loaded value matches what was written."""


def _run(*argv) -> None:
    from hrirobust.cli.main import run

    assert run([str(a) for a in argv]) == 0, argv


def _policy(d: Path, get):
    import gymnasium as gym

    from hrirobust.rl.policies import Policy, save_policy, space_spec

    obs = gym.spaces.Box(-np.inf, np.inf, (10,), np.float64)
    act = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
    pol = Policy(space_spec(obs), space_spec(act), (8,))
    save_policy(d / "art", pol, ENV)
    return pol


def _load_policy(p):
    from hrirobust.rl.policies import load_policy

    return load_policy(p)


def _same_policy(loaded, written):
    assert loaded.env_id == ENV
    a, b = loaded.state_dict(), written.state_dict()
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def _trajs(n: int = 8, t: int = 5, seed: int = 0):
    from hrirobust.core.trajectories import Trajectories
    from hrirobust.envs.reacher import FEATURE_NAMES, FEATURE_TAGS

    rng = np.random.default_rng(seed)
    obs = rng.normal(size=(n, t + 1, 10))
    return Trajectories(obs=obs[:, :-1], actions=rng.uniform(-1, 1, (n, t, 2)), next_obs=obs[:, 1:],
                        features=rng.normal(size=(n, t, len(FEATURE_NAMES))).astype(np.float32),
                        rewards=rng.normal(size=(n, t)), lengths=rng.integers(1, t + 1, n),
                        feature_names=FEATURE_NAMES, feature_tags=FEATURE_TAGS, env_id=ENV,
                        success=rng.random(n) < 0.5, epsilon=rng.random(n))


def _same_trajs(loaded, written):
    assert (loaded.env_id, loaded.feature_names, loaded.feature_tags) == (
        written.env_id, written.feature_names, written.feature_tags)
    a, b = loaded.arrays(), written.arrays()
    assert a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in a)


def _trajectories(d: Path, get):
    from hrirobust.core.trajectories import save_trajectories

    t = _trajs()
    save_trajectories(d / "art", t)
    return t


def _load_trajectories(p):
    from hrirobust.core.trajectories import load_trajectories

    return load_trajectories(p)


def _pair_trajectories(d: Path, get):
    from hrirobust.core.trajectories import save_pair_trajectories
    from hrirobust.rl.pair_rollout import pair_rollout

    t = pair_rollout("hrirobust/AssistiveReacher-v0", None, None, 3, np.random.default_rng(0), max_steps=4)
    save_pair_trajectories(d / "art", t)
    return t


def _load_pair_trajectories(p):
    from hrirobust.core.trajectories import load_pair_trajectories

    return load_pair_trajectories(p)


def _same_pair_trajectories(loaded, written):
    assert (loaded.env_id, loaded.env_kwargs, loaded.feature_names) == (
        written.env_id, written.env_kwargs, written.feature_names)
    a, b = loaded.arrays(), written.arrays()
    assert a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in a)


def _preferences(d: Path, get):
    from hrirobust.prefs.dataset import build_dataset, save_dataset
    from hrirobust.prefs.teachers import Teacher

    ds = build_dataset(_trajs(), 2, 2, Teacher(), np.random.default_rng(0))
    save_dataset(d / "art", ds)
    return ds


def _load_preferences(p):
    from hrirobust.prefs.dataset import load_dataset

    return load_dataset(p)


def _same_preferences(loaded, written):
    _same_trajs(loaded.trajectories, written.trajectories)
    assert loaded.splits.keys() == written.splits.keys()
    for k, s in written.splits.items():
        for f in ("index", "pairs", "label", "oracle"):
            np.testing.assert_array_equal(getattr(loaded.splits[k], f), getattr(s, f))


def _reward(d: Path, get):
    from hrirobust.reward.model import RewardNet, save_reward

    t = _trajs()
    cols = np.array([0, 1, 2, 3, 4])
    torch.manual_seed(0)
    net = RewardNet(len(cols), (8,), mean=torch.zeros(5), std=torch.full((5,), 2.0))
    save_reward(d / "art", net, cols, (8,), t)
    with torch.no_grad():
        return t.features, net(torch.as_tensor(t.features[..., cols])).numpy()


def _load_reward(p):
    from hrirobust.reward.model import load_reward_fn

    return load_reward_fn(p, ENV)


def _same_reward(fn, written):
    features, rewards = written
    f = features.reshape(-1, features.shape[-1])
    np.testing.assert_allclose(fn(None, None, None, f), rewards.reshape(-1), rtol=1e-6)


def _ppo_cfg():
    from hrirobust.rl.ppo import PPOConfig

    return PPOConfig(total_steps=2 * 2 * 8, num_envs=2, n_steps=8, epochs=1, minibatch_size=8, hidden=(8,),
                     checkpoint_every=1)


def _ppo_checkpoint(d: Path, get):
    from hrirobust.rl.ppo import train_ppo
    from hrirobust.rl.toy import PointGoalVec

    # two iterations, a checkpoint after the first (the last one is never checkpointed)
    train_ppo(PointGoalVec(2, horizon=4), _ppo_cfg(), 0, checkpoint=d / "art")
    return None


def _resume_ppo(p):
    from hrirobust.rl.ppo import train_ppo
    from hrirobust.rl.toy import PointGoalVec

    seen = []
    train_ppo(PointGoalVec(2, horizon=4), _ppo_cfg(), 0, checkpoint=p, callback=lambda it, row: seen.append(it))
    return seen


def _same_resume(seen, written):
    assert len(seen) == 1, "the resumed run trains only the iteration after the checkpoint"


def _sac_cfg():
    from hrirobust.rl.sac import SACConfig

    return SACConfig(total_steps=2 * 8, num_envs=2, learning_starts=4, batch_size=4, hidden=(8,),
                     iteration_steps=8, checkpoint_every=1)


def _sac_checkpoint(d: Path, get):
    from hrirobust.rl.sac import train_sac
    from hrirobust.rl.toy import PointGoalVec

    # two iterations, a checkpoint after the first (the last one is never checkpointed)
    train_sac(PointGoalVec(2, horizon=4), _sac_cfg(), 0, checkpoint=d / "art")
    return None


def _resume_sac(p):
    from hrirobust.rl.sac import train_sac
    from hrirobust.rl.toy import PointGoalVec

    seen = []
    train_sac(PointGoalVec(2, horizon=4), _sac_cfg(), 0, checkpoint=p, callback=lambda it, row: seen.append(it))
    return seen


def _population(d: Path, get):
    (d / "pop.yaml").write_text("env: hrirobust/AssistiveReacher-v0\nreacher: {train: 1}\n")
    _run("human-cooptimize", "--population", d / "pop.yaml",
         *tiny_cooptimize_args(16, 8, "--set", "ppo.minibatch_size=16"), "--out", d / "art")
    return ["train0-cp0-s0"]


def _load_population(p):
    from hrirobust.humans.population import load_population

    return load_population(p)


def _same_population(loaded, written):
    members, meta = loaded
    assert [m["name"] for m in members] == written and meta["env_id"] == "hrirobust/AssistiveReacher-v0"
    for agent in ("human", "robot"):
        assert members[0][agent].agent == agent


def _ird_proposal(d: Path, get):
    (d / "design.yaml").write_text("mode: joint\ndesigns: []\n")
    _run("ird-propose", "--history", d / "design.yaml", "--particles", "4", "--candidates", "2",
         "--set", "plan_iterations=2", "--set", "normalizers=2", "--set", "mcmc_steps=2", "--out", d / "art")


def _ird_experiment(d: Path, get):
    _run("ird-experiment", "--methods", "random", "--mode", "joint", "--iterations", "0", "--seeds", "1",
         "--deploy", "1", "--particles", "4", "--candidates", "2", "--set", "design.plan_iterations=2",
         "--set", "design.normalizers=2", "--set", "design.mcmc_steps=2", "--set", "designer_pool=2",
         "--set", "ratio_particles=2", "--set", "ratio_deploy=2", "--out", d / "art")


def _reward_eval(d: Path, get):
    _run("reward-eval", "accuracy", "--reward", get("reward"), "--prefs", get("preferences"), "--split", "all",
         "--out", d / "art")


def _reward_iterate(d: Path, get):
    _run("prefs-generate", "--policy", get("policy"), "--size", "4", "--val", "2", "--test", "2", "--epsilons", "0,1",
         "--max-steps", "5", "--out", d / "prefs")
    _run("reward-fit", "--prefs", d / "prefs", "--hidden", "8", "--max-epochs", "1", "--out", d / "rew")
    _run("reward-iterate", "--prefs", d / "prefs", "--reward", d / "rew", "--policy", get("policy"), "--rounds", "1",
         "--new", "2", "--reward-epochs", "1", "--policy-iterations", "1", "--out", d / "it")
    shutil.copytree(d / "it" / "summary", d / "art")  # the verb's artifact is OUT/summary


def _reward_iterate_round(d: Path, get):
    # round 1's resumable state, from the reward-iterate run the "reward-iterate" builder made
    shutil.copytree(get("reward-iterate").parent / "it" / "round-1" / "state", d / "art")
    return 1


def _load_round_state(p):
    from hrirobust.reward.iterate import load_round_state

    return load_round_state(p)


def _same_round_state(loaded, written):
    assert loaded.round == written and loaded.new is not None and len(loaded.new) == 2
    assert loaded.pairs is not None and len(loaded.pairs[0]) == len(loaded.pairs[1]) > 0


def _load_reward_evals(p):
    from hrirobust.reward.report import find_evals

    return find_evals([p])


def _tiny_model(d: Path) -> Path:
    from hrirobust.cos.testing import save_tiny_model

    if not (d.parent / "tiny-lm").exists():
        save_tiny_model(d.parent / "tiny-lm")
    return d.parent / "tiny-lm"


def _cos_posterior(d: Path, get):
    _run("cos-infer", "--model", _tiny_model(d), "--context", "I love meat.", "--prompt", "Dinner?",
         "--text", "Steak.", "--grid", "-1:1:1", "--out", d / "art")


def _cos_mcq(d: Path, get):
    example = (PKG / "cos" / "data" / "bbq_example.jsonl").read_text().splitlines()
    (d / "two.jsonl").write_text("\n".join(example[:2]) + "\n")
    _run("cos-mcq", "--model", _tiny_model(d), "--input", d / "two.jsonl", "--lambda", "0", "--out", d / "art")


def _rigid_naturalness(d: Path, get):
    _run("rigid-naturalness", "--canonical", get("pair-trajectories"), "--method", "mmd", "--out", d / "art")


def _load_rigid_naturalness(p):
    from hrirobust.rigid.measures import load_measure
    from hrirobust.rigid.naturalness import KIND, SCHEMA

    return load_measure(p, kind=KIND, schema=SCHEMA)


def _rigid_frontier(d: Path, get):
    import gymnasium as gym

    from hrirobust.rl.policies import Policy, save_policy, space_spec

    box = lambda n, lim: gym.spaces.Box(-lim, lim, (n,), np.float32)  # noqa: E731
    save_policy(d / "pair", {"robot": Policy(space_spec(box(11, np.inf)), space_spec(box(2, 1.0)), (8,)),
                             "human": Policy(space_spec(box(7, np.inf)), space_spec(box(2, 1.0)), (8,))},
                "hrirobust/AssistiveReacher-v0")
    _run("rigid-frontier", "--robot", d / "pair", "--human", d / "pair", "--canonical", get("pair-trajectories"),
         "--rounds", "1", "--per-round", "2", "--seeds", "1", "--no-videos", "--steps", "8",
         "--set", "adversary.ppo.num_envs=2", "--set", "adversary.ppo.n_steps=4", "--set", "adversary.ppo.minibatch_size=8",
         "--set", "adversary.ppo.epochs=1", "--set", "adversary.eval_episodes=1", "--set", "adversary.disc_warmup=1",
         "--set", "adversary.return_range=-10,-60", "--out", d / "art")


def _load_rigid_frontier(p):
    from hrirobust.rigid.frontier import load_frontier

    return load_frontier(p)


def _palm_model(d: Path, get):
    _run("palm-train", "--population", get("human-population"), "--steps", "16", "--num-envs", "2",
         "--set", "ppo.n_steps=8", "--set", "ppo.epochs=1", "--set", "ppo.minibatch_size=16",
         "--set", "ppo.hidden=8", "--out", d / "art")
    return "palm"


def _load_palm_model(p):
    from hrirobust.palm import load_model

    return load_model(p)


def _same_palm_model(loaded, written):
    policy, wrap, meta = loaded
    assert policy.method == written == meta["method"] and callable(wrap)


def _loader_of(kind: str) -> Callable[[Path], Any]:
    """Kinds that no library function reads back (reports for people) are read as any verb would."""
    return lambda p: load_artifact(p, kind, KINDS[kind])


KNOWN: dict[str, Kind] = {
    "policy": Kind(_policy, _load_policy, _same_policy),
    "trajectories": Kind(_trajectories, _load_trajectories, _same_trajs),
    "pair-trajectories": Kind(_pair_trajectories, _load_pair_trajectories, _same_pair_trajectories),
    "preferences": Kind(_preferences, _load_preferences, _same_preferences),
    "reward": Kind(_reward, _load_reward, _same_reward),
    "ppo-checkpoint": Kind(_ppo_checkpoint, _resume_ppo, _same_resume),
    "sac-checkpoint": Kind(_sac_checkpoint, _resume_sac, _same_resume),
    "human-population": Kind(_population, _load_population, _same_population),
    "reward-eval": Kind(_reward_eval, _load_reward_evals),
    "reward-iterate": Kind(_reward_iterate, _loader_of("reward-iterate")),
    "reward-iterate-round": Kind(_reward_iterate_round, _load_round_state, _same_round_state),
    "ird-proposal": Kind(_ird_proposal, _loader_of("ird-proposal")),
    "ird-experiment": Kind(_ird_experiment, _loader_of("ird-experiment")),
    "cos-lambda-posterior": Kind(_cos_posterior, _loader_of("cos-lambda-posterior")),
    "cos-mcq": Kind(_cos_mcq, _loader_of("cos-mcq")),
    "rigid-naturalness": Kind(_rigid_naturalness, _load_rigid_naturalness),
    "palm-model": Kind(_palm_model, _load_palm_model, _same_palm_model),
    "rigid-frontier": Kind(_rigid_frontier, _load_rigid_frontier),
}

# loaders that do not yet refuse a newer schema (each a contract failure for its owner to fix)
NEWER_SCHEMA_ACCEPTED: dict[str, str] = {}


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    """kind -> (artifact path, what was written), each built once and on demand."""
    root = tmp_path_factory.mktemp("kinds")
    cache: dict[str, tuple[Path, Any]] = {}

    def get(kind: str) -> tuple[Path, Any]:
        if kind not in cache:
            d = root / kind
            shutil.rmtree(d, ignore_errors=True)  # a failed build's leftovers
            d.mkdir()
            with pytest.MonkeyPatch.context() as mp:
                mp.setenv("HRIROBUST_NO_COMPILE", "1")  # tiny driving plans: compiling would dominate
                cache[kind] = (d / "art", KNOWN[kind].build(d, lambda k: get(k)[0]))
        return cache[kind]

    return get


def _copy_with(src: Path, dst: Path, **changes) -> Path:
    shutil.copytree(src, dst)
    m = json.loads((dst / MANIFEST).read_text())
    m.update(changes)
    (dst / MANIFEST).write_text(json.dumps(m))
    return dst


# --------------------------------------------------------------------------- the contract

def test_every_written_kind_has_a_builder():
    assert {"policy", "trajectories", "preferences", "reward"} <= set(KINDS)
    missing = sorted(set(KINDS) - set(KNOWN))
    assert not missing, f"artifact kinds without a builder in this file: {missing}"
    stale = sorted(set(KNOWN) - set(KINDS))
    assert not stale, f"builders for kinds the library no longer writes: {stale}"


@pytest.mark.parametrize("kind", sorted(KINDS))
def test_write_then_load_round_trips(kind, built):
    path, written = built(kind)
    m = json.loads((path / MANIFEST).read_text())
    assert (m["kind"], m["schema"], m["hrirobust_version"]) == (kind, KINDS[kind], hrirobust.__version__)
    assert all((path / f).is_file() for f in m["files"])
    assert not list(path.parent.glob(".tmp-*")), "the atomic write left its temporary directory"
    KNOWN[kind].same(KNOWN[kind].load(path), written)


@pytest.mark.parametrize("kind", sorted(KINDS))
def test_another_kind_is_refused(kind, built, tmp_path):
    path, _ = built(kind)
    other = _copy_with(path, tmp_path / "other", kind=f"not-{kind}")
    with pytest.raises(UsageError, match=re.escape(kind)):
        KNOWN[kind].load(other)


@pytest.mark.parametrize("kind", [pytest.param(k, marks=pytest.mark.xfail(strict=True, reason=NEWER_SCHEMA_ACCEPTED[k]))
                                  if k in NEWER_SCHEMA_ACCEPTED else k for k in sorted(KINDS)])
def test_a_newer_schema_is_refused(kind, built, tmp_path):
    path, _ = built(kind)
    newer = _copy_with(path, tmp_path / "newer", schema=KINDS[kind] + 1)
    with pytest.raises(UsageError, match=f"schema {KINDS[kind] + 1}"):
        KNOWN[kind].load(newer)


# --------------------------------------------------------------------------- damaged artifacts
# Generated per kind from what the builder wrote: every meta key removed or mistyped, every data
# file cut in half, every .npz array that shares its leading size with another cut short, every
# safetensors weight given another shape, and a manifest nested 100,000 deep. Loading may succeed
# where the damage is to something the loader does not read, but it may only ever fail with a
# `UsageError` (one line, exit 2 at the CLI), and a cut array or a reshaped weight it reads must
# be refused, never trained on.

def _files_read(kind: str, path: Path) -> set[str]:
    """The data files the kind's loader reads through `Artifact.load_*`."""
    from hrirobust.core.artifacts import Artifact

    read: set[str] = set()
    with pytest.MonkeyPatch.context() as mp:
        for method in ("load_npz", "load_tensors", "load_json", "load_jsonl", "load_csv"):
            real = getattr(Artifact, method)

            def spy(self, name=None, *a, _real=real, _method=method, **k):
                if Path(self.path).resolve() == path.resolve():
                    read.add(name if name is not None else _DEFAULT_NAMES[_method])
                return _real(self, name, *a, **k) if name is not None else _real(self, *a, **k)

            mp.setattr(Artifact, method, spy)
        KNOWN[kind].load(path)
    return read


_DEFAULT_NAMES = {"load_npz": "arrays.npz", "load_tensors": "tensors.safetensors"}


UNLINKED = {"rigid-naturalness": {"measure.npz": {"ref_canonical", "ref_other"}}}
"""Arrays of one file whose leading sizes agree by chance, not by design (kind -> file -> names):
MMD subsamples its canonical and other reference states separately."""


def _damages(path: Path, kind: str) -> list[str]:
    m = json.loads((path / MANIFEST).read_text())
    out = [f"meta-missing:{k}" for k in m.get("meta", {})] + [f"meta-mistyped:{k}" for k in m.get("meta", {})]
    files = [f for f in m["files"] if not any((path / p).joinpath(MANIFEST).is_file()
                                              for p in Path(f).parents if str(p) != ".")]
    out += [f"truncated:{f}" for f in files]
    for f in files:
        if f.endswith(".npz"):
            with np.load(path / f, allow_pickle=False) as z:
                lead = {k: z[k].shape[0] for k in z.files if z[k].ndim and z[k].shape[0] > 1}
            for k, n in lead.items():
                if sum(1 for v in lead.values() if v == n) > 1 and k not in UNLINKED.get(kind, {}).get(f, ()):
                    out.append(f"cut:{f}:{k}")
        if f.endswith(".safetensors"):
            from safetensors.numpy import load_file

            out += [f"reshaped:{f}:{k}" for k, v in load_file(str(path / f)).items() if v.ndim]
    return out + ["deep-json"]


def _damage(src: Path, dst: Path, damage: str) -> bool:
    """Copy `src` to `dst` with one damage; returns whether the loader must refuse it (if it
    reads the damaged file)."""
    shutil.copytree(src, dst)
    what, _, rest = damage.partition(":")
    m = json.loads((dst / MANIFEST).read_text())
    if what == "meta-missing":
        del m["meta"][rest]
    elif what == "meta-mistyped":
        v = m["meta"][rest]
        m["meta"][rest] = "x" if not isinstance(v, str) else [7]
    if what.startswith("meta"):
        (dst / MANIFEST).write_text(json.dumps(m))
        return False
    if what == "truncated":
        data = (dst / rest).read_bytes()
        (dst / rest).write_bytes(data[: len(data) // 2])
        return rest.endswith((".npz", ".safetensors", ".json"))
    if what == "cut":
        name, key = rest.split(":")
        with np.load(dst / name, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
        arrays[key] = arrays[key][:-1]
        np.savez(dst / name, **arrays)
        return True
    if what == "reshaped":
        from safetensors.numpy import load_file, save_file

        name, key = rest.split(":")
        tensors = load_file(str(dst / name))
        tensors[key] = np.zeros(tuple(s + 1 for s in tensors[key].shape), tensors[key].dtype)
        save_file(tensors, str(dst / name))
        return True
    if what == "deep-json":
        (dst / MANIFEST).write_text("[" * 100_000)
        return True
    raise AssertionError(damage)


@pytest.mark.parametrize("kind", sorted(KINDS))
def test_a_damaged_artifact_is_a_usage_error(kind, built, tmp_path):
    path, _ = built(kind)
    read = _files_read(kind, path)
    failures = []
    for i, damage in enumerate(_damages(path, kind)):
        dst = tmp_path / f"d{i}"
        must_refuse = _damage(path, dst, damage) and (damage == "deep-json" or damage.split(":")[1] in read)
        try:
            KNOWN[kind].load(dst)
        except UsageError as e:
            assert "\n" not in str(e), f"{damage}: a multi-line error"
            continue
        except Exception as e:  # noqa: BLE001 - the contract is that nothing else escapes
            failures.append(f"{damage}: {type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}")
            continue
        if must_refuse:
            failures.append(f"{damage}: loaded without complaint")
    assert not failures, f"{kind}: " + "; ".join(failures[:6]) + (f" (and {len(failures) - 6} more)"
                                                                  if len(failures) > 6 else "")
