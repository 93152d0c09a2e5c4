"""A real Ray cluster of two nodes on this machine, for tests of `--executor ray --address`.

`two_node_cluster()` starts a head (`ray start --head`) and a second node (`ray start --address`)
as two processes of this test run, each with one CPU, its own temp dir (Ray allows one per node:
`--temp-dir` "can be specified per node") and a small object store; the second node also has a
custom resource `node2`, and is started as `ray start ... &` in a script (a SLURM job's, say)
starts it: with SIGINT ignored, which its workers inherit (so `ray.cancel` must still work). Both use `--block`, in sessions of their own, so that the cluster is
ended by signalling just those two process groups (and any process left that names the cluster's
temp dir): `ray stop` would stop every Ray of this user on the machine, other test runs' too.

Workers of both nodes import hrirobust from this checkout (PYTHONPATH), as a shared
installation on a real cluster would.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
OBJECT_STORE_BYTES = 80 * 1024 * 1024
START_TIMEOUT_S = 120.0


@dataclasses.dataclass
class Cluster:
    address: str
    """HOST:PORT of the head's GCS, as `--address` takes it."""
    head: str
    """Node id of the head."""
    node2: str
    """Node id of the second node."""
    ips: dict[str, str]
    """Each node's address as Ray has it (this machine's, whatever address the nodes were given)."""
    temp: Path


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _ray_cli() -> str:
    beside = Path(sys.executable).parent / "ray"
    found = str(beside) if beside.is_file() else shutil.which("ray")
    if found is None:
        pytest.skip("the ray command is not installed beside this Python")
    return found


def _wait_started(proc: subprocess.Popen, log: Path, what: str) -> None:
    deadline = time.monotonic() + START_TIMEOUT_S
    while time.monotonic() < deadline:
        text = log.read_text(errors="replace") if log.exists() else ""
        if "Ray runtime started" in text:
            return
        if proc.poll() is not None:
            raise RuntimeError(f"ray start ({what}) exited {proc.returncode}:\n{text[-3000:]}")
        time.sleep(0.25)
    raise RuntimeError(f"ray start ({what}) did not start within {START_TIMEOUT_S:.0f}s:\n"
                       f"{log.read_text(errors='replace')[-3000:]}")


_NODES = """
import json, sys, time, ray
ray.init(address=sys.argv[1], include_dashboard=False, log_to_driver=False)
deadline = time.time() + 60
while time.time() < deadline:
    alive = [n for n in ray.nodes() if n["Alive"]]
    if len(alive) == 2:
        break
    time.sleep(0.25)
print(json.dumps([{"id": n["NodeID"], "ip": n["NodeManagerAddress"], "node2": "node2" in n["Resources"]}
                  for n in alive]))
"""


def _stop(procs: list[subprocess.Popen], temp: Path) -> None:
    """End the nodes: SIGTERM to each `ray start --block` group (it stops its own processes),
    SIGKILL to what is left of them, then to any process still naming the cluster's temp dir."""
    for proc in reversed(procs):  # the second node while the head is there to see it go
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(proc.pid, signal.SIGTERM)
        with contextlib.suppress(subprocess.TimeoutExpired):
            proc.wait(20)
    for proc in procs:
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(proc.pid, signal.SIGKILL)
        with contextlib.suppress(subprocess.TimeoutExpired):
            proc.wait(5)
    mark = str(temp).encode()
    for pid in (int(p) for p in os.listdir("/proc") if p.isdigit()):
        try:
            cmdline = Path(f"/proc/{pid}/cmdline").read_bytes()
        except OSError:
            continue
        if mark in cmdline and pid != os.getpid():
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.kill(pid, signal.SIGKILL)


@contextlib.contextmanager
def two_node_cluster() -> Iterator[Cluster]:
    """Start the two nodes, yield the cluster, stop it (see the module's docstring)."""
    pytest.importorskip("ray", reason="ray is not installed (pip install 'hrirobust[distributed]')")
    ray = _ray_cli()
    # short: Ray's Unix sockets live under the temp dir, and a socket path has at most 107 bytes
    temp = Path(tempfile.mkdtemp(prefix="hriray-", dir="/tmp"))
    # no drain on SIGTERM (Ray waits up to 30 s for a node to drain, for Serve's sake)
    env = {**os.environ, "RAY_USAGE_STATS_ENABLED": "0", "RAY_GRACEFUL_SHUTDOWN_DRAIN_TIMEOUT_S": "0",
           "PYTHONPATH": os.pathsep.join([str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])])}
    common = ["--num-cpus=1", f"--object-store-memory={OBJECT_STORE_BYTES}", "--disable-usage-stats",
              "--block"]
    port = _free_port()
    address = f"127.0.0.1:{port}"
    procs: list[subprocess.Popen] = []

    def start(what: str, *args: str, sigint_ignored: bool = False) -> None:
        log = temp / f"{what}.log"
        with open(log, "wb") as fh:
            procs.append(subprocess.Popen(
                [ray, "start", *args, f"--temp-dir={temp / what}", *common], stdout=fh,
                stderr=subprocess.STDOUT, env=env, cwd=temp, start_new_session=True,
                preexec_fn=(lambda: signal.signal(signal.SIGINT, signal.SIG_IGN)) if sigint_ignored else None))
        _wait_started(procs[-1], log, what)

    try:
        start("head", "--head", f"--port={port}", "--include-dashboard=false")
        start("node2", f"--address={address}", '--resources={"node2": 1}', sigint_ignored=True)
        out = subprocess.run([sys.executable, "-c", _NODES, address], env=env, capture_output=True,
                             text=True, timeout=120)
        if out.returncode != 0:
            raise RuntimeError(f"the cluster did not answer:\n{out.stderr[-3000:]}")
        nodes = json.loads(out.stdout.strip().splitlines()[-1])
        if len(nodes) != 2:
            raise RuntimeError(f"expected 2 nodes alive, got {nodes}")
        head = next(n["id"] for n in nodes if not n["node2"])
        node2 = next(n["id"] for n in nodes if n["node2"])
        yield Cluster(address, head, node2, {n["id"]: n["ip"] for n in nodes}, temp)
    finally:
        _stop(procs, temp)
        shutil.rmtree(temp, ignore_errors=True)
