"""The discriminator KL on Gaussians, and its config."""

from __future__ import annotations

import pytest

from hrirobust.core.errors import UsageError
from hrirobust.reward.kl import KLConfig, discriminator_kl

SMALL = KLConfig(hidden=(32, 32), max_epochs=30, patience=4)


def test_kl_of_two_gaussians(rng):
    # N(0, 1) vs N(1, 1): KL = 0.5 each way, symmetric 1.0; tolerance 0.3 for a finite sample
    p = rng.normal(0.0, 1.0, (3000, 1))
    q = rng.normal(1.0, 1.0, (3000, 1))
    res = discriminator_kl(p, q, SMALL)
    assert res["kl"] == pytest.approx(1.0, abs=0.3)
    assert res["kl_pq"] == pytest.approx(0.5, abs=0.2) and res["kl_qp"] == pytest.approx(0.5, abs=0.2)
    same = discriminator_kl(p, rng.normal(0.0, 1.0, (3000, 1)), SMALL)
    assert abs(same["kl"]) < 0.15


def test_kl_is_reproducible_under_its_seed(rng):
    p, q = rng.normal(0.0, 1.0, (400, 2)), rng.normal(0.5, 1.0, (400, 2))
    cfg = KLConfig(hidden=(8,), max_epochs=3)
    assert discriminator_kl(p, q, cfg, seed=3) == discriminator_kl(p, q, cfg, seed=3)


@pytest.mark.parametrize("bad, match", [
    ({"lr": 0.0}, "'lr'"), ({"hidden": (8, 0)}, "'hidden'"), ({"val_fraction": 1.0}, "val_fraction"),
    ({"trajectories": 0}, "'trajectories'"),
])
def test_kl_config_is_checked(bad, match):
    with pytest.raises(UsageError, match=match):
        KLConfig(**bad)
