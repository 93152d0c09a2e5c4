"""PALM's minibatch step in closed form: L_PPO + `palm_aux_loss` without autograd, for one robot
or for K robots of one architecture at once (a population-batched run, `hrirobust.rl.population`).

`train_ppo`'s autograd step (`hrirobust.rl.ppo.minibatch_step`) takes PALM's loss,
L_PPO + (lambda_pred L_pred + lambda_BC L_BC) / lambda_PPO, through one backward pass over the GRU
encoder, the decoder and the actor-critic; at these sizes (640 windows of 4 steps, a GRU of 32,
a decoder of 12) the per-op overhead of autograd is most of its cost. This module computes the
same gradients by hand, as `hrirobust.rl.ppo_fast` does for the plain actor-critic, whose pieces
it reuses. Every tensor has a leading member axis K (1 for a robot trained alone): the K
robots' parameters are stacked into (K, ...) tensors (each robot's parameters and gradients
become views of its slice, as `ppo_fast.StackedActorCritic` does for the actor-critic), every
matmul is one batched matmul over the members, so K robots cost the ops of one. One minibatch:

1. encoder forward, once for the policy input and L_pred: the window's input projection for all
   w steps in one matmul (with the r and z gates' hidden bias folded in), then per step one matmul
   per gate group and the gates (PyTorch's GRU equations, gates r, z, n; the n gate's tanh(a) as
   2 sigmoid(2a) - 1, equal to within 2e-7 and 3.5x cheaper on this CPU), kept for the backward
   pass; mu = head(h), log sigma = clamp(logstd_head(h), -6, 2) (RNN: features tanh(head(h)));
2. actor-critic forward on (current observation, mu) (`ppo_fast.StackedActorCritic` of the K
   policies), PPO's output gradients (`ppo_fast.gaussian_output_grads` over the member axis) plus
   L_BC's on the mean action, backward with the input's gradient: d loss / d mu;
3. L_pred (PALM): z = mu + sigma eps (eps from the loss's generator, `PalmAuxLoss.generator`, or
   torch's global one where it has none, as `pred_loss` draws it; per member its own), the decoder
   forward and backward, the KL's gradients, added to d / d mu and d / d log sigma (through the
   clamp's mask);
4. heads and GRU backward through time; the gradient norm clipped per robot over every parameter
   that has a gradient, one fused Adam step on those (`ppo_fast.clip_grads_` and
   `ppo_fast.adam_stepper` alone; `rl.population`'s per-member clip and fused Adam for K).

A `_Plan` is built once per update (`minibatch_stepper`, `stacked_stepper`): the stacked
parameters and, per minibatch size, the work buffers, so a step slices and allocates little.
Because a batched matmul computes each member's slice as a call of its own would (on CPU), a
robot trained in a batch of K gets the parameters it gets alone (tests/test_palm_batched.py).
Parameters the autograd step leaves without a gradient keep none here (Adam skips them there and
here): the decoder and the log sigma head without L_pred (the "no-pred" ablation, RNN), the
encoder when frozen. `applies` says where this step is taken: methods "palm" and "rnn" with the
loss of `palm_aux_loss`, a tanh or relu actor-critic, Gaussian actions and
`ppo_fast.available()`. The module registers the step with `ppo_fast` (`ppo_fast.register`) and
the K-member step with `rl.population` (`population.register_stacked`), both keyed by
(`PalmPolicy`, `PalmAuxLoss`), when it is imported, which `hrirobust.palm` does: a `PalmPolicy`
exists only after its package is imported, so the engine finds the steps without importing
palm, and `palm.model` never imports this module. tests/test_palm_fast.py checks gradients,
stats and parameters against the autograd step.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import torch

from hrirobust.palm.model import PRED_METHODS, PalmAuxLoss, PalmPolicy
from hrirobust.rl import population, ppo_fast

METHODS = ("palm", "rnn")
"""Methods with a closed-form step (GRU encoders); the others take the autograd step."""


def available() -> bool:
    aten = torch.ops.aten
    return ppo_fast.available() and hasattr(aten, "sigmoid_backward") and hasattr(aten, "tanh_backward")


def applies(policy, cfg, aux_loss) -> bool:
    """Whether `policy` (a `PalmPolicy`) under `cfg` with `aux_loss` can take this step (see the
    module docstring); `ppo_fast.applies` checks `cfg.fast_update` and value clipping first."""
    if type(aux_loss) is not PalmAuxLoss or policy.method not in METHODS or not available() or policy.discrete:
        return False
    if policy.activation not in ("tanh", "relu") or policy.method == "palm" and not _is_tanh_mlp(policy.decoder):
        return False
    gru = policy.gru
    if gru.num_layers != 1 or gru.bidirectional or not gru.bias or not gru.batch_first:
        return False
    enc = {id(q) for q in policy.encoder_parameters()}
    if any(q.requires_grad == policy.frozen_encoder for q in policy.parameters() if id(q) in enc):
        return False  # an encoder partly trained (or frozen without `freeze_encoder`) is not a case this step knows
    return all(q.requires_grad for q in policy.parameters() if id(q) not in enc)


def stacked_applies(policies: Sequence, cfg, aux_losses: Sequence) -> bool:
    """Whether K robots can take one stacked step: each where `applies`, all of one architecture,
    method, frozen state and loss weights."""
    p0, a0 = policies[0], aux_losses[0]
    return all(applies(p, cfg, a) and p.spec() == p0.spec() and p.frozen_encoder == p0.frozen_encoder
               and a.weights == a0.weights and a.use_bc == a0.use_bc for p, a in zip(policies, aux_losses))


def _is_tanh_mlp(seq) -> bool:
    mods = list(seq)
    return (len(mods) % 2 == 1 and all(isinstance(m, torch.nn.Linear) and m.bias is not None for m in mods[::2])
            and all(isinstance(m, torch.nn.Tanh) for m in mods[1::2]))


def _uses_pred(p, aux_loss) -> bool:
    return bool(aux_loss.weights.pred) and p.method in PRED_METHODS and not p.frozen_encoder


def _stack(params: list[torch.nn.Parameter], grad: bool) -> tuple[torch.Tensor, torch.Tensor | None]:
    """K parameters of one shape as one (K, ...) tensor whose slices they become (their `.data`
    re-pointed; the `nn.Parameter`s and the optimisers' state stay), and with `grad` a gradient
    buffer of that shape whose slices are their `.grad`."""
    W = torch.stack([q.detach() for q in params])
    G = torch.zeros_like(W) if grad else None
    for k, q in enumerate(params):
        q.data = W[k]
        if grad:
            q.grad = G[k]
    return W, G


class _Plan:
    """The stacked parameters, coefficients and (per minibatch size) buffers of the closed-form
    step of K PALM / RNN policies of one architecture (K = 1: one robot); `grads(mb)` writes
    their gradients and returns the stats (K, 6, B)."""

    def __init__(self, pols: list, cfg, aux_losses: list, ac: ppo_fast.StackedActorCritic | None = None,
                 log_std: torch.Tensor | None = None, g_log_std: torch.Tensor | None = None):
        p, aux_loss = pols[0], aux_losses[0]
        w = aux_loss.weights
        self.pols, self.cfg, self.K = pols, cfg, len(pols)
        self.gens = [a.generator for a in aux_losses]
        self.use_pred = _uses_pred(p, aux_loss)
        self.use_bc = bool(aux_loss.use_bc and w.bc)
        self.train_enc = not p.frozen_encoder
        self.rnn = p.method == "rnn"
        self.w_pred, self.w_bc, self.w_ppo, self.c_kl = w.pred, w.bc, w.ppo, w.c_kl
        L, T = p.layout, p.tail
        t0 = L.dim
        self.win_dim, self.T, self.E, self.obs_dim = L.dim, L.window, L.entry, L.obs_dim
        self.cur = L.current
        self.expert = slice(t0 + T.expert.start, t0 + T.expert.stop)
        self.human = slice(t0 + T.human.start, t0 + T.human.stop)
        H = self.H = p.gru.hidden_size
        with torch.no_grad():
            # the actor-critic and the action log stds: a population run's own stacks (its acting
            # reads them), else stacked here
            self.ac = ac if ac is not None else ppo_fast.StackedActorCritic(list(pols))
            self.ls, self.g_ls = (log_std, g_log_std) if log_std is not None else _stack([q.log_std for q in pols], True)
            te = self.train_enc
            names = ("weight_ih_l0", "weight_hh_l0", "bias_ih_l0", "bias_hh_l0")
            (self.w_ih, self.g_ih), (self.w_hh, self.g_hh), (self.b_ih, self.g_bih), (self.b_hh, self.g_bhh) = (
                _stack([getattr(q.gru, n) for q in pols], te) for n in names)
            self.head_w, self.g_head_w = _stack([q.head.weight for q in pols], te)
            self.head_b, self.g_head_b = _stack([q.head.bias for q in pols], te)
            if self.use_pred:
                self.ls_w, self.g_ls_w = _stack([q.logstd_head.weight for q in pols], te)
                self.ls_b, self.g_ls_b = _stack([q.logstd_head.bias for q in pols], te)
                self.dec = [(*_stack([list(q.decoder)[i].weight for q in pols], True),
                             *_stack([list(q.decoder)[i].bias for q in pols], True))
                            for i in range(0, len(p.decoder), 2)]  # (W, gW, b, gb) per layer
            else:
                self.dec = []
            self.scale = torch.ones(3 * H, 1)
            self.scale[2 * H:] = 2.0
        # (lambda_pred L_pred + lambda_BC L_BC) / lambda_PPO from the sums of: the decoder's squared
        # errors, mu^2, sigma^2, log sigma (KL = (mu^2 + sigma^2 - 1 - 2 log sigma) / 2, summed over
        # the latent) and L_BC's squared errors; each term a mean over the minibatch (the 1 / B)
        coef = ([w.pred, 0.5 * w.pred * w.c_kl, 0.5 * w.pred * w.c_kl, -w.pred * w.c_kl] if self.use_pred else [])
        coef += [w.bc] if self.use_bc else []
        self.coef = torch.tensor(coef) / w.ppo
        self.const = -0.5 * w.pred * w.c_kl * p.latent_dim / w.ppo if self.use_pred else 0.0
        self.B = None

    def params(self, k: int) -> list[torch.nn.Parameter]:
        """Robot k's parameters that this step gives a gradient, in `parameters()` order; the
        others lose theirs (as after the autograd step's zero_grad: Adam skips them)."""
        p = self.pols[k]
        skip = set()
        if p.frozen_encoder:
            skip |= {id(q) for q in p.encoder_parameters()}
        if not self.use_pred:
            skip |= {id(q) for q in p.decoder_parameters()}
            if hasattr(p, "logstd_head"):
                skip |= {id(q) for q in p.logstd_head.parameters()}
        for q in p.parameters():
            if id(q) in skip:
                q.grad = None
        return [q for q in p.parameters() if id(q) not in skip]

    def _alloc(self, B: int) -> None:
        K, T, H, E = self.K, self.T, self.H, self.E
        self.B = B
        self.coef_b = self.coef / B
        self.xs = torch.empty(K, T, B, E)  # member, step, row
        self.bias = torch.empty(K, 1, 3 * H)
        self.w_ih_s = torch.empty_like(self.w_ih)
        self.gi = torch.empty(K, T, B, 3 * H)
        self.hs = torch.empty(K, T, B, H)
        rzs = torch.empty(T, K, B, 2 * H)
        self.rz, self.r, self.z = list(rzs), [x[..., :H] for x in rzs], [x[..., H:] for x in rzs]
        self.n = list(torch.empty(T, K, B, H))
        self.ghn = list(torch.empty(T, K, B, H))
        self.dg = torch.empty(K, T, B, 3 * H)  # d / d (W_hh h + b_hh)
        self.d_in = torch.empty(K, T, B, H)  # d / d (W_in x + b_in)
        self.drz = torch.empty(K, B, 2 * H)
        self.dr, self.dz = self.drz[..., :H], self.drz[..., H:]
        self.tmp = torch.empty(K, B, H)

    # -- GRU --
    def gru_forward(self, win: torch.Tensor) -> torch.Tensor:
        """The GRU on `win` (K, B, T, E) from h_0 = 0, keeping the gates. The n gate's tanh(a) is
        computed as 2 sigmoid(2 a) - 1 (equal to within 2e-7; torch's CPU tanh costs 3.5 sigmoids
        here), the factor 2 folded into the input projection of that gate and the addcmul."""
        K, T, B, H = self.K, self.T, self.B, self.H
        self.xs.copy_(win.transpose(1, 2))
        torch.mul(self.w_ih, self.scale, out=self.w_ih_s)  # the n gate's rows doubled
        torch.add(self.b_ih[:, None, :2 * H], self.b_hh[:, None, :2 * H], out=self.bias[..., :2 * H])
        torch.mul(self.b_ih[:, None, 2 * H:], 2.0, out=self.bias[..., 2 * H:])
        # (r, z pre-activations, 2 (W_in x + b_in)) of every step
        torch.baddbmm(self.bias, self.xs.view(K, T * B, self.E), self.w_ih_s.transpose(1, 2),
                      out=self.gi.view(K, T * B, 3 * H))
        gi, hs, rz, r, z, n, ghn = self.gi, self.hs, self.rz, self.r, self.z, self.n, self.ghn
        b_n = self.b_hh[:, None, 2 * H:]
        w_rz_t, w_n_t = self.w_hh[:, :2 * H].transpose(1, 2), self.w_hh[:, 2 * H:].transpose(1, 2)
        for t in range(T):
            gi_rz, gi_n = gi[:, t, :, :2 * H], gi[:, t, :, 2 * H:]
            if t == 0:  # h_0 = 0
                torch.sigmoid(gi_rz, out=rz[0])
                torch.addcmul(gi_n, r[0], b_n, value=2.0, out=n[0]).sigmoid_().mul_(2.0).sub_(1.0)
                torch.addcmul(n[0], z[0], n[0], value=-1.0, out=hs[:, 0])  # (1 - z) n
            else:
                h_prev = hs[:, t - 1]
                torch.baddbmm(gi_rz, h_prev, w_rz_t, out=rz[t]).sigmoid_()
                torch.baddbmm(b_n, h_prev, w_n_t, out=ghn[t])
                torch.addcmul(gi_n, r[t], ghn[t], value=2.0, out=n[t]).sigmoid_().mul_(2.0).sub_(1.0)
                torch.lerp(n[t], h_prev, z[t], out=hs[:, t])  # (1 - z) n + z h
        return hs[:, T - 1]

    def gru_backward(self, dh: torch.Tensor) -> None:
        K, T, B, H = self.K, self.T, self.B, self.H
        hs, rz, r, z, n, ghn = self.hs, self.rz, self.r, self.z, self.n, self.ghn
        dg, d_in, dr, dz, tmp = self.dg, self.d_in, self.dr, self.dz, self.tmp
        b_n = self.b_hh[:, None, 2 * H:]
        sig_bw, tanh_bw = torch.ops.aten.sigmoid_backward.grad_input, torch.ops.aten.tanh_backward.grad_input
        for t in reversed(range(T)):
            torch.addcmul(dh, dh, z[t], value=-1.0, out=tmp)  # dn = dh (1 - z)
            tanh_bw(tmp, n[t], grad_input=d_in[:, t])  # through n = tanh(.)
            torch.mul(d_in[:, t], ghn[t] if t else b_n, out=dr)
            if t == 0:
                torch.mul(dh, n[0], out=dz).neg_()  # dz = dh (h_prev - n), h_prev = 0
            else:
                torch.sub(hs[:, t - 1], n[t], out=tmp)
                torch.mul(dh, tmp, out=dz)
            sig_bw(self.drz, rz[t], grad_input=dg[:, t, :, :2 * H])
            torch.mul(d_in[:, t], r[t], out=dg[:, t, :, 2 * H:])
            if t:
                dh = torch.baddbmm(dh * z[t], dg[:, t], self.w_hh)
        dgv, div, xs = dg.view(K, T * B, 3 * H), d_in.view(K, T * B, H), self.xs.view(K, T * B, self.E)
        self.g_ih[:, :2 * H] = torch.bmm(dgv[..., :2 * H].transpose(1, 2), xs)
        self.g_ih[:, 2 * H:] = torch.bmm(div.transpose(1, 2), xs)
        torch.sum(dgv, 1, out=self.g_bhh)
        self.g_bih[:, :2 * H] = self.g_bhh[:, :2 * H]
        self.g_bih[:, 2 * H:] = div.sum(1)
        if T > 1:  # the hidden state each step t >= 1 read
            torch.bmm(dg[:, 1:].reshape(K, (T - 1) * B, 3 * H).transpose(1, 2),
                      hs[:, :T - 1].reshape(K, (T - 1) * B, H), out=self.g_hh)
        else:
            self.g_hh.zero_()

    def _eps(self, shape) -> torch.Tensor:
        """L_pred's eps (K, B, latent): member k's from its loss's generator (torch's global
        generator where it has none), as `pred_loss` draws it for one robot."""
        return torch.stack([torch.randn(shape, generator=g) for g in self.gens])

    # -- the step --
    def grads(self, mb: dict) -> torch.Tensor:
        """The gradients of minibatch `mb` ((K, B, ...) tensors) written into .grad; the stats
        (K, 6, B)."""
        cfg, K = self.cfg, self.K
        x, raw = mb["obs"], mb["raw_obs"]
        B = x.shape[1]
        if B != self.B:
            self._alloc(B)
        win = x[..., :self.win_dim].reshape(K, B, self.T, self.E)
        h = self.gru_forward(win)
        pre = torch.baddbmm(self.head_b[:, None], h, self.head_w.transpose(1, 2))
        feat = pre.tanh() if self.rnn else pre
        hs = self.ac.forward(torch.cat([x[..., self.cur], feat], -1))
        out2 = hs[-1].view(K, 2, B, -1)
        d_out, stats, g_ls = ppo_fast.gaussian_output_grads(self.ls, out2, mb, cfg)
        self.g_ls.copy_(g_ls)
        sums = []  # the auxiliary loss, sums @ self.coef + self.const, from the terms' sums per member
        if self.use_pred:  # eq. 5.2: |D(z) - a_H|^2 + c_KL KL(q || N(0, I)), z = mu + sigma eps
            ls_raw = torch.baddbmm(self.ls_b[:, None], h, self.ls_w.transpose(1, 2))
            ls = ls_raw.clamp(-6.0, 2.0)
            sigma = ls.exp()
            se = sigma * self._eps(pre.shape[1:])
            acts = [torch.add(pre, se)]
            for i, (W, _, b, _) in enumerate(self.dec):
                y = torch.baddbmm(b[:, None], acts[-1], W.transpose(1, 2))
                acts.append(y.tanh_() if i < len(self.dec) - 1 else y)
            err = acts[-1] - raw[..., self.human]
            sig2 = sigma.square()
            sums += [err.square().sum((1, 2)), pre.square().sum((1, 2)), sig2.sum((1, 2)), ls.sum((1, 2))]
            c = self.w_pred / self.w_ppo
            d = err * (2.0 * c / B)  # back through the decoder
            for i in reversed(range(len(self.dec))):
                W, gW, _, gb = self.dec[i]
                torch.bmm(d.transpose(1, 2), acts[i], out=gW)
                torch.sum(d, 1, out=gb)
                d = torch.bmm(d, W)
                if i:
                    d = torch.ops.aten.tanh_backward(d, acts[i])
            d_zs = d
        if self.use_bc:
            diff = out2[:, 0] - raw[..., self.expert]
            sums.append(diff.square().sum((1, 2)))
            d_out[:, 0].add_(diff, alpha=2.0 * self.w_bc / self.w_ppo / B)
        d_in = self.ac.backward(hs, d_out.view(2 * K, B, -1), input_grad=self.train_enc)
        if self.train_enc:
            d_feat = d_in[..., self.obs_dim:]
            if self.use_pred:
                k = c * self.c_kl / B
                d_feat = torch.add(d_feat, d_zs).add_(pre, alpha=k)
                d_ls = torch.addcmul((sig2 - 1.0).mul_(k), d_zs, se).mul_(ls == ls_raw)  # the clamp's mask
                torch.bmm(d_ls.transpose(1, 2), h, out=self.g_ls_w)
                torch.sum(d_ls, 1, out=self.g_ls_b)
            if self.rnn:
                d_feat = torch.ops.aten.tanh_backward(d_feat, feat)
            torch.bmm(d_feat.transpose(1, 2), h, out=self.g_head_w)
            torch.sum(d_feat, 1, out=self.g_head_b)
            dh = torch.bmm(d_feat, self.head_w)
            if self.use_pred:
                dh = torch.baddbmm(dh, d_ls, self.ls_w)
            self.gru_backward(dh)
        aux = (torch.stack(sums, 1) @ self.coef_b + self.const) if sums else torch.zeros(K)
        return torch.cat([stats, aux[:, None, None].expand(K, 1, B)], 1)


def _one(mb: dict) -> dict:
    return {key: v.unsqueeze(0) for key, v in mb.items()}


def closed_form_grads(p, mb: dict, cfg, aux_loss) -> torch.Tensor:
    """The gradient of `ppo.ppo_loss(p, mb, cfg, aux_loss)` (no value clipping) written into .grad,
    for `aux_loss` a `PalmAuxLoss` where `applies`. Returns the stats (6, batch):
    `ppo_fast.closed_form_grads`'s per-sample five and the auxiliary loss. Call under
    `torch.no_grad()`."""
    return _Plan([p], cfg, [aux_loss]).grads(_one(mb))[0]


def minibatch_stepper(p, opt: torch.optim.Optimizer, cfg, aux_loss) -> Callable[[dict], torch.Tensor]:
    """`ppo_fast.minibatch_stepper`'s counterpart for a `PalmPolicy` where `applies`."""
    with torch.no_grad():
        plan = _Plan([p], cfg, [aux_loss])
    params = plan.params(0)
    grads = [q.grad for q in params]
    adam_step = ppo_fast.adam_stepper(opt, params)

    def step(mb: dict) -> torch.Tensor:
        with torch.no_grad():
            stats = plan.grads(_one(mb))[0]
            ppo_fast.clip_grads_(grads, cfg.max_grad_norm)
        adam_step()
        return stats

    return step


def stacked_stepper(pols: list, opts: list, cfg, aux_losses: list, net: ppo_fast.StackedActorCritic,
                    log_std: torch.Tensor, g_log_std: torch.Tensor) -> Callable[[dict], torch.Tensor]:
    """`population.register_stacked`'s step of K robots where `stacked_applies`, on the run's
    stacked actor-critic `net` and log stds `log_std` (K, act) with their gradient `g_log_std`: one
    minibatch ((K, B, ...) tensors) -> stats (K, 6, B), each robot's gradient clipped by its own
    norm and every robot's Adam stepped in one fused call."""
    with torch.no_grad():
        plan = _Plan(list(pols), cfg, list(aux_losses), net, log_std, g_log_std)
    params = [plan.params(k) for k in range(plan.K)]
    clip = population.per_member_clipper(params, cfg.max_grad_norm)
    adam = population.fused_adam(opts, params)

    def step(mb: dict) -> torch.Tensor:
        with torch.no_grad():
            stats = plan.grads(mb)
            clip()
        adam()
        return stats

    return step


ppo_fast.register(PalmPolicy, PalmAuxLoss, applies, minibatch_stepper)
population.register_stacked(PalmPolicy, PalmAuxLoss, stacked_applies, stacked_stepper)
