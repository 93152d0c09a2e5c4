import json

import numpy as np
import pytest
import torch

from hrirobust.core.artifacts import (
    MANIFEST,
    atomic_file,
    load_artifact,
    manifest_sha256,
    write_artifact,
)
from hrirobust.core.errors import UsageError


def _write(path, value=1.0, kind="policy", **kw):
    with write_artifact(path, kind, schema=1, config={"lr": 0.1, "hidden": (4, 4)}, **kw) as w:
        w.save_tensors({"w": torch.full((2, 2), value)}, "weights.safetensors")
        w.save_npz({"x": np.arange(3)}, "data.npz")
        w.save_jsonl([{"a": 1}, {"a": 2}], "rows.jsonl")
        w.save_csv([{"a": 1, "b": 2}], "table.csv")
        w.meta["obs_dim"] = 3
        w.metrics["train/loss"] = 0.5
    return path


def test_roundtrip_and_manifest(tmp_path):
    src = _write(tmp_path / "src")
    out = _write(tmp_path / "a", inputs=[src])
    art = load_artifact(out, "policy", schema=1)
    m = art.manifest
    assert m["kind"] == "policy" and m["schema"] == 1
    assert m["config"] == {"lr": 0.1, "hidden": [4, 4]}
    assert m["inputs"] == {str(src): manifest_sha256(src)}
    assert "created" in m and "hrirobust_version" in m
    assert sorted(m["files"]) == ["data.npz", "rows.jsonl", "table.csv", "weights.safetensors"]
    assert torch.equal(art.load_tensors("weights.safetensors")["w"], torch.ones(2, 2))
    assert art.load_npz("data.npz")["x"].tolist() == [0, 1, 2]
    assert art.load_jsonl("rows.jsonl") == [{"a": 1}, {"a": 2}]
    assert art.load_csv("table.csv") == [{"a": "1", "b": "2"}]
    assert art.meta["obs_dim"] == 3 and art.metrics["train/loss"] == 0.5


def test_killed_writer_leaves_old_artifact_intact(tmp_path):
    out = _write(tmp_path / "a", value=1.0)
    before = (out / MANIFEST).read_bytes()
    with pytest.raises(RuntimeError):
        with write_artifact(out, "policy") as w:
            w.save_tensors({"w": torch.zeros(2, 2)}, "weights.safetensors")
            raise RuntimeError("killed mid-write")
    assert (out / MANIFEST).read_bytes() == before
    art = load_artifact(out, "policy")
    assert torch.equal(art.load_tensors("weights.safetensors")["w"], torch.ones(2, 2))
    # nothing else that loads was left beside it
    siblings = [p for p in tmp_path.iterdir() if p != out]
    assert siblings == []


def test_killed_first_write_leaves_nothing_that_loads(tmp_path):
    out = tmp_path / "new"
    with pytest.raises(KeyboardInterrupt):
        with write_artifact(out, "policy") as w:
            w.save_npz({"x": np.zeros(3)}, "x.npz")
            raise KeyboardInterrupt
    assert not out.exists()
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(UsageError, match="does not exist"):
        load_artifact(out)


def test_replace_with_complete_new_artifact(tmp_path):
    out = _write(tmp_path / "a", value=1.0)
    _write(out, value=2.0)
    art = load_artifact(out, "policy")
    assert torch.equal(art.load_tensors("weights.safetensors")["w"], torch.full((2, 2), 2.0))
    assert [p.name for p in tmp_path.iterdir()] == ["a"]


def test_wrong_kind(tmp_path):
    out = _write(tmp_path / "a", kind="trajectories")
    with pytest.raises(UsageError, match=r"is a 'trajectories' artifact, expected 'policy'"):
        load_artifact(out, "policy", what="--policy")


def test_newer_schema(tmp_path):
    out = _write(tmp_path / "a")
    m = json.loads((out / MANIFEST).read_text())
    m["schema"] = 7
    (out / MANIFEST).write_text(json.dumps(m))
    with pytest.raises(UsageError, match="schema 7 .* reads up to schema 1; upgrade"):
        load_artifact(out, "policy", schema=1)


def test_missing_file(tmp_path):
    out = _write(tmp_path / "a")
    (out / "data.npz").unlink()
    with pytest.raises(UsageError, match="missing its file 'data.npz'"):
        load_artifact(out, "policy")


def test_truncated_manifest(tmp_path):
    out = _write(tmp_path / "a")
    text = (out / MANIFEST).read_text()
    (out / MANIFEST).write_text(text[: len(text) // 2])
    with pytest.raises(UsageError, match="not valid JSON .* truncated"):
        load_artifact(out)


def test_not_an_artifact(tmp_path):
    (tmp_path / "d").mkdir()
    with pytest.raises(UsageError, match="has no manifest.json"):
        load_artifact(tmp_path / "d")
    (tmp_path / "d" / "precious.txt").write_text("x")
    with pytest.raises(UsageError, match="non-empty directory that is not an artifact"):
        with write_artifact(tmp_path / "d", "policy"):
            pass
    assert (tmp_path / "d" / "precious.txt").exists()


def test_no_pickle(tmp_path):
    out = tmp_path / "a"
    with write_artifact(out, "x") as w:
        w.save_npz({"x": np.zeros(2)}, "x.npz")
    # an npz holding an object array (which needs pickle) is refused, not unpickled
    np.savez(out / "x.npz", x=np.array([{"evil": 1}], dtype=object))
    with pytest.raises(UsageError, match="cannot read"):
        load_artifact(out).load_npz("x.npz")


def test_atomic_file(tmp_path):
    p = tmp_path / "out.jsonl"
    with atomic_file(p) as f:
        f.write("a\n")
    with pytest.raises(ValueError):
        with atomic_file(p) as f:
            f.write("partial")
            raise ValueError
    assert p.read_text() == "a\n"
    assert [x.name for x in tmp_path.iterdir()] == ["out.jsonl"]
