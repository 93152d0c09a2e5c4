"""The paired tests of the experiments' reports (`hrirobust.core.stats`) and PALM's orderings."""

from __future__ import annotations

import numpy as np
import pytest

from hrirobust.core.stats import paired_t_test, t_two_sided_p


@pytest.mark.parametrize("t, df", [(12.706, 1), (4.303, 2), (3.182, 3), (2.776, 4), (2.571, 5), (2.228, 10),
                                   (2.042, 30)])
def test_t_p_values_match_the_tables_two_sided_5_percent_points(t, df):
    assert t_two_sided_p(t, df) == pytest.approx(0.05, abs=2e-4)


def test_t_p_values_at_the_ends_and_the_10_percent_points():
    assert t_two_sided_p(0.0, 4) == pytest.approx(1.0)
    assert t_two_sided_p(2.132, 4) == pytest.approx(0.10, abs=2e-4)
    assert t_two_sided_p(6.314, 1) == pytest.approx(0.10, abs=2e-4)
    assert t_two_sided_p(float("inf"), 3) == 0.0


def test_paired_t_test():
    d = np.array([0.1, 0.2, 0.15, 0.05, 0.12])
    t = d.mean() / (d.std(ddof=1) / np.sqrt(5))
    assert paired_t_test(d) == pytest.approx(t_two_sided_p(t, 4))
    assert paired_t_test(-d) == paired_t_test(d) < 0.01
    assert paired_t_test(np.array([0.1, -0.1, 0.05, -0.05])) > 0.5
    assert np.isnan(paired_t_test(np.array([1.0])))


def _doc(label, seed, split, value):
    return {"label": label, "seed": seed, "split": split, "summary": {"normalised_mean": value, "success": 0.5}}


def test_palm_orderings_pair_models_by_seed_and_report_every_outcome():
    from hrirobust.core.errors import UsageError
    from hrirobust.palm.report import ordering_rows, orderings_markdown

    rng = np.random.default_rng(0)
    docs = []
    for s in range(5):
        base = rng.uniform(0.5, 0.9)  # a seed's shared level: pairing removes it
        docs += [_doc("palm", s, "test", base + 0.05), _doc("palm", s, "train", 0.9),
                 _doc("rnn", s, "test", base), _doc("mlp", s, "test", base + 0.05 + (0.1 if s % 2 else -0.1)),
                 _doc("palm+adapt", s, "test", base + 0.04)]
    rows = {(r["better"], r["worse"]): r for r in ordering_rows(docs)}
    assert set(rows) == {("palm", "rnn"), ("palm", "mlp"), ("palm+adapt", "palm")}
    r = rows[("palm", "rnn")]
    assert r["holds"] and r["positive"] == 5 and r["diff_mean"] == pytest.approx(0.05) and r["p_t"] == 0.0
    assert r["p_sign_flip"] == pytest.approx(2 / 32)  # the exact test's floor with five seeds
    assert not rows[("palm", "mlp")]["holds"] and not rows[("palm+adapt", "palm")]["holds"]
    assert rows[("palm+adapt", "palm")]["diff_mean"] == pytest.approx(-0.01)
    md = orderings_markdown(list(rows.values()))
    assert "| palm > rnn | +0.050 ± 0.000 | 5 of 5 |" in md and md.count("\n") == 5
    with pytest.raises(UsageError, match="two OOD evaluations of rnn with seed 0"):
        ordering_rows(docs + [_doc("rnn", 0, "test", 0.1)])
