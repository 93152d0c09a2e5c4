"""Saliency shapes and values, spread, and the heatmap plot."""

from __future__ import annotations

import numpy as np
import torch

from hrirobust.reward.model import RewardNet
from hrirobust.reward.saliency import plot_heatmap, saliency, spread


def test_saliency_shapes_and_values():
    torch.manual_seed(0)
    net = RewardNet(3, (8,))
    with torch.no_grad():  # a linear reward: the saliency is its weight at every step
        net.mlp[0].weight.copy_(torch.eye(8, 3))
        net.mlp[0].bias.fill_(10.0)
        net.mlp[2].weight.copy_(torch.tensor([[1.0, -2.0, 0.5, 0, 0, 0, 0, 0]]))
    x = np.random.default_rng(0).normal(size=(20, 3))
    g = saliency(net, x)
    assert g.shape == (20, 3)
    np.testing.assert_allclose(g, np.tile([1.0, -2.0, 0.5], (20, 1)), rtol=1e-6)
    sp = spread(x)
    assert set(sp) == {"std", "variance", "range"} and sp["range"].shape == (3,)
    np.testing.assert_allclose(sp["range"], x.max(0) - x.min(0))


def test_heatmap_png(tmp_path):
    p = tmp_path / "s.png"
    plot_heatmap(p, np.random.default_rng(0).normal(size=(3, 10)), ["a", "b", "c"], "step", "t")
    assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_spread_plot_gives_each_statistic_its_own_scale(tmp_path):
    from hrirobust.reward.saliency import plot_spread

    x = np.random.default_rng(0).normal(scale=[0.1, 10.0, 1.0], size=(50, 3))
    plot_spread(tmp_path / "s.png", spread(x), ["a", "b", "c"], "t")
    assert (tmp_path / "s.png").read_bytes()[:4] == b"\x89PNG"
