import importlib.util
import json
import os
import textwrap
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hrirobust.core.errors import UsageError
from hrirobust.core.recipes import (
    load_recipe,
    parse_recipe,
    path_hash,
    read_lock,
    run_recipe,
    substitute,
    topological_order,
)


@pytest.fixture
def workdir(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    return tmp_path


def _recipe(path, body):
    path.write_text(textwrap.dedent(body))
    return path


THREE = """
vars:
  out: runs
  fail: "1"
steps:
  - name: a
    run: mkdir -p {out} && echo A > {out}/a.txt
    outs: [{out}/a.txt]
  - name: b
    run: test {fail} = 0 && echo B > {out}/b.txt || (echo partial > {out}/b.txt; exit 3)
    deps: [{out}/a.txt]
    outs: [{out}/b.txt]
  - name: c
    run: cat {out}/a.txt {out}/b.txt > {out}/c.txt
    deps: [b, "{out}/a.txt"]
    outs: [{out}/c.txt]
  - name: d
    run: echo D > {out}/d.txt
    deps: [a]
    outs: [{out}/d.txt]
"""


def _statuses(results):
    return {r.name: r.status for r in results}


def test_failure_then_fix_runs_only_failed_and_dependents(workdir):
    f = _recipe(workdir / "r.yaml", THREE)
    res = run_recipe(load_recipe(f))
    assert _statuses(res) == {"a": "ran", "b": "failed", "c": "blocked", "d": "ran"}
    assert not (workdir / "runs/b.txt").exists(), "partial out of the failed step is removed"
    lock = read_lock(load_recipe(f).lock_path)
    assert set(lock) == {"a", "d"}, "the failed step leaves the lock untouched"
    a_mtime = os.path.getmtime(workdir / "runs/a.txt")

    res = run_recipe(load_recipe(f, {"fail": "0"}))
    assert _statuses(res) == {"a": "up to date", "b": "ran", "c": "ran", "d": "up to date"}
    assert os.path.getmtime(workdir / "runs/a.txt") == a_mtime
    assert (workdir / "runs/c.txt").read_text() == "A\nB\n"

    res = run_recipe(load_recipe(f, {"fail": "0"}))
    assert set(_statuses(res).values()) == {"up to date"}


def test_changed_out_or_dep_reruns(workdir):
    f = _recipe(workdir / "r.yaml", THREE)
    run_recipe(load_recipe(f, {"fail": "0"}))
    (workdir / "runs/a.txt").write_text("edited\n")
    res = run_recipe(load_recipe(f, {"fail": "0"}))
    # a's out changed by hand: a re-runs and restores the same content, so b, c, d stay
    assert _statuses(res) == {"a": "ran", "b": "up to date", "c": "up to date", "d": "up to date"}
    f.write_text(THREE.replace("echo A >", "echo AA >"))
    res = run_recipe(load_recipe(f, {"fail": "0"}))
    # a's command and output changed: everything downstream (by path or by name) re-runs
    assert _statuses(res) == {"a": "ran", "b": "ran", "c": "ran", "d": "ran"}
    (workdir / "runs/c.txt").unlink()
    assert _statuses(run_recipe(load_recipe(f, {"fail": "0"})))["c"] == "ran"


def test_dry_run_force_only(workdir):
    f = _recipe(workdir / "r.yaml", THREE)
    res = run_recipe(load_recipe(f, {"fail": "0"}), dry_run=True)
    assert set(_statuses(res).values()) == {"would run"}
    assert not (workdir / "runs").exists()
    run_recipe(load_recipe(f, {"fail": "0"}))
    res = run_recipe(load_recipe(f, {"fail": "0"}), dry_run=True)
    assert set(_statuses(res).values()) == {"up to date"}
    assert _statuses(run_recipe(load_recipe(f, {"fail": "0"}), force=True)) == dict.fromkeys("abcd", "ran")
    assert _statuses(run_recipe(load_recipe(f, {"fail": "0"}), only="d", force=True)) == {"d": "ran"}
    with pytest.raises(UsageError, match="no such step"):
        run_recipe(load_recipe(f), only="zzz")
    with pytest.raises(UsageError, match="--jobs 0"):
        run_recipe(load_recipe(f), jobs=0)


def test_parallel_jobs(workdir):
    body = "steps:\n" + "".join(
        f"  - name: s{i}\n    run: sleep 0.5 && echo {i} > s{i}.txt\n    outs: [s{i}.txt]\n" for i in range(4)
    )
    f = _recipe(workdir / "p.yaml", body)
    import time

    t0 = time.perf_counter()
    res = run_recipe(load_recipe(f), jobs=4)
    assert set(_statuses(res).values()) == {"ran"}
    assert time.perf_counter() - t0 < 1.9, "independent steps ran concurrently"


def _run_and_interrupt(workdir, jobs, started, group):
    """Run r.yaml in a runner process of its own, wait until `started` exists, send SIGINT (to
    the runner's whole process group, as a terminal's Ctrl-C, or to the runner alone) and check
    that the runner fails."""
    import signal
    import subprocess
    import sys
    import time

    code = ("from hrirobust.core.recipes import load_recipe, run_recipe; "
            f"run_recipe(load_recipe('r.yaml'), jobs={jobs})")
    proc = subprocess.Popen([sys.executable, "-c", code], start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 60
        while not started.exists() and time.monotonic() < deadline:
            time.sleep(0.05)
        assert started.exists(), "the step never started"
        (os.killpg if group else os.kill)(proc.pid, signal.SIGINT)
        assert proc.wait(timeout=60) != 0
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)


@pytest.mark.parametrize("jobs", [1, 2])
def test_interrupted_run_removes_the_partial_outs_of_running_steps(workdir, jobs):
    _recipe(workdir / "r.yaml", """
steps:
  - name: done
    run: echo ok > done.txt
    outs: [done.txt]
  - name: slow
    run: echo partial > slow.txt && sleep 30
    deps: [done]
    outs: [slow.txt]
""")
    _run_and_interrupt(workdir, jobs, workdir / "slow.txt", group=True)  # Ctrl-C reaches runner and step
    assert not (workdir / "slow.txt").exists(), "the interrupted step's out is removed"
    assert (workdir / "done.txt").read_text() == "ok\n"
    assert set(read_lock(load_recipe(workdir / "r.yaml").lock_path)) == {"done"}


def test_an_interrupted_step_leaves_no_background_job_behind(workdir):
    """A step that runs its commands in the background and waits (the causal-confusion and
    noisy-teacher recipes fit three seeds so): a non-interactive bash starts such commands with
    SIGINT ignored, and a Python program started so never sees Ctrl-C. The forwarded SIGINT ends
    the shell only, so the runner ends the rest of the step's group before it removes the outs,
    and nothing writes them afterwards (2026-12-25: three policy-train runs finished and wrote
    their artifacts after the recipe had stopped)."""
    import time

    _recipe(workdir / "r.yaml", """
steps:
  - name: slow
    run: >-
      python -c "import time; time.sleep(3); open('slow.txt', 'w').write('late')" &
      python -c "import time; time.sleep(3); open('slow2.txt', 'w').write('late')" &
      echo started > flag.txt; wait
    outs: [slow.txt, slow2.txt]
""")
    _run_and_interrupt(workdir, 1, workdir / "flag.txt", group=False)  # the runner forwards it
    time.sleep(3.5)  # past the moment the background jobs would have written
    assert not (workdir / "slow.txt").exists() and not (workdir / "slow2.txt").exists()


@pytest.mark.skipif(importlib.util.find_spec("ray") is None, reason="ray not installed")
def test_ray_executor(workdir):
    f = _recipe(workdir / "r.yaml", THREE)
    res = run_recipe(load_recipe(f, {"fail": "0"}), executor="ray", jobs=2)
    assert set(_statuses(res).values()) == {"ran"}
    assert (workdir / "runs/c.txt").read_text() == "A\nB\n"


@pytest.mark.parametrize("body, match", [
    ("steps:\n  - name: a\n    run: x\n    deps: [b]\n  - name: b\n    run: y\n    deps: [a]\n",
     "steps form a cycle: a -> b -> a"),
    ("steps:\n  - name: a\n    run: x\n    deps: [no/such/path]\n", "line 2: step 'a' depends on 'no/such/path'"),
    ("steps:\n  - name: a\n    run: x\n  - name: a\n    run: y\n", "line 4: duplicate step name 'a'"),
    ("steps:\n  - name: a\n", "step 'a' needs a 'run' command"),
    ("steps:\n  - name: a\n    run: echo {nope}\n", "unknown variable {nope}"),
    ("steps:\n  - name: a\n    run: x\n    out: [y]\n", "unknown step key"),
    ("steps:\n  - name: a\n    run: [x\n", "line 4, column 1: invalid YAML"),
    ("vars: {a: 1}\nstps: []\n", "unknown top-level key"),
    ("steps: []\n", "non-empty list"),
])
def test_malformed(body, match, workdir):
    with pytest.raises(UsageError, match=match):
        parse_recipe(body, "r.yaml")


def test_set_unknown_var(workdir):
    with pytest.raises(UsageError, match="has no var 'x'"):
        parse_recipe("vars: {a: 1}\nsteps:\n  - {name: s, run: echo}\n", "r.yaml", {"x": 1})


def test_vars_refer_to_vars_and_shell_braces_survive():
    r = parse_recipe(
        "vars:\n  root: runs\n  out: '{root}/x'\nsteps:\n  - name: s\n    run: echo ${HOME} {{lit}} {out}\n",
        "r.yaml",
    )
    assert r.steps[0].run == "echo ${HOME} {lit} runs/x"


def test_lock_beside_outputs(workdir):
    r = parse_recipe("steps:\n  - {name: s, run: echo, outs: [runs/q/a, runs/q/b]}\n", "demo.yaml")
    assert r.lock_path == workdir / "runs/q/.demo.recipe.lock"


def test_path_hash_artifact_and_dir(workdir):
    d = workdir / "d"
    d.mkdir()
    (d / "x").write_text("1")
    h1 = path_hash(d)
    (d / "x").write_text("2")
    assert path_hash(d) != h1
    (d / "manifest.json").write_text(json.dumps({"kind": "k"}))
    assert path_hash(d).startswith("artifact:")
    assert path_hash(workdir / "missing") is None


# ---------------------------------------------------------------- properties

names = st.from_regex(r"[a-z][a-z0-9_]{0,6}", fullmatch=True)
values = st.text(alphabet=st.characters(blacklist_characters="{}\x00", blacklist_categories=["Cs"]), max_size=12)


@given(st.dictionaries(names, values, min_size=1, max_size=5), st.data())
def test_substitute_replaces_every_var(variables, data):
    keys = data.draw(st.lists(st.sampled_from(sorted(variables)), min_size=1, max_size=6))
    template = " ".join("{" + k + "}" for k in keys)
    assert substitute(template, variables) == " ".join(str(variables[k]) for k in keys)


@given(values)
def test_substitute_is_identity_without_braces(text):
    assert substitute(text, {}) == text


@settings(max_examples=60, deadline=None)
@given(st.integers(2, 8), st.data())
def test_random_dags_order_respects_deps(n, data):
    edges = {i: data.draw(st.lists(st.integers(0, i - 1), max_size=3, unique=True)) if i else [] for i in range(n)}
    perm = data.draw(st.permutations(range(n)))
    lines = ["steps:"]
    for i in perm:
        lines += [f"  - name: s{i}", f"    run: echo {i}", f"    outs: [o{i}]",
                  f"    deps: [{', '.join(f'o{j}' for j in edges[i])}]"]
    order = topological_order(parse_recipe("\n".join(lines) + "\n", "r.yaml"))
    pos = {name: k for k, name in enumerate(order)}
    assert sorted(order) == sorted(f"s{i}" for i in range(n))
    for i, ups in edges.items():
        for j in ups:
            assert pos[f"s{j}"] < pos[f"s{i}"]


@settings(max_examples=40, deadline=None)
@given(st.integers(2, 6))
def test_any_ring_is_a_cycle(n):
    lines = ["steps:"]
    for i in range(n):
        lines += [f"  - name: s{i}", "    run: echo", f"    outs: [o{i}]", f"    deps: [o{(i + 1) % n}]"]
    with pytest.raises(UsageError, match="cycle"):
        parse_recipe("\n".join(lines) + "\n", "r.yaml")


def test_readme_recipe_example_runs(workdir):
    """The recipe example in README.md parses and runs as written."""
    from pathlib import Path

    readme = (Path(__file__).resolve().parent.parent / "README.md").read_text()
    block = readme.split("```yaml\n", 1)[1].split("```", 1)[0]
    f = workdir / "example.yaml"
    f.write_text(block)
    res = run_recipe(load_recipe(f, {"seed": "1"}))
    assert _statuses(res) == {"info": "ran", "summary": "ran"}
    assert (workdir / "runs/example/torch.txt").read_text().strip().startswith("2.")
    assert set(_statuses(run_recipe(load_recipe(f))).values()) == {"up to date"}


@pytest.mark.skipif(not Path("/proc/self/autogroup").exists(), reason="no sched_autogroup on this kernel")
def test_a_niced_runner_starts_its_steps_with_its_niceness(tmp_path):
    """A step leads a session of its own, which Linux schedules as a group at nice 0 unless told:
    the runner gives the step's session its own niceness, so `nice -n 4 hrirobust recipe run`
    yields the CPU to other work as it says."""
    import subprocess
    import sys

    # 4 above the niceness the suite runs at (0 unless the suite itself was niced)
    want = str(min(os.nice(0) + 4, 19))
    code = ("import os; os.nice(4); from hrirobust.core.recipes.process import run_command; "
            "print(run_command('cat /proc/self/autogroup; nice', '.', None, True)[1])")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path,
                         env={**os.environ, "PYTHONPATH": str(Path(__file__).parents[1])}, check=True).stdout
    autogroup, nice = out.split()[-3:-1], out.split()[-1]
    assert autogroup == ["nice", want] and nice == want, out
