"""The CLI contract, over every verb of the typer app (found by walking the app, as `manpages` does).

A new verb gets these tests without editing this file: `--help` shows an example of the verb;
`--set bogus=1`, `--format xml`, a missing `--config` file and a missing input path each exit 2
with one line on stderr and no traceback (DESIGN.md: exit 2 on bad input, one line that names
the problem). `--format json` prints one JSON document for every verb that has the flag, on a
tiny run; a verb too costly to run here must be listed in `NOT_RUN` with the reason.

A verb whose required parameters are not in `SAMPLE` fails `test_required_params_have_samples`
until one is added.
"""

from __future__ import annotations

import json
import typing
from pathlib import Path

import numpy as np
import pytest
import typer
from helpers import one_line_error

from hrirobust.cli import _click as click
from hrirobust.cli._preflight import OUT_KINDS, _is_dir_output
from hrirobust.cli.main import build_app
from hrirobust.core.artifacts import artifact_kind

ROOT = typer.main.get_command(build_app())


def _leaves(cmd, ctx, path):
    if not hasattr(cmd, "list_commands"):
        yield " ".join(path), cmd
        return
    for name in cmd.list_commands(ctx):
        sub = cmd.get_command(ctx, name)
        if sub is not None and not getattr(sub, "hidden", False):
            yield from _leaves(sub, click.Context(sub, info_name=name, parent=ctx), path + [name])


VERBS = dict(_leaves(ROOT, click.Context(ROOT, info_name="hrirobust"), []))
OUTPUTS = {"out", "markdown", "video", "config"}
"""Path parameters that are not inputs (config files are checked on their own)."""


def _base_type(ann):
    """Path for Annotated[Optional[list[Path]], ...] and the like."""
    while True:
        origin, args = typing.get_origin(ann), typing.get_args(ann)
        if origin is typing.Annotated or origin is list:
            ann = args[0]
        elif origin is typing.Union or type(ann).__name__ == "UnionType":
            ann = next(a for a in args if a is not type(None))
        else:
            return ann


def _params(verb: str) -> list:
    return [p for p in VERBS[verb].params if p.expose_value]


def _is_path(verb: str, param) -> bool:
    hints = typing.get_type_hints(VERBS[verb].callback, include_extras=True)
    base = _base_type(hints.get(param.name))
    return isinstance(base, type) and issubclass(base, Path)


def _has(verb: str, name: str) -> bool:
    return any(p.name == name for p in _params(verb))


def _flag(param) -> str:
    return next(o for o in param.opts if o.startswith("--"))


def _input_path(verb: str):
    """The verb's first required input path parameter, else its first optional one."""
    if verb in PATH_PARAM:
        return next(p for p in _params(verb) if p.name == PATH_PARAM[verb])
    paths = [p for p in _params(verb) if p.name not in OUTPUTS and _is_path(verb, p)]
    required = [p for p in paths if p.required]
    return (required or paths or [None])[0]


RECIPE = "vars: {x: '1'}\nsteps:\n  - {name: a, run: 'echo {x}'}\n"
SAMPLE = {"mode": "kl", "name": "ppo", "file": "{recipe}", "robot": "static", "human": "static",
          "frontier": "vanilla={recipe}.missing"}
"""Values of required parameters that are not paths (paths get a missing file under tmp)."""
PATH_PARAM = {"reward-eval": "trajectories", "policy-train": "init", "render": "robot", "pair-rollout": "robot"}
"""The input path to test where the first Path parameter is not read in the sampled mode, or
where the input is typed as text (it may also be 'true' or 'static')."""
EXTRA = {"cos-classify": ["--contexts", "a|b"]}
"""Arguments a verb needs before it reads its input path."""


def _out_suffix(verb: str) -> str:
    """The first file suffix the verb's required `--out` takes (`_preflight.FILE_SUFFIXES`)."""
    from hrirobust.cli._preflight import FILE_SUFFIXES

    return FILE_SUFFIXES.get(verb, {}).get("out", (".png",))[0]


def _argv(verb: str, tmp: Path, **given) -> list[str]:
    """The verb with every required parameter filled (`given`: name -> value overrides)."""
    (tmp / "recipe.yaml").write_text(RECIPE)
    argv = verb.split()
    for p in _params(verb):
        if p.name in given:
            value = given[p.name]
        elif not p.required:
            continue
        elif p.name in SAMPLE:
            value = SAMPLE[p.name].format(recipe=tmp / "recipe.yaml")
        else:
            value = tmp / f"{p.name}{_out_suffix(verb)}" if p.name == "out" else tmp / p.name
        for _ in range(2 if p.multiple and p.name in given else 1):
            argv += [str(value)] if p.param_type_name == "argument" else [_flag(p), str(value)]
    return argv + EXTRA.get(verb, [])


def _verbs_with(name: str) -> list[str]:
    return [v for v in VERBS if _has(v, name)]


def test_every_verb_is_found():
    assert {"policy-train", "reward-fit", "ird-propose", "cos-infer", "recipe run", "info"} <= set(VERBS)


def test_required_params_have_samples():
    for verb in VERBS:
        for p in _params(verb):
            if p.required and not _is_path(verb, p):
                assert p.name in SAMPLE, f"{verb}: add a sample value for its required {p.name!r} to SAMPLE"


@pytest.mark.parametrize("verb", list(VERBS))
def test_help_shows_an_example(verb, cli):
    code, out, _ = cli(*verb.split(), "--help")
    text = " ".join(out.split())
    assert code == 0 and text.startswith(f"Usage: hrirobust {verb}")
    assert f"Example: hrirobust {verb}" in text, f"{verb} --help has no 'Example: hrirobust {verb} ...'"


@pytest.mark.parametrize("verb", _verbs_with("sets"))
def test_unknown_set_key_is_one_line(verb, cli, tmp_path):
    code, _, err = cli(*_argv(verb, tmp_path), "--set", "bogus=1")
    one_line_error(code, err, "bogus")


@pytest.mark.parametrize("verb", _verbs_with("fmt"))
def test_unknown_format_is_one_line(verb, cli, tmp_path):
    code, _, err = cli(*_argv(verb, tmp_path), "--format", "xml")
    one_line_error(code, err, "--format 'xml'")


@pytest.mark.parametrize("verb", _verbs_with("config"))
def test_missing_config_file_is_one_line(verb, cli, tmp_path):
    code, _, err = cli(*_argv(verb, tmp_path), "--config", tmp_path / "nope.yaml")
    one_line_error(code, err, "--config", "nope.yaml")


@pytest.mark.parametrize("verb", [v for v in VERBS if _input_path(v) is not None])
def test_missing_input_path_is_one_line(verb, cli, tmp_path):
    param = _input_path(verb)
    missing = tmp_path / "no-such-input"
    if verb == "ird-serve":  # a missing --history file starts a new design; a missing folder is the error
        missing = tmp_path / "no-such-dir" / "no-such-input"
    code, _, err = cli(*_argv(verb, tmp_path, **{param.name: missing}))
    one_line_error(code, err, str(missing))


# --------------------------------------------------------------------------- --format json

@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    """Tiny inputs, made once and on demand: name -> path."""
    from hrirobust.cli.main import run

    d = tmp_path_factory.mktemp("cli-inputs")
    made: dict[str, Path] = {}

    def policy():
        import gymnasium as gym

        from hrirobust.rl.policies import Policy, save_policy, space_spec

        obs = gym.spaces.Box(-np.inf, np.inf, (10,), np.float64)
        act = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
        save_policy(d / "policy", Policy(space_spec(obs), space_spec(act), (8,)), "hrirobust/Reacher-v0")

    def text(name, body):
        return lambda: (d / name).write_text(body)

    def rigid_pair():  # an untrained robot and human of the 2-D assistive reacher
        import gymnasium as gym

        from hrirobust.rl.policies import Policy, save_policy, space_spec

        box = lambda n, lim: gym.spaces.Box(-lim, lim, (n,), np.float32)  # noqa: E731
        save_policy(d / "rigid-pair", {"robot": Policy(space_spec(box(11, np.inf)), space_spec(box(2, 1.0)), (8,)),
                                       "human": Policy(space_spec(box(7, np.inf)), space_spec(box(2, 1.0)), (8,))},
                    "hrirobust/AssistiveReacher-v0")

    def model():
        from hrirobust.cos.testing import save_tiny_model

        save_tiny_model(d / "model")

    # a callable, or a command whose "{name}" arguments are other inputs
    recipes = {
        "policy": policy,
        "trajectories": ["policy-rollout", "--policy", "{policy}", "--episodes", "4", "--epsilon", "0,1",
                         "--max-steps", "3", "--out", d / "trajectories"],
        "prefs": ["prefs-generate", "--source", "trajectories", "--trajectories", "{trajectories}",
                  "--size", "4", "--val", "2", "--test", "2", "--out", d / "prefs"],
        "reward": ["reward-fit", "--prefs", "{prefs}", "--hidden", "8", "--max-epochs", "2", "--out", d / "reward"],
        "eval": ["reward-eval", "accuracy", "--reward", "{reward}", "--prefs", "{prefs}", "--out", d / "eval"],
        "recipe.yaml": text("recipe.yaml", RECIPE),
        "design.yaml": text("design.yaml", "mode: joint\ndesigns: []\n"),
        "pop.yaml": text("pop.yaml", "env: hrirobust/AssistiveReacher-v0\nreacher: {train: 1}\n"),
        "proposal": ["ird-propose", "--history", "{design.yaml}", *TINY_DESIGN, "--out", d / "proposal"],
        "model": model,
        "pairs": ["pair-rollout", "--env", "hrirobust/AssistiveReacher-v0", "--robot", "static", "--human", "static",
                  "--episodes", "3", "--steps", "4", "--out", d / "pairs"],
        "palm-pop.yaml": text("palm-pop.yaml", "env: hrirobust/AssistiveReacher-v0\nreacher: {train: 1, test: 1}\n"),
        "palm-pop": ["human-cooptimize", "--population", "{palm-pop.yaml}", "--steps", "16", "--num-envs", "2",
                     "--set", "ppo.n_steps=8", "--set", "ppo.epochs=1", "--set", "ppo.minibatch_size=16",
                     "--set", "ppo.hidden=8", "--eval-episodes", "1", "--out", d / "palm-pop"],
        "palm-model": ["palm-train", "--population", "{palm-pop}", *TINY_PALM, "--out", d / "palm-model"],
        "palm-eval.json": ["palm-eval", "--model", "{palm-model}", "--population", "{palm-pop}", "--episodes", "1",
                           "--out", d / "palm-eval.json"],
        "rigid-pair": rigid_pair,
        "rigid-frontier": ["rigid-frontier", "--robot", "{rigid-pair}", "--human", "{rigid-pair}", "--canonical",
                           "{pairs}", *TINY_RIGID_FR, "--out", d / "rigid-frontier"],
    }

    def get(name: str) -> Path:
        if name not in made:
            step = recipes[name]
            if callable(step):
                step()
            else:
                argv = [str(get(a[1:-1]) if isinstance(a, str) and a.startswith("{") else a) for a in step]
                with pytest.MonkeyPatch.context() as mp:
                    mp.setenv("HRIROBUST_NO_COMPILE", "1")  # tiny driving plans: compiling would dominate
                    assert run(argv) == 0, argv
            made[name] = d / name
        return made[name]

    return get


TINY_DESIGN = ["--particles", "4", "--candidates", "2", "--set", "plan_iterations=2", "--set", "normalizers=2",
               "--set", "mcmc_steps=2"]
TINY_PALM = ["--steps", "16", "--num-envs", "2", "--set", "ppo.n_steps=8", "--set", "ppo.epochs=1",
             "--set", "ppo.minibatch_size=16", "--set", "ppo.hidden=8"]
TINY_RIGID = ["--set", "ppo.total_steps=8", "--set", "ppo.num_envs=2", "--set", "ppo.n_steps=4",
              "--set", "ppo.minibatch_size=8", "--set", "ppo.epochs=1"]
TINY_RIGID_FR = ["--rounds", "1", "--per-round", "2", "--seeds", "1", "--no-videos",
                 *[a.replace("ppo.", "adversary.ppo.") for a in TINY_RIGID], "--set", "adversary.return_range=-10,-60",
                 "--set", "adversary.eval_episodes=1", "--set", "adversary.disc_warmup=1"]
TINY_PPO = ["--set", "ppo.n_steps=8", "--set", "ppo.epochs=1", "--set", "ppo.minibatch_size=16", "--set", "ppo.hidden=8"]

JSON_RUNS = {
    "info": lambda i, t: [],
    "inspect": lambda i, t: [i("policy")],
    "recipe show": lambda i, t: [i("recipe.yaml")],
    "recipe run": lambda i, t: [i("recipe.yaml"), "--dry-run"],
    "policy-train": lambda i, t: ["--env", "hrirobust/Reacher-v0", "--steps", "16", "--num-envs", "2", *TINY_PPO,
                                  "--set", "eval_episodes=1", "--out", t / "p"],
    "policy-eval": lambda i, t: ["--policy", i("policy"), "--episodes", "1", "--max-steps", "3"],
    "policy-rollout": lambda i, t: ["--policy", i("policy"), "--episodes", "1", "--max-steps", "3", "--out", t / "r"],
    "prefs-generate": lambda i, t: ["--source", "trajectories", "--trajectories", i("trajectories"),
                                    "--size", "4", "--val", "2", "--test", "2", "--out", t / "p"],
    "reward-fit": lambda i, t: ["--prefs", i("prefs"), "--hidden", "8", "--max-epochs", "2", "--out", t / "r"],
    "reward-eval": lambda i, t: ["accuracy", "--reward", i("reward"), "--prefs", i("prefs"), "--split", "all"],
    "reward-table": lambda i, t: ["--eval", i("eval")],
    "reward-iterate": lambda i, t: ["--prefs", i("prefs"), "--reward", i("reward"), "--policy", i("policy"),
                                    "--rounds", "1", "--new", "2", "--reward-epochs", "1", "--policy-iterations", "1",
                                    "--out", t / "it"],
    "ird-propose": lambda i, t: ["--history", i("design.yaml"), *TINY_DESIGN, "--out", t / "p"],
    "ird-render": lambda i, t: ["--env", i("proposal") / "proposal.yaml", "--out", t / "e.png"],
    "ird-experiment": lambda i, t: ["--methods", "random", "--mode", "joint", "--iterations", "0", "--seeds", "1",
                                    "--deploy", "1", "--particles", "4", "--candidates", "2",
                                    "--set", "design.plan_iterations=2", "--set", "design.normalizers=2",
                                    "--set", "design.mcmc_steps=2", "--set", "designer_pool=2",
                                    "--set", "ratio_particles=2", "--set", "ratio_deploy=2", "--out", t / "x"],
    "human-cooptimize": lambda i, t: ["--population", i("pop.yaml"), "--steps", "16", "--num-envs", "2",
                                      "--set", "ppo.n_steps=8", "--set", "ppo.epochs=1",
                                      "--set", "ppo.minibatch_size=16", "--set", "ppo.hidden=8",
                                      "--eval-episodes", "1", "--out", t / "pop"],
    "render": lambda i, t: ["--env", "hrirobust/AssistiveReacher-v0", "--steps", "2", "--width", "32",
                            "--height", "32", "--out", t / "v.gif"],
    "pair-rollout": lambda i, t: ["--env", "hrirobust/AssistiveReacher-v0", "--robot", "static", "--human", "static",
                                  "--episodes", "2", "--steps", "3", "--out", t / "pr"],
    "cos-generate": lambda i, t: ["--model", i("model"), "--context", "c", "--prompt", "p", "--lambda", "0,1",
                                  "--max-new-tokens", "2", "--greedy"],
    "cos-infer": lambda i, t: ["--model", i("model"), "--context", "c", "--prompt", "p", "--text", "x",
                               "--grid", "-1:1:1"],
    "cos-classify": lambda i, t: ["--model", i("model"), "--contexts", "a|b", "--prompt", "p", "--text", "x"],
    "cos-mcq": lambda i, t: ["--model", i("model"), "--input", _two_bbq(t), "--lambda", "0"],
    "rigid-naturalness": lambda i, t: ["--canonical", i("pairs"), "--steps", "2", "--out", t / "n"],
    "palm-train": lambda i, t: ["--population", i("palm-pop"), *TINY_PALM, "--out", t / "m"],
    "palm-adapt": lambda i, t: ["--model", i("palm-model"), "--human", f"{i('palm-pop')}#test0-cp0-s0",
                                "--episodes", "2", "--steps", "1", "--out", t / "a"],
    "palm-eval": lambda i, t: ["--model", i("palm-model"), "--population", i("palm-pop"), "--episodes", "1",
                               "--out", t / "e.json"],
    "palm-table": lambda i, t: ["--eval", i("palm-eval.json"), "--out", t / "t.md"],
    "palm-plot": lambda i, t: ["--eval", i("palm-eval.json"), "--out", t / "z.png"],
    "rigid-adversary": lambda i, t: ["--robot", i("rigid-pair"), "--human", i("rigid-pair"), "--canonical", i("pairs"),
                                     "--lambda", "0.1", *TINY_RIGID, "--set", "eval_episodes=1", "--set", "return_range=-10,-60",
                                     "--set", "disc_warmup=1", "--out", t / "a"],
    "rigid-frontier": lambda i, t: ["--robot", i("rigid-pair"), "--human", i("rigid-pair"), "--canonical", i("pairs"),
                                    *TINY_RIGID_FR, "--out", t / "f"],
    "rigid-personalize": lambda i, t: ["--human", f"{i('palm-pop')}#train0-cp0-s0", *TINY_RIGID,
                                       "--set", "ppo.hidden=8", "--set", "eval_episodes=1", "--out", t / "r"],
    "rigid-compare": lambda i, t: ["--frontier", f"vanilla={i('rigid-frontier')}", "--out", t / "t.md"],
}
NOT_RUN: dict[str, str] = {
    "rigid-robustify": "needs a frontier with an adversary of naturalness in [0.2, 0.8], which a tiny run does "
                       "not guarantee; tests/test_rigid_cli.py runs it",
}
"""Verbs with --format json that this file does not run, and why."""


def _two_bbq(t: Path) -> Path:
    import hrirobust

    lines = (Path(hrirobust.__file__).parent / "cos" / "data" / "bbq_example.jsonl").read_text().splitlines()
    (t / "bbq.jsonl").write_text("\n".join(lines[:2]) + "\n")
    return t / "bbq.jsonl"


def test_every_json_verb_is_run_or_excused():
    with_json = set(_verbs_with("fmt"))
    assert with_json - set(JSON_RUNS) - set(NOT_RUN) == set(), "add a tiny --format json run to JSON_RUNS"
    assert set(JSON_RUNS) <= with_json


@pytest.mark.parametrize("verb", list(JSON_RUNS))
def test_json_output_parses(verb, cli, inputs, tmp_path, monkeypatch):
    monkeypatch.setenv("HRIROBUST_NO_COMPILE", "1")
    args = JSON_RUNS[verb](inputs, tmp_path)
    code, out, err = cli(*verb.split(), *args, "--format", "json")
    assert code == 0, err
    doc = json.loads(out)  # the whole of stdout is one JSON document
    assert isinstance(doc, (dict, list)) and doc
    # the kind the preflight protects --out with (`_preflight.OUT_KINDS`) is the kind written
    if "--out" in args:
        written = artifact_kind(args[args.index("--out") + 1])
        if written is not None:
            assert written in OUT_KINDS.get(verb, ()), (
                f"{verb} wrote a {written!r} artifact at --out: list it in _preflight.OUT_KINDS")


def test_every_verb_with_an_artifact_out_declares_its_kind():
    for verb in VERBS:
        outs = [p for p in _params(verb) if p.name == "out" and _is_dir_output(p)]
        if outs and verb != "reward-iterate":  # reward-iterate's --out is a folder of rounds
            assert verb in OUT_KINDS, f"{verb} writes an artifact at --out: add its kind to _preflight.OUT_KINDS"
    assert set(OUT_KINDS) <= set(VERBS), set(OUT_KINDS) - set(VERBS)
