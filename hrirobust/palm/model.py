"""The PALM robot and its baselines: a `Policy` whose network reads the interaction window.

`PalmPolicy` is a `hrirobust.rl.policies.Policy` (PPO, rollouts and `act()` use it unchanged)
whose observation is a `HistoryVecEnv` window (`WindowLayout`) followed, during training only, by
a *tail* of training signals (`TailLayout`): the row's expert robot action, the human's action of
the current step (the prediction target), the previous step's reward and, for RMA, the human's
given ID. The network never reads the tail except RMA's phase-1 ID encoder; deployments pass
the window alone (`norm_obs` pads the tail with zeros). The actor-critic MLP takes
(current robot observation, features of the window):

* ``palm``   recurrent encoder (GRU) -> (mu, sigma) -> latent z (dim 4); a 3-layer decoder
  predicts the human's next action from z, with KL(q(z | window) || N(0, I)) weighted by c_KL
  (thesis eq. 5.2). The policy reads mu.
* ``mlp`` / ``rnn``  an MLP / a GRU on the window, trained by RL and BC only (no latent).
* ``rma-param`` / ``rma-onehot``  RMA (Kumar et al. 2021): phase 1 encodes the given ID (the
  human's hidden parameters, or a one-hot of the training human) into z; phase 2 trains a GRU
  adaptation module on the window to regress that z on the learner's own (on-policy) data.
* ``lili`` / ``rili``  (Xie et al. 2020; Parekh et al. 2022) a GRU latent trained to predict the
  last transition's next observation and reward (LILI) or its reward (RILI); their encoder does not
  see the current observation, which is LILI's prediction target.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

import numpy as np
import torch
from torch import nn

from hrirobust.core.nets import mlp
from hrirobust.palm.history import WindowLayout
from hrirobust.rl.policies import Policy

METHODS = ("palm", "mlp", "rnn", "rma-param", "rma-onehot", "lili", "rili")
ABLATIONS = ("none", "no-pred", "no-kl", "frozen")
LATENT_METHODS = ("palm", "rma-param", "rma-onehot", "lili", "rili")
PRED_METHODS = ("palm", "lili", "rili")
"""Methods with a prediction decoder (an L_pred)."""
ADAPTABLE = ("palm",)
"""Methods whose L_pred needs no reward: test-time adaptation (thesis Alg. 4) applies."""


@dataclasses.dataclass(frozen=True)
class TailLayout:
    """Training signals appended to the window observation during training."""

    robot_act_dim: int
    human_act_dim: int
    ident_dim: int = 0

    @property
    def dim(self) -> int:
        return self.robot_act_dim + self.human_act_dim + 1 + self.ident_dim

    @property
    def expert(self) -> slice:
        return slice(0, self.robot_act_dim)

    @property
    def human(self) -> slice:
        return slice(self.robot_act_dim, self.robot_act_dim + self.human_act_dim)

    @property
    def reward(self) -> int:
        return self.robot_act_dim + self.human_act_dim

    @property
    def ident(self) -> slice:
        s = self.reward + 1
        return slice(s, s + self.ident_dim)


_GRU = getattr(torch, "gru", None)
"""The op `nn.GRU.forward` calls after its checks (`torch._VF.gru`); acting calls it directly."""


def _mlp(sizes, act=nn.Tanh, last_act=False) -> nn.Sequential:
    """`core.nets.mlp` over layer sizes `[in, *hidden, out]`."""
    return mlp(sizes[0], sizes[1:-1], sizes[-1], act=act, last_act=last_act)


class PalmPolicy(Policy):
    """Actor-critic on (current robot observation, window features); see the module docstring.

    Args:
        method: one of `METHODS`.
        layout: the window's layout (`HistoryVecEnv.layout`).
        ident_dim: RMA's ID size (hidden parameters or one-hot), 0 for the other methods.
        act_space_spec: the robot's action space (`space_spec`).
        hidden, activation, log_std_init: the actor-critic MLP.
        latent_dim: z's size (latent methods).
        enc_hidden: the GRU's hidden size.
        feat_dim: the MLP / RNN baselines' feature size.
        decoder_hidden: width of the 3-layer decoder.
        enc_layers: layers of the recurrent encoder (thesis: six in ch. 5, four in §6.5).
    """

    def __init__(self, method: str, layout: WindowLayout, ident_dim: int, act_space_spec: Mapping,
                 hidden=(100, 100), activation: str = "tanh", log_std_init: float = 0.0, latent_dim: int = 4,
                 enc_hidden: int = 32, feat_dim: int = 16, decoder_hidden: int = 12, obs_clip: float = 10.0,
                 enc_layers: int = 1):
        if method not in METHODS:
            raise ValueError(f"method {method!r} is not one of {', '.join(METHODS)}")
        feat = latent_dim if method in LATENT_METHODS else feat_dim
        d = layout.obs_dim
        super().__init__({"type": "box", "shape": [d + feat], "low": [-1e9] * (d + feat), "high": [1e9] * (d + feat)},
                         act_space_spec, hidden, activation, log_std_init, obs_clip)
        self.method, self.layout = method, layout
        self.tail = TailLayout(layout.robot_act_dim, layout.human_act_dim, int(ident_dim))
        self.latent_dim, self.enc_hidden, self.feat_dim, self.decoder_hidden = latent_dim, enc_hidden, feat_dim, decoder_hidden
        self.enc_layers = int(enc_layers)
        self.net_in = d + feat
        full = layout.dim + self.tail.dim
        self.obs_dim = full
        self.obs_spec = {"type": "box", "shape": [full], "low": [-1e9] * full, "high": [1e9] * full}
        self.obs_mean = torch.zeros(full, dtype=torch.float64)
        self.obs_var = torch.ones(full, dtype=torch.float64)
        e = layout.entry
        if method == "mlp":
            self.enc = _mlp([layout.dim, 64, feat], last_act=True)
        else:
            self.gru = nn.GRU(e, enc_hidden, num_layers=self.enc_layers, batch_first=True)
            self.head = nn.Linear(enc_hidden, feat)
        if method == "palm":
            self.logstd_head = nn.Linear(enc_hidden, feat)
            self.decoder = _mlp([feat, decoder_hidden, decoder_hidden, layout.human_act_dim])
        elif method == "lili":
            self.decoder = _mlp([feat + layout.human_act_dim + layout.robot_act_dim, 64, 64, d + 1])
        elif method == "rili":
            self.decoder = _mlp([feat + layout.human_act_dim + layout.robot_act_dim, 64, 64, 1])
        elif method.startswith("rma"):
            self.id_enc = _mlp([max(int(ident_dim), 1), 32, feat])
        self.register_buffer("phase", torch.tensor(1 if method.startswith("rma") else 2))
        self.frozen_encoder = False
        self._cache: dict = {}

    def __deepcopy__(self, memo):
        import copy

        self._cache.clear()  # it may hold tensors of an autograd graph, which do not deepcopy
        new = copy.copy(self)
        memo[id(self)] = new
        new.__dict__ = copy.deepcopy(self.__dict__, memo)
        return new

    # -- serialisation --
    def spec(self) -> dict[str, Any]:
        out = super().spec()
        out["palm"] = {"method": self.method, "layout": dataclasses.asdict(self.layout), "ident_dim": self.tail.ident_dim,
                       "latent_dim": self.latent_dim, "enc_hidden": self.enc_hidden, "feat_dim": self.feat_dim,
                       "decoder_hidden": self.decoder_hidden, "enc_layers": self.enc_layers, "log_std_init": 0.0}
        return out

    # -- parameter groups --
    def encoder_parameters(self) -> list[nn.Parameter]:
        mods = [getattr(self, n) for n in ("enc", "gru", "head", "logstd_head") if hasattr(self, n)]
        return [q for m in mods for q in m.parameters()]

    def decoder_parameters(self) -> list[nn.Parameter]:
        return list(self.decoder.parameters()) if hasattr(self, "decoder") else []

    def freeze_encoder(self) -> None:
        """Stop training the window encoder (the "frozen" ablation, after pretraining)."""
        for q in self.encoder_parameters():
            q.requires_grad_(False)
        self.frozen_encoder = True

    # -- observations --
    @property
    def obs_dim(self) -> int:
        """The observation size consumers must give: the window once deployed (`deployed`, set
        by `load_model`), the window plus the training tail while training."""
        return self.layout.dim if self.__dict__.get("deployed", False) else self.__dict__["_full_dim"]

    @obs_dim.setter
    def obs_dim(self, value: int) -> None:
        self.__dict__["_full_dim"] = int(value)

    def norm_obs(self, obs) -> torch.Tensor:
        """Raw observations (batch, window [+ tail]) -> normalised float32 (batch, window + tail);
        a window alone (a deployment) gets a zero tail."""
        x = obs.detach().cpu().numpy() if torch.is_tensor(obs) else np.asarray(obs)
        x = x.reshape(-1, x.shape[-1])
        if x.shape[1] == self.layout.dim:
            x = np.concatenate([x, np.zeros((x.shape[0], self.tail.dim))], 1)
        x = x.reshape(-1, self.__dict__["_full_dim"])
        if self.normalize_obs:
            x = self.obs_rms.normalize(x, self.obs_clip)
        return torch.from_numpy(x.astype(np.float32, copy=False))

    def window(self, x: torch.Tensor) -> torch.Tensor:
        """(B, window, entry) of normalised observations (B, obs_dim)."""
        return x[:, :self.layout.dim].reshape(x.shape[0], self.layout.window, self.layout.entry)

    def _cached(self, name: str, x: torch.Tensor, fn):
        """`fn(x)`; in training mode with gradients, reused for the same tensor `x` until a backward
        pass reaches the output (or `clear_cache()`): PPO's loss and the auxiliary loss of one
        minibatch share one forward pass."""
        if not (self.training and torch.is_grad_enabled()):
            return fn(x)
        hit = self._cache.get(name)
        if hit is not None and hit[0] is x and hit[1] == x._version:
            return hit[2]
        out = fn(x)
        if out[0].requires_grad:  # the backward pass that consumes this graph ends the reuse
            out[0].register_hook(self._on_backward)
            self._cache[name] = (x, x._version, out)
        return out

    def _on_backward(self, grad):
        self._cache.clear()
        return grad

    def clear_cache(self) -> None:
        self._cache.clear()

    def encode(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None]:
        """(mu or features (B, feat), log sigma (B, feat) for PALM else None) of normalised obs.

        Reads the window only (RMA in phase 1: the tail's ID)."""
        return self._cached("encode", x, self._encode)

    def _encode(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None]:
        m = self.method
        if m == "mlp":
            return self.enc(x[:, :self.layout.dim]), None
        if m.startswith("rma") and int(self.phase) == 1:
            t0 = self.layout.dim
            ident = x[:, t0 + self.tail.ident.start:t0 + self.tail.ident.stop]
            if ident.shape[1] == 0:
                ident = torch.zeros(x.shape[0], 1)
            return self.id_enc(ident), None
        win = self.window(x)
        if m in ("lili", "rili"):  # their prediction target is the current observation
            win = win.clone()
            win[:, -1, :self.layout.obs_dim] = 0.0
        _, h = self.gru(win)
        h = h[-1]
        mu = self.head(h)
        if m == "rnn":
            mu = torch.tanh(mu)
        return mu, (self.logstd_head(h).clamp(-6.0, 2.0) if m == "palm" else None)

    def id_latent(self, x: torch.Tensor) -> torch.Tensor:
        """RMA: the phase-1 encoding of the tail's ID (the phase-2 regression target)."""
        t0 = self.layout.dim
        ident = x[:, t0 + self.tail.ident.start:t0 + self.tail.ident.stop]
        return self.id_enc(ident if ident.shape[1] else torch.zeros(x.shape[0], 1))

    def net_input(self, x: torch.Tensor) -> torch.Tensor:
        """(current robot observation, window features) of normalised observations `x`: what the
        actor-critic reads. Training with gradients reads `encode` (PPO's and the auxiliary loss
        share its forward pass), acting `_features`."""
        feats = self.encode(x)[0] if self.training and torch.is_grad_enabled() else self._features(x)
        return torch.cat([x[:, self.layout.current], feats], 1)

    def _features(self, x: torch.Tensor) -> torch.Tensor:
        """`encode(x)[0]` without the parts acting does not need (PALM's log sigma, the module
        call's checks): what rollouts and deployments read, for PALM and RNN."""
        m = self.method
        if m not in ("palm", "rnn") or _GRU is None or self.gru.num_layers != 1:
            return self.encode(x)[0]
        g = self.gru
        win = self.window(x)
        h0 = torch.zeros(1, win.shape[0], g.hidden_size)
        h = _GRU(win, h0, [g.weight_ih_l0, g.weight_hh_l0, g.bias_ih_l0, g.bias_hh_l0], True, 1, 0.0, False,
                 False, True)[1][0]
        f = nn.functional.linear(h, self.head.weight, self.head.bias)
        return torch.tanh(f) if m == "rnn" else f

    @torch.no_grad()
    def latent(self, obs: np.ndarray) -> np.ndarray:
        """(B, feat) encodings (mu) of raw observations, for pictures of the latent space."""
        return self.encode(self.norm_obs(obs))[0].numpy()


def palm_policy_from_spec(spec: Mapping[str, Any], state: Mapping[str, torch.Tensor] | None = None,
                          where: str = "palm weights") -> PalmPolicy:
    """A PALM policy built from its manifest spec, with `state` (checked to fit, see `load_state`)."""
    from hrirobust.core.artifacts import load_state

    pm = spec["palm"]
    p = PalmPolicy(pm["method"], WindowLayout(**pm["layout"]), pm["ident_dim"], spec["action_space"],
                   spec["hidden"], spec["activation"], latent_dim=pm["latent_dim"], enc_hidden=pm["enc_hidden"],
                   feat_dim=pm["feat_dim"], decoder_hidden=pm["decoder_hidden"], obs_clip=spec.get("obs_clip", 10.0),
                   enc_layers=pm.get("enc_layers", 1))
    p.normalize_obs = bool(spec.get("normalize_obs", True))
    if state is not None:
        load_state(p, state, where)
    p.eval()
    return p


# ------------------------------------------------------------------ losses


@dataclasses.dataclass(frozen=True)
class LossWeights:
    pred: float = 0.1
    """lambda_pred."""
    ppo: float = 0.1
    """lambda_PPO."""
    bc: float = 1.0
    """lambda_BC."""
    c_kl: float = 0.1
    """KL weight c_KL of eq. 5.2 (PALM)."""


def pred_loss(policy: PalmPolicy, x: torch.Tensor, raw: torch.Tensor, c_kl: float,
              generator: torch.Generator | None = None) -> torch.Tensor:
    """L_pred of a minibatch: normalised obs `x`, raw obs `raw` (both (B, obs_dim)).

    PALM (eq. 5.2): |D(z) - a_H|^2 + c_KL KL(q(z|window) || N(0, I)), z ~ q by reparameterisation,
    a_H the human's action of the current step (from the tail; the encoder never sees it).
    LILI / RILI: the last transition's next observation (normalised, as a change) and reward.
    """
    m = policy.method
    L, T = policy.layout, policy.tail
    t0 = L.dim
    if m == "palm":
        mu, logstd = policy.encode(x)
        eps = torch.randn(mu.shape, generator=generator)
        z = mu + logstd.exp() * eps
        target = raw[:, t0 + T.human.start:t0 + T.human.stop]
        err = (policy.decoder(z) - target).square().sum(-1).mean()
        kl = 0.5 * (mu.square() + (2 * logstd).exp() - 1.0 - 2 * logstd).sum(-1).mean()
        return err + c_kl * kl
    if m in ("lili", "rili"):
        z, _ = policy.encode(x)
        win = policy.window(x)
        raw_win = raw[:, :L.dim].reshape(raw.shape[0], L.window, L.entry)
        if L.window < 2:
            return torch.zeros(())
        valid = raw_win[:, -2, -1]  # the last transition exists
        d, dh, dr = L.obs_dim, L.human_act_dim, L.robot_act_dim
        last_actions = win[:, -2, d:d + dh + dr]
        pred = policy.decoder(torch.cat([z, last_actions], 1))
        r = raw[:, t0 + T.reward:t0 + T.reward + 1]
        if m == "lili":
            target = torch.cat([win[:, -1, :d] - win[:, -2, :d], r], 1)
        else:
            target = r
        err = (pred - target).square().sum(-1)
        return (err * valid).sum() / valid.sum().clamp(min=1.0)
    return torch.zeros(())


def bc_loss(policy: PalmPolicy, x: torch.Tensor, raw: torch.Tensor) -> torch.Tensor:
    """L_BC: |pi(o, z) - a_exp|^2 with the row's expert action from the tail."""
    t0 = policy.layout.dim
    expert = raw[:, t0 + policy.tail.expert.start:t0 + policy.tail.expert.stop]
    return (policy.actor(x) - expert).square().sum(-1).mean()


@dataclasses.dataclass(frozen=True)
class PalmAuxLoss:
    """The `train_ppo` auxiliary loss of Alg. 3 (`palm_aux_loss`); `hrirobust.palm.fast` knows its
    gradient in closed form."""

    weights: LossWeights
    use_bc: bool = True
    generator: torch.Generator | None = dataclasses.field(default=None, compare=False)
    """L_pred's eps come from this generator (None: torch's global one), so that a run's draws
    are its own wherever it trains (alone, or one of a batch, `hrirobust.rl.population`)."""

    def __call__(self, policy: PalmPolicy, mb: dict) -> torch.Tensor:
        weights = self.weights
        x, raw = mb["obs"], mb["raw_obs"]
        total = torch.zeros(())
        if weights.pred and policy.method in PRED_METHODS and not policy.frozen_encoder:
            total = total + weights.pred * pred_loss(policy, x, raw, weights.c_kl, self.generator)
        if self.use_bc and weights.bc:
            total = total + weights.bc * bc_loss(policy, x, raw)
        policy.clear_cache()  # the next forward pass comes after this minibatch's update
        return total / weights.ppo


def palm_aux_loss(weights: LossWeights, use_bc: bool = True, seed: int | None = None) -> PalmAuxLoss:
    """The `train_ppo` auxiliary loss of Alg. 3, (lambda_pred L_pred + lambda_BC L_BC) / lambda_PPO.

    The engine's loss is L_PPO + aux; dividing the other terms by lambda_PPO gives
    lambda_PPO L_PPO + lambda_pred L_pred + lambda_BC L_BC up to the overall factor lambda_PPO,
    which Adam's step does not depend on (the gradient-norm clip then applies to the scaled sum).
    For PALM and RNN robots the engine takes the closed-form step of this loss
    (`hrirobust.palm.fast`, registered with `hrirobust.rl.ppo_fast`), with the same gradients.
    With `seed`, L_pred's noise comes from a generator of its own seeded by it (`palm-train`:
    the run's seed), else from torch's global generator."""
    gen = None if seed is None else torch.Generator().manual_seed(int(seed) + PRED_SEED_OFFSET)
    return PalmAuxLoss(weights, use_bc, gen)


PRED_SEED_OFFSET = 7_919
"""Added to a run's seed for its L_pred generator: a stream apart from PPO's generator of the
same run (seeded by the run's seed itself)."""
