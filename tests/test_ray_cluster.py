"""`--executor ray --address` on a real cluster of two Ray nodes on this machine (`ray_cluster`):
a recipe and a rigid-frontier fan out over both nodes and give the artifacts `--jobs 2` gives,
an out the driver cannot see is one line naming the node and the path, and a signal to the
driver stops the steps running on the nodes (`ray.cancel`).

The cluster tests are slow (starting two nodes, PPO on the nodes): `make test-slow`. The
one-line errors are also checked without Ray, by an executor that pretends to be a remote node.
"""

from __future__ import annotations

import concurrent.futures as cf
import csv
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from helpers import one_line_error

from hrirobust.core.executors import CANCEL_GRACE_S, Executor
from hrirobust.core.recipes import load_recipe, read_lock
from hrirobust.core.recipes.lock import path_hash

TINY_FR = ["--steps", "1600", "--set", "adversary.eval_episodes=2", "--set", "adversary.disc_warmup=1",
           "--set", "adversary.return_range=-10,-60",
           "--rounds", "1", "--per-round", "2", "--seeds", "1", "--no-videos"]

NOT_HERE = re.compile(r"step '(\S+)' ran on node ([0-9a-f]{12}) \((\S+)\) but its out (\S+) is not on "
                      r"this machine: put the run folder on a filesystem every node sees")


@pytest.fixture(scope="module")
def cluster():
    from ray_cluster import two_node_cluster

    with two_node_cluster() as c:
        yield c


@pytest.fixture(scope="module")
def pair(tmp_path_factory):
    from rigid_fixtures import make_pair

    return make_pair(tmp_path_factory.mktemp("ray-cluster-pair"), steps=8_000)


def _rows(out: str) -> dict[str, dict]:
    return {r["step"]: r for r in json.loads(out.strip().splitlines()[-1])}


def _in(d: Path):
    """The recipe in `d` loaded as a run in `d` would load it (steps run where it is loaded)."""
    here = os.getcwd()
    os.chdir(d)
    try:
        return load_recipe(d / "r.yaml")
    finally:
        os.chdir(here)


def _outs(d: Path) -> dict[str, str | None]:
    """Each out of the recipe in `d` by its content hash, as the lock identifies it (an artifact
    by its manifest less the creation time)."""
    return {o: path_hash(d / o) for s in _in(d).steps for o in s.outs}


def _lock_steps(d: Path) -> dict:
    return read_lock(_in(d).lock_path)


# ------------------------------------------------------------------ a recipe on the cluster

FANOUT = """
vars:
  pair: PAIR
steps:
  - name: roll
    foreach: [0, 1]
    run: sleep 1 && hrirobust pair-rollout --robot {pair!q} --human {pair!q} --episodes 2 --seed {item} --out rollouts/{item}
    outs: ["rollouts/{item}"]
  - name: part
    foreach: [a, b]
    run: sleep 2 && mkdir -p parts && echo {item} > parts/{item}.txt
    deps: [roll]
    outs: ["parts/{item}.txt"]
  - name: join
    run: cat parts/a.txt parts/b.txt > joined.txt && ls rollouts > rollouts.txt
    deps: [part]
    outs: [joined.txt, rollouts.txt]
"""
# roll@0 and roll@1 start together, then part@a and part@b together: each pair, one CPU per node,
# can only run side by side on the two nodes


@pytest.mark.slow
def test_a_recipe_fans_out_over_both_nodes_as_jobs_2_does(cluster, pair, cli, tmp_path, monkeypatch):
    text = FANOUT.replace("PAIR", str(pair["pair"]))
    ray_dir, local_dir = tmp_path / "ray", tmp_path / "local"
    for d in (ray_dir, local_dir):
        d.mkdir()
        (d / "r.yaml").write_text(text)

    monkeypatch.chdir(ray_dir)
    code, out, err = cli("recipe", "run", "r.yaml", "--executor", "ray", "--address", cluster.address,
                         "--jobs", "2", "--format", "json")
    assert code == 0, err
    rows = _rows(out)
    assert {r["status"] for r in rows.values()} == {"ran"}
    # two steps started together, one CPU per node: side by side they ran on both nodes
    assert {rows["part@a"]["node"], rows["part@b"]["node"]} == {cluster.head, cluster.node2}
    assert {rows["roll@0"]["node"], rows["roll@1"]["node"]} == {cluster.head, cluster.node2}
    assert all(r["node_ip"] == cluster.ips[r["node"]] for r in rows.values())

    monkeypatch.chdir(local_dir)
    code, out, err = cli("recipe", "run", "r.yaml", "--jobs", "2", "--format", "json")
    assert code == 0, err
    assert "node" not in next(iter(_rows(out).values()))

    assert _outs(ray_dir) == _outs(local_dir)
    assert None not in _outs(ray_dir).values()
    assert (ray_dir / "joined.txt").read_text() == "a\nb\n"
    assert _lock_steps(ray_dir) == _lock_steps(local_dir)

    monkeypatch.chdir(ray_dir)  # and the lock the cluster wrote is the lock: nothing is stale
    code, out, err = cli("recipe", "run", "r.yaml", "--executor", "ray", "--address", cluster.address,
                         "--format", "json")
    assert code == 0, err
    assert {r["status"] for r in _rows(out).values()} == {"up to date"}


# ------------------------------------------------------------------ a rigid-frontier on the cluster

# timings, and what follows from them
_UNTIMED = {"cpu_s", "run_cpu_s_mean", "seconds", "wall_s", "steps_per_s", "sps"}


def _points(d: Path) -> list[dict]:
    with open(d / "points.csv") as fh:
        return [{k: v for k, v in r.items() if k not in _UNTIMED} for r in csv.DictReader(fh)]


@pytest.mark.slow
def test_a_rigid_frontier_on_the_cluster_matches_jobs_2(cluster, pair, cli, tmp_path):
    from hrirobust.core.artifacts import load_artifact

    p, c = str(pair["pair"]), str(pair["canonical"])
    args = ["rigid-frontier", "--robot", p, "--human", p, "--canonical", c, "--format", "json", *TINY_FR]
    code, out, err = cli(*args, "--out", tmp_path / "fr-ray", "--executor", "ray", "--address", cluster.address,
                         "--jobs", "2")
    assert code == 0, err
    code, out2, err = cli(*args, "--out", tmp_path / "fr-local", "--jobs", "2")
    assert code == 0, err

    ray_art, local_art = load_artifact(tmp_path / "fr-ray"), load_artifact(tmp_path / "fr-local")
    assert ray_art.manifest["files"] == local_art.manifest["files"]
    assert {k: v for k, v in ray_art.metrics.items() if k not in _UNTIMED} == \
        {k: v for k, v in local_art.metrics.items() if k not in _UNTIMED}
    assert _points(tmp_path / "fr-ray") == _points(tmp_path / "fr-local")
    assert len(_points(tmp_path / "fr-ray")) == 2
    # every run's adversary (weights, measure) and the plot are the same bytes, whichever node
    # trained it; what differs is timings (train.csv, points.csv, the manifests' metrics)
    same = [f for f in ray_art.manifest["files"] if Path(f).name not in ("train.csv", "points.csv", "manifest.json")]
    assert any(f.endswith(".safetensors") for f in same) and "frontier.png" in same
    for f in same:
        assert path_hash(tmp_path / "fr-ray" / f) == path_hash(tmp_path / "fr-local" / f), f


# ------------------------------------------------------------------ an out the driver cannot see

TWO = """
steps:
  - name: a
    run: sleep 2 && echo a > a.txt
    outs: [a.txt]
  - name: b
    run: sleep 2 && echo b > b.txt
    outs: [b.txt]
"""


@pytest.mark.slow
def test_an_out_only_its_node_has_is_one_line(cluster, cli, workdir, monkeypatch):
    """A node whose files this machine does not see (simulated: the runner is made blind to what
    the steps write, which their nodes still see): one line naming the step, the node and the
    out, and no step recorded or left behind."""
    from hrirobust.core.recipes import schedule

    (workdir / "r.yaml").write_text(TWO)
    monkeypatch.setattr(schedule, "_here", lambda recipe, out: False)
    code, _, err = cli("recipe", "run", "r.yaml", "--executor", "ray", "--address", cluster.address,
                       "--jobs", "2", "--format", "json")
    line = one_line_error(code, err, "is not on this machine")
    m = NOT_HERE.search(line)
    assert m, line
    step, node, ip, out = m.groups()
    full = next(n for n in cluster.ips if n.startswith(node))
    assert ip == cluster.ips[full]
    assert out == f"{step}.txt"
    assert not _lock_steps(workdir)
    assert not (workdir / "a.txt").exists() and not (workdir / "b.txt").exists()


class _Elsewhere(Executor):
    """Runs a step here, then answers as a node of another machine would: the outs the step
    wrote are moved away (they are "there", not here), or, with `no_cwd`, the run's folder is
    not there at all."""

    name = "ray"
    NODE = {"id": "ab12cd34ef56" + "0" * 44, "ip": "10.0.0.7"}

    def __init__(self, no_cwd: bool = False):
        self.no_cwd = no_cwd

    def submit(self, fn, *args, **kwargs):
        fut: cf.Future = cf.Future()
        if self.no_cwd:
            fut.set_result((1, "", {"node": self.NODE, "cwd": False, "outs": []}))
            return fut
        code, out, where = fn(*args, **kwargs)
        cwd = Path(args[1])
        for o in where["outs"]:
            shutil.move(cwd / o, cwd / f"elsewhere-{o}")
        fut.set_result((code, out, {**where, "node": self.NODE}))
        return fut


@pytest.mark.parametrize("no_cwd, needles", [
    (False, ["step 'a' ran on node ab12cd34ef56 (10.0.0.7) but its out a.txt is not on this machine: "
             "put the run folder on a filesystem every node sees"]),
    (True, ["step 'a' was sent to node ab12cd34ef56 (10.0.0.7), which does not have the run's folder",
            "put the run folder on a filesystem every node sees"]),
])
def test_a_remote_step_whose_files_are_not_here_is_one_line(no_cwd, needles, cli, workdir, monkeypatch):
    import hrirobust.core.executors as executors

    (workdir / "r.yaml").write_text("steps:\n  - name: a\n    run: echo a > a.txt\n    outs: [a.txt]\n"
                                    "  - name: b\n    run: cat a.txt > b.txt\n    deps: [a]\n    outs: [b.txt]\n")
    monkeypatch.setattr(executors, "make_executor", lambda *a, **k: _Elsewhere(no_cwd))
    code, _, err = cli("recipe", "run", "r.yaml", "--executor", "ray", "--format", "json")
    one_line_error(code, err, *needles)
    assert not _lock_steps(workdir) and not (workdir / "b.txt").exists()


class _FrontierElsewhere(Executor):
    """Answers every adversary run as a node of another machine would, its artifact not here."""

    name = "ray"

    def submit(self, fn, *args, **kwargs):
        fut: cf.Future = cf.Future()
        job = args[1]  # a group of runs (`frontier.run_group`)
        fut.set_result(([{"name": Path(r["out"]).name} for r in job["runs"]], _Elsewhere.NODE))
        return fut


def test_a_frontier_run_written_on_another_machine_is_one_line(pair, cli, tmp_path, monkeypatch):
    import hrirobust.core.executors as executors

    monkeypatch.setattr(executors, "make_executor", lambda *a, **k: _FrontierElsewhere())
    p, c = str(pair["pair"]), str(pair["canonical"])
    code, _, err = cli("rigid-frontier", "--robot", p, "--human", p, "--canonical", c, "--out", tmp_path / "fr",
                       "--executor", "ray", *TINY_FR)
    one_line_error(code, err, "adversary run lam1e-05-s0-", "ran on node ab12cd34ef56 (10.0.0.7) but its out",
                   str(tmp_path / "fr.runs"), "is not on this machine")
    assert not (tmp_path / "fr").exists()


def test_an_address_where_nothing_listens_is_one_line_at_once(cli, workdir):
    pytest.importorskip("ray")
    import socket

    with socket.socket() as sock:  # a port that was free a moment ago: nothing listens there now
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    (workdir / "r.yaml").write_text("steps:\n  - name: a\n    run: echo a > a.txt\n    outs: [a.txt]\n")
    t = time.monotonic()
    code, _, err = cli("recipe", "run", "r.yaml", "--executor", "ray", "--address", f"127.0.0.1:{port}")
    one_line_error(code, err, f"--address 127.0.0.1:{port}: nothing answers there", "ray start --head")
    assert time.monotonic() - t < 15 and not (workdir / "a.txt").exists()


# ------------------------------------------------------------------ signals reach the nodes

SLEEPERS = """
steps:
  - name: nap
    foreach: [a, b]
    run: mkdir -p {item} && echo $$ > {item}/pid && trap 'touch ../{item}.term; exit 143' TERM && sleep 120 && touch {item}/done
    outs: ["{item}"]
"""
# each step notes the SIGTERM its node's task sends its process group (outside its out, which the
# run removes); a step that was only killed (ray.cancel with force=True) would leave no note


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_to_the_driver_stops_the_steps_on_the_nodes(sig, cluster, workdir):
    (workdir / "r.yaml").write_text(SLEEPERS)
    driver = subprocess.Popen(
        [sys.executable, "-c", "import sys; from hrirobust.cli.main import run; sys.exit(run(sys.argv[1:]))",
         "recipe", "run", "r.yaml", "--executor", "ray", "--address", cluster.address, "--jobs", "2"],
        cwd=workdir, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True)
    try:
        pids: dict[str, int] = {}
        deadline = time.monotonic() + 90
        while len(pids) < 2 and time.monotonic() < deadline and driver.poll() is None:
            for item in ("a", "b"):
                with_pid = workdir / item / "pid"
                if item not in pids and with_pid.is_file() and with_pid.read_text().strip():
                    pids[item] = int(with_pid.read_text())
            time.sleep(0.1)
        assert len(pids) == 2, f"the steps never started: {driver.poll()}"
        assert all(_alive(p) for p in pids.values())
        # the steps are not in the driver's process group nor its children: only Ray reaches them
        assert all(os.getpgid(p) != driver.pid for p in pids.values())
        t = time.monotonic()
        driver.send_signal(sig)
        out, _ = driver.communicate(timeout=60)
        assert driver.returncode == 128 + sig, out
        assert time.monotonic() - t < CANCEL_GRACE_S, "the steps ended by the graceful cancel"
    finally:
        if driver.poll() is None:
            os.killpg(driver.pid, signal.SIGKILL)
    deadline = time.monotonic() + 10
    while any(_alive(p) for p in pids.values()) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not any(_alive(p) for p in pids.values()), "a step kept running on its node"
    assert (workdir.parent / "a.term").exists() and (workdir.parent / "b.term").exists(), \
        "each step got SIGTERM on its node (node2 was started with SIGINT ignored)"
    assert "the running steps were stopped" in out
    assert not (workdir / "a").exists() and not (workdir / "b").exists(), "partial outs are removed"
    assert not _lock_steps(workdir)
