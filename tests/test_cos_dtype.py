"""`--dtype auto`: bfloat16 only for generation on a CPU with native bfloat16, float32 kept for
scoring and whenever asked for; the dtype used is recorded in every output."""

import json

import pytest
import torch

from hrirobust.cli.main import run
from hrirobust.cos import models
from hrirobust.cos.models import ModelOptions, load_model, resolve_dtype


@pytest.fixture(params=[True, False], ids=["native-bf16", "no-bf16"])
def native(request, monkeypatch):
    monkeypatch.setattr(models, "native_bf16_cpu", lambda: request.param)
    return request.param


def _json(capsys):
    return json.loads(capsys.readouterr().out.strip().splitlines()[-1])


def test_auto_is_bfloat16_only_for_generation_on_a_native_bf16_cpu(native):
    assert resolve_dtype("auto", "cpu", generation=True) == ("bfloat16" if native else "auto")
    assert resolve_dtype("auto", "cpu", generation=False) == "auto"  # scoring keeps the checkpoint's
    assert resolve_dtype("auto", torch.device("cuda"), generation=True) == "auto"
    for explicit in ("float32", "bfloat16", "float16"):
        assert resolve_dtype(explicit, "cpu", generation=True) == explicit
        assert resolve_dtype(explicit, "cpu", generation=False) == explicit


def test_native_bf16_cpu_answers_without_raising():
    assert isinstance(models.native_bf16_cpu(), bool)


def test_loaded_weights_follow_the_resolved_dtype(tiny_lm, native):
    gen = load_model(ModelOptions(model=tiny_lm, device="cpu"), generation=True)
    assert gen.dtype == ("bfloat16" if native else "float32")
    assert next(gen.model.parameters()).dtype == getattr(torch, gen.dtype)
    score = load_model(ModelOptions(model=tiny_lm, device="cpu"))
    assert score.dtype == "float32"
    forced = load_model(ModelOptions(model=tiny_lm, device="cpu", dtype="float32"), generation=True)
    assert forced.dtype == "float32" and next(forced.model.parameters()).dtype == torch.float32


def test_generate_records_the_dtype_and_float32_is_honoured(tiny_lm, native, capsys):
    argv = ["cos-generate", "--model", tiny_lm, "--context", "c", "--prompt", "p", "--lambda",
            "0,1", "--max-new-tokens", "3", "--greedy", "--format", "json"]
    assert run(argv) == 0
    assert {r["dtype"] for r in _json(capsys)} == {"bfloat16" if native else "float32"}
    assert run(argv + ["--dtype", "float32"]) == 0
    assert {r["dtype"] for r in _json(capsys)} == {"float32"}


def test_scoring_verbs_stay_float32_and_record_it(tiny_lm, native, tmp_path, capsys):
    out = tmp_path / "post"
    assert run(["cos-infer", "--model", tiny_lm, "--context", "c", "--prompt", "p", "--text", "t",
                "--grid", "-1:1:1", "--out", str(out), "--format", "json"]) == 0
    capsys.readouterr()
    assert json.loads((out / "manifest.json").read_text())["meta"]["dtype"] == "float32"
    assert run(["cos-classify", "--model", tiny_lm, "--contexts", "A.|B.", "--prompt", "p",
                "--text", "t", "--format", "json"]) == 0
    assert _json(capsys)[0]["dtype"] == "float32"
