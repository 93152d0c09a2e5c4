"""rigid-compare with several replicate frontiers per method: rows are mean ± std over replicates
and orderings are paired tests over them (issue 32: one frontier's bootstrap understates the spread
between runs of the chain). Frontiers of one point each, so every AUC is naturalness x
adversarialness and the figures below are worked by hand."""

from __future__ import annotations

import json
import math

from helpers import one_line_error

HEADER = "name,seed,round,index,lambda,naturalness,adversarialness,robot_return,success,cpu_s,history,point,pareto\n"


def _frontier(d, nat: float, adv: float, return_range=(-10.0, -40.0)):
    from hrirobust.core.artifacts import write_artifact

    with write_artifact(d, "rigid-frontier", 1, config={"robot": None}) as w:
        w.file("points.csv").write_text(HEADER + f"s0-r0-0-abc,0,0,0,0.1,{nat},{adv},-3.0,1.0,0.1,0,0,True\n")
        w.meta.update(robot_id="x", return_range=list(return_range) if return_range else None)
        w.metrics["runs"] = 1
    return d


# AUCs (one point: 0.5 x adversarialness): vanilla 0.20, 0.30, 0.25; robust-gt 0.10, 0.20, 0.18
VANILLA = (0.4, 0.6, 0.5)
ROBUST = (0.2, 0.4, 0.36)


def _replicates(tmp_path, names=("r0", "r1", "r2")):
    for i, r in enumerate(names):
        rng = (-10.0 - i, -40.0)  # each replicate its own pair, so its own range; shared by its methods
        _frontier(tmp_path / r / "frontier-vanilla", 0.5, VANILLA[i], rng)
        _frontier(tmp_path / r / "frontier-robust-gt", 0.5, ROBUST[i], rng)


def test_rows_are_means_over_replicates_and_orderings_are_paired(cli, tmp_path):
    _replicates(tmp_path)
    args = []
    for r in ("r0", "r1", "r2"):
        args += ["--frontier", f"vanilla={tmp_path / r / 'frontier-vanilla'}",
                 "--frontier", f"robust-gt={tmp_path / r / 'frontier-robust-gt'}"]
    code, out, err = cli("rigid-compare", *args, "--out", tmp_path / "t.md", "--format", "json")
    assert code == 0, err
    res = json.loads(out)
    assert res["replicates"] == 3
    assert res["auc_runs_vanilla"] == [0.2, 0.3, 0.25] and res["auc_runs_robust-gt"] == [0.1, 0.2, 0.18]
    assert res["auc_vanilla"] == 0.25 and res["auc_robust-gt"] == 0.16
    assert math.isclose(res["auc_std_vanilla"], round(math.sqrt(0.05 ** 2 * 2 / 3), 3))
    # differences 0.10, 0.10, 0.07: mean 0.09, sd 0.01732, t = 9 on 2 df -> p = 1 - 9 / sqrt(83)
    assert math.isclose(res["p_robust-gt<vanilla"], round(1 - 9 / math.sqrt(83), 4), abs_tol=1e-4)
    assert res["holds_robust-gt<vanilla"] is True
    table = (tmp_path / "t.md").read_text()
    assert "mean ± std over 3 replicates" in table
    assert "| vanilla | 0.250 ± 0.041 | 0.200, 0.300, 0.250 |" in table
    assert "| robust-gt < vanilla | +0.090 ± 0.014 | 3 of 3 | 0.012 |" in table
    assert (tmp_path / "t.png").stat().st_size > 0


def test_a_quoted_glob_adds_replicates_in_natural_order(cli, tmp_path):
    _replicates(tmp_path, names=("r2", "r10", "r1"))  # natural order r1, r2, r10: VANILLA[2], [0], [1]
    code, out, err = cli("rigid-compare", "--frontier", f"vanilla={tmp_path}/r*/frontier-vanilla",
                         "--frontier", f"robust-gt={tmp_path}/r*/frontier-robust-gt",
                         "--out", tmp_path / "t.md", "--format", "json")
    assert code == 0, err
    res = json.loads(out)
    assert res["auc_runs_vanilla"] == [0.25, 0.2, 0.3] and res["auc_runs_robust-gt"] == [0.18, 0.1, 0.2]


def test_one_frontier_each_keeps_the_bootstrap_table(cli, tmp_path):
    _replicates(tmp_path, names=("r0",))
    code, out, err = cli("rigid-compare", "--frontier", f"vanilla={tmp_path}/r0/frontier-vanilla",
                         "--frontier", f"robust-gt={tmp_path}/r0/frontier-robust-gt",
                         "--out", tmp_path / "t.md", "--format", "json")
    assert code == 0, err
    res = json.loads(out)
    assert "replicates" not in res and res["auc_vanilla"] == 0.2 and res["auc_robust-gt"] == 0.1
    assert "bootstrap resamples" in (tmp_path / "t.md").read_text()


def test_unequal_replicates_are_one_line(cli, tmp_path):
    _replicates(tmp_path)
    code, _, err = cli("rigid-compare", "--frontier", f"vanilla={tmp_path}/r*/frontier-vanilla",
                       "--frontier", f"robust-gt={tmp_path}/r0/frontier-robust-gt", "--out", tmp_path / "t.md")
    one_line_error(code, err, "as many replicate frontiers", "vanilla 3", "robust-gt 1")
    assert not (tmp_path / "t.md").exists() and not (tmp_path / "t.png").exists()


def test_a_replicate_whose_methods_differ_in_range_is_one_line(cli, tmp_path):
    _replicates(tmp_path)
    _frontier(tmp_path / "r1" / "frontier-robust-gt", 0.5, 0.4, (-99.0, -40.0))
    code, _, err = cli("rigid-compare", "--frontier", f"vanilla={tmp_path}/r*/frontier-vanilla",
                       "--frontier", f"robust-gt={tmp_path}/r*/frontier-robust-gt", "--out", tmp_path / "t.md")
    one_line_error(code, err, "different return ranges", "replicate 2")
    assert not (tmp_path / "t.md").exists()


def test_a_pattern_that_matches_nothing_is_one_line(cli, tmp_path):
    code, _, err = cli("rigid-compare", "--frontier", f"vanilla={tmp_path}/nothing*/f", "--out", tmp_path / "t.md")
    one_line_error(code, err, "matches nothing")
