"""PALM's minibatch step in closed form: L_PPO + `palm_aux_loss` without autograd.

`train_ppo`'s autograd step (`hrirobust.rl.ppo.minibatch_step`) takes PALM's loss,
L_PPO + (lambda_pred L_pred + lambda_BC L_BC) / lambda_PPO, through one backward pass over the GRU
encoder, the decoder and the actor-critic; at these sizes (640 windows of 4 steps, a GRU of 32,
a decoder of 12) the per-op overhead of autograd is most of its cost. This module computes the
same gradients by hand, as `hrirobust.rl.ppo_fast` does for the plain actor-critic, whose pieces
it reuses. One minibatch:

1. encoder forward, once for the policy input and L_pred: the window's input projection for all
   w steps in one matmul (time-major, with the r and z gates' hidden bias folded in), then per
   step one matmul per gate group and the gates (PyTorch's GRU equations, gates r, z, n; the n
   gate's tanh(a) as 2 sigmoid(2a) - 1, equal to within 2e-7 and 3.5x cheaper on this CPU), kept
   for the backward pass; mu = head(h), log sigma = clamp(logstd_head(h), -6, 2) (RNN:
   features tanh(head(h)));
2. actor-critic forward on (current observation, mu) (`ppo_fast.StackedActorCritic`), PPO's output
   gradients (`ppo_fast.ppo_output_grads`) plus L_BC's on the mean action, backward with the
   input's gradient: d loss / d mu;
3. L_pred (PALM): z = mu + sigma eps (eps from torch's global generator, as `pred_loss` draws
   it), the decoder forward and backward, the KL's gradients, added to d / d mu and d / d log
   sigma (through the clamp's mask);
4. heads and GRU backward through time; the gradient norm clipped over every parameter that has
   a gradient, one fused Adam step on those (`ppo_fast.clip_grads_`, `ppo_fast.adam_stepper`).

A `_Plan` is built once per update (`minibatch_stepper`): views of the parameters and, per
minibatch size, the work buffers with their per-step views, so a step slices and allocates
little. Parameters the autograd step leaves without a gradient keep none here (Adam skips them
there and here): the decoder and the log sigma head without L_pred (the "no-pred" ablation, RNN),
the encoder when frozen. `applies` says where this step is taken: methods "palm" and "rnn" with
the loss of `palm_aux_loss`, a tanh or relu actor-critic and `ppo_fast.available()`. The
module registers the step with `ppo_fast` (`ppo_fast.register`, keyed by (`PalmPolicy`,
`PalmAuxLoss`)) when it is imported, which `hrirobust.palm` does: a `PalmPolicy` exists only
after its package is imported, so the engine finds the step without importing palm, and
`palm.model` never imports this module. tests/test_palm_fast.py checks gradients, stats and parameters against the autograd step.
"""

from __future__ import annotations

from collections.abc import Callable

import torch

from hrirobust.palm.model import PRED_METHODS, PalmAuxLoss, PalmPolicy
from hrirobust.rl import ppo_fast

METHODS = ("palm", "rnn")
"""Methods with a closed-form step (GRU encoders); the others take the autograd step."""


def available() -> bool:
    aten = torch.ops.aten
    return ppo_fast.available() and hasattr(aten, "sigmoid_backward") and hasattr(aten, "tanh_backward")


def applies(policy, cfg, aux_loss) -> bool:
    """Whether `policy` (a `PalmPolicy`) under `cfg` with `aux_loss` can take this step (see the
    module docstring); `ppo_fast.applies` checks `cfg.fast_update` and value clipping first."""
    if type(aux_loss) is not PalmAuxLoss or policy.method not in METHODS or not available():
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


def _is_tanh_mlp(seq) -> bool:
    mods = list(seq)
    return (len(mods) % 2 == 1 and all(isinstance(m, torch.nn.Linear) and m.bias is not None for m in mods[::2])
            and all(isinstance(m, torch.nn.Tanh) for m in mods[1::2]))


def _uses_pred(p, aux_loss) -> bool:
    return bool(aux_loss.weights.pred) and p.method in PRED_METHODS and not p.frozen_encoder


class _Plan:
    """Parameter views, coefficients and (per minibatch size) buffers of one PALM / RNN policy's
    closed-form step; `grads(mb)` writes the gradients and returns the stats."""

    def __init__(self, p, cfg, aux_loss):
        w = aux_loss.weights
        self.p, self.cfg = p, cfg
        self.ac = ppo_fast.StackedActorCritic(p)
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
        gru = p.gru
        H = self.H = gru.hidden_size
        with torch.no_grad():  # views that follow the parameters' in-place updates
            self.gru_params = (gru.weight_ih_l0, gru.weight_hh_l0, gru.bias_ih_l0, gru.bias_hh_l0)
            w_ih, w_hh, b_ih, b_hh = self.gru_params
            self.w_ih, self.w_hh = w_ih, w_hh
            self.w_ih_s = torch.empty_like(w_ih)
            self.scale = torch.ones(3 * H, 1)
            self.scale[2 * H:] = 2.0
            self.w_rz_t, self.w_n_t = w_hh[:2 * H].t(), w_hh[2 * H:].t()
            self.b_ih_rz, self.b_ih_n, self.b_hh_rz, self.b_n = b_ih[:2 * H], b_ih[2 * H:], b_hh[:2 * H], b_hh[2 * H:]
            self.head = (p.head.weight, p.head.bias)
            self.head_w_t = p.head.weight.t()
            self.ls = (p.logstd_head.weight, p.logstd_head.bias) if self.use_pred else None
            self.ls_w_t = p.logstd_head.weight.t() if self.use_pred else None
            self.dec = [(m.weight, m.bias, m.weight.t()) for m in list(p.decoder)[::2]] if self.use_pred else []
        # (lambda_pred L_pred + lambda_BC L_BC) / lambda_PPO from the sums of: the decoder's squared
        # errors, mu^2, sigma^2, log sigma (KL = (mu^2 + sigma^2 - 1 - 2 log sigma) / 2, summed over
        # the latent) and L_BC's squared errors; each term a mean over the minibatch (the 1 / B)
        coef = ([w.pred, 0.5 * w.pred * w.c_kl, 0.5 * w.pred * w.c_kl, -w.pred * w.c_kl] if self.use_pred else [])
        coef += [w.bc] if self.use_bc else []
        self.coef = torch.tensor(coef) / w.ppo
        self.const = -0.5 * w.pred * w.c_kl * p.latent_dim / w.ppo if self.use_pred else 0.0
        # gradient buffers of the encoder's and decoder's parameters, written in place every step
        self.own = []
        if self.train_enc:
            self.own += [*self.gru_params, *self.head] + (list(self.ls) if self.use_pred else [])
        self.own += [q for wq, bq, _ in self.dec for q in (wq, bq)]
        self.g = {id(q): torch.zeros_like(q) for q in self.own}
        if self.train_enc:
            self.g_gru = [self.g[id(q)] for q in self.gru_params]
            self.g_ih_rz, self.g_ih_n = self.g_gru[0][:2 * H], self.g_gru[0][2 * H:]
            self.g_bih_rz, self.g_bih_n = self.g_gru[2][:2 * H], self.g_gru[2][2 * H:]
        self.B = None

    def _alloc(self, B: int) -> None:
        T, H, E = self.T, self.H, self.E
        self.B = B
        self.coef_b = self.coef / B
        self.xs = torch.empty(T * B, E)  # time-major inputs
        self.xs_tbe = self.xs.view(T, B, E)
        self.bias = torch.empty(3 * H)
        self.gi = torch.empty(T * B, 3 * H)
        gi = self.gi.view(T, B, 3 * H)
        self.gi_rz, self.gi_n = [gi[t, :, :2 * H] for t in range(T)], [gi[t, :, 2 * H:] for t in range(T)]
        self.hs_all = torch.empty(T, B, H)
        self.hs = list(self.hs_all)
        rzs = torch.empty(T, B, 2 * H)
        self.rz, self.r, self.z = list(rzs), [x[:, :H] for x in rzs], [x[:, H:] for x in rzs]
        self.n = list(torch.empty(T, B, H))
        self.ghn = list(torch.empty(T, B, H))
        self.dg_all = torch.empty(T, B, 3 * H)  # d / d (W_hh h + b_hh)
        self.dg = list(self.dg_all)
        self.dg_rz = [x[:, :2 * H] for x in self.dg_all]
        self.dg_n = [x[:, 2 * H:] for x in self.dg_all]
        self.d_in_all = torch.empty(T, B, H)  # d / d (W_in x + b_in)
        self.d_in = list(self.d_in_all)
        self.drz = torch.empty(B, 2 * H)
        self.dr, self.dz = self.drz[:, :H], self.drz[:, H:]
        self.tmp = torch.empty(B, H)

    # -- GRU --
    def gru_forward(self, win: torch.Tensor) -> torch.Tensor:
        """The GRU on `win` (B, T, E) from h_0 = 0, keeping the gates. The n gate's tanh(a) is
        computed as 2 sigmoid(2 a) - 1 (equal to within 2e-7; torch's CPU tanh costs 3.5 sigmoids
        here), the factor 2 folded into the input projection of that gate and the addcmul."""
        T, H = self.T, self.H
        self.xs_tbe.copy_(win.transpose(0, 1))
        torch.mul(self.w_ih, self.scale, out=self.w_ih_s)  # the n gate's rows doubled
        torch.add(self.b_ih_rz, self.b_hh_rz, out=self.bias[:2 * H])
        torch.mul(self.b_ih_n, 2.0, out=self.bias[2 * H:])
        torch.addmm(self.bias, self.xs, self.w_ih_s.t(), out=self.gi)  # (r, z pre-activations, 2 (W_in x + b_in))
        hs, rz, r, z, n, ghn = self.hs, self.rz, self.r, self.z, self.n, self.ghn
        for t in range(T):
            if t == 0:  # h_0 = 0
                torch.sigmoid(self.gi_rz[0], out=rz[0])
                torch.addcmul(self.gi_n[0], r[0], self.b_n, value=2.0, out=n[0]).sigmoid_().mul_(2.0).sub_(1.0)
                torch.addcmul(n[0], z[0], n[0], value=-1.0, out=hs[0])  # (1 - z) n
            else:
                torch.addmm(self.gi_rz[t], hs[t - 1], self.w_rz_t, out=rz[t]).sigmoid_()
                torch.addmm(self.b_n, hs[t - 1], self.w_n_t, out=ghn[t])
                torch.addcmul(self.gi_n[t], r[t], ghn[t], value=2.0, out=n[t]).sigmoid_().mul_(2.0).sub_(1.0)
                torch.lerp(n[t], hs[t - 1], z[t], out=hs[t])  # (1 - z) n + z h
        return hs[T - 1]

    def gru_backward(self, dh: torch.Tensor) -> None:
        T, B, H = self.T, self.B, self.H
        hs, rz, r, z, n, ghn = self.hs, self.rz, self.r, self.z, self.n, self.ghn
        dg, dg_rz, dg_n, d_in, dr, dz, tmp = self.dg, self.dg_rz, self.dg_n, self.d_in, self.dr, self.dz, self.tmp
        sig_bw, tanh_bw = torch.ops.aten.sigmoid_backward.grad_input, torch.ops.aten.tanh_backward.grad_input
        for t in reversed(range(T)):
            torch.addcmul(dh, dh, z[t], value=-1.0, out=tmp)  # dn = dh (1 - z)
            tanh_bw(tmp, n[t], grad_input=d_in[t])  # through n = tanh(.)
            torch.mul(d_in[t], ghn[t] if t else self.b_n, out=dr)
            if t == 0:
                torch.mul(dh, n[0], out=dz).neg_()  # dz = dh (h_prev - n), h_prev = 0
            else:
                torch.sub(hs[t - 1], n[t], out=tmp)
                torch.mul(dh, tmp, out=dz)
            sig_bw(self.drz, rz[t], grad_input=dg_rz[t])
            torch.mul(d_in[t], r[t], out=dg_n[t])
            if t:
                dh = torch.addmm(dh * z[t], dg[t], self.w_hh)
        g_ih, g_hh, g_bih, g_bhh = self.g_gru
        dgv, div = self.dg_all.view(T * B, 3 * H), self.d_in_all.view(T * B, H)
        torch.mm(dgv[:, :2 * H].t(), self.xs, out=self.g_ih_rz)
        torch.mm(div.t(), self.xs, out=self.g_ih_n)
        torch.sum(dgv, 0, out=g_bhh)
        self.g_bih_rz.copy_(g_bhh[:2 * H])
        torch.sum(div, 0, out=self.g_bih_n)
        if T > 1:  # the hidden state each step t >= 1 read
            torch.mm(dgv[B:].t(), self.hs_all[:T - 1].view((T - 1) * B, H), out=g_hh)
        else:
            g_hh.zero_()

    # -- the step --
    def grads(self, mb: dict) -> torch.Tensor:
        p, cfg, g = self.p, self.cfg, self.g
        x, raw = mb["obs"], mb["raw_obs"]
        for q in self.own:  # the encoder's and decoder's .grad are the plan's buffers (set once)
            if q.grad is not g[id(q)]:
                q.grad = g[id(q)]
        B = x.shape[0]
        if B != self.B:
            self._alloc(B)
        win = x[:, :self.win_dim].view(B, self.T, self.E)
        h = self.gru_forward(win)
        w_head, b_head = self.head
        pre = torch.addmm(b_head, h, self.head_w_t)
        feat = pre.tanh() if self.rnn else pre
        hs = self.ac.forward(torch.cat([x[:, self.cur], feat], 1))
        d_out, stats = ppo_fast.ppo_output_grads(p, hs[-1], mb, cfg)
        sums = []  # the auxiliary loss, sum(sums * self.coef) + self.const, from the terms' sums
        if self.use_pred:  # eq. 5.2: |D(z) - a_H|^2 + c_KL KL(q || N(0, I)), z = mu + sigma eps
            w_ls, b_ls = self.ls
            ls_raw = torch.addmm(b_ls, h, self.ls_w_t)
            ls = ls_raw.clamp(-6.0, 2.0)
            sigma = ls.exp()
            se = sigma * torch.randn(pre.shape)
            acts = [torch.add(pre, se)]
            for i, (_, b, wt) in enumerate(self.dec):
                y = torch.addmm(b, acts[-1], wt)
                acts.append(y.tanh_() if i < len(self.dec) - 1 else y)
            err = acts[-1] - raw[:, self.human]
            sig2 = sigma.square()
            sums += [err.square().sum(), pre.square().sum(), sig2.sum(), ls.sum()]
            c = self.w_pred / self.w_ppo
            d = err * (2.0 * c / B)  # back through the decoder
            for i in reversed(range(len(self.dec))):
                wq, bq, _ = self.dec[i]
                torch.mm(d.t(), acts[i], out=g[id(wq)])
                torch.sum(d, 0, out=g[id(bq)])
                d = d @ wq
                if i:
                    d = torch.ops.aten.tanh_backward(d, acts[i])
            d_zs = d
        if self.use_bc:
            diff = hs[-1][0] - raw[:, self.expert]
            sums.append(diff.square().sum())
            d_out[0].add_(diff, alpha=2.0 * self.w_bc / self.w_ppo / B)
        d_in = self.ac.backward(hs, d_out, input_grad=self.train_enc)
        if self.train_enc:
            d_feat = d_in[:, self.obs_dim:]
            if self.use_pred:
                k = c * self.c_kl / B
                d_feat = torch.add(d_feat, d_zs).add_(pre, alpha=k)
                d_ls = torch.addcmul((sig2 - 1.0).mul_(k), d_zs, se).mul_(ls == ls_raw)  # the clamp's mask
                torch.mm(d_ls.t(), h, out=g[id(w_ls)])
                torch.sum(d_ls, 0, out=g[id(b_ls)])
            if self.rnn:
                d_feat = torch.ops.aten.tanh_backward(d_feat, feat)
            torch.mm(d_feat.t(), h, out=g[id(w_head)])
            torch.sum(d_feat, 0, out=g[id(b_head)])
            dh = d_feat @ w_head
            if self.use_pred:
                dh = torch.addmm(dh, d_ls, w_ls)
            self.gru_backward(dh)
        aux = torch.dot(torch.stack(sums), self.coef_b) + self.const if sums else torch.zeros(())
        return torch.cat([stats, aux.expand(1, B)])


def closed_form_grads(p, mb: dict, cfg, aux_loss) -> torch.Tensor:
    """The gradient of `ppo.ppo_loss(p, mb, cfg, aux_loss)` (no value clipping) written into .grad,
    for `aux_loss` a `PalmAuxLoss` where `applies`. Returns the stats (6, batch):
    `ppo_fast.closed_form_grads`'s per-sample five and the auxiliary loss. Call under
    `torch.no_grad()`."""
    return _Plan(p, cfg, aux_loss).grads(mb)


def minibatch_stepper(p, opt: torch.optim.Optimizer, cfg, aux_loss) -> Callable[[dict], torch.Tensor]:
    """`ppo_fast.minibatch_stepper`'s counterpart for a `PalmPolicy` where `applies`."""
    plan = _Plan(p, cfg, aux_loss)
    skip = set()
    if p.frozen_encoder:
        skip |= {id(q) for q in p.encoder_parameters()}
    if not plan.use_pred:
        skip |= {id(q) for q in p.decoder_parameters()}
        if hasattr(p, "logstd_head"):
            skip |= {id(q) for q in p.logstd_head.parameters()}
    params = [q for q in p.parameters() if id(q) not in skip]
    for q in p.parameters():
        if id(q) in skip:
            q.grad = None  # as after the autograd step's zero_grad: Adam skips them
    adam_step = ppo_fast.adam_stepper(opt, params)

    def step(mb: dict) -> torch.Tensor:
        with torch.no_grad():
            stats = plan.grads(mb)
            ppo_fast.clip_grads_([q.grad for q in params], cfg.max_grad_norm)
        adam_step()
        return stats

    return step


ppo_fast.register(PalmPolicy, PalmAuxLoss, applies, minibatch_stepper)
