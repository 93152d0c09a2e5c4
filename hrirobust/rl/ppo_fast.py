"""PPO's minibatch step in closed form, for the plain actor-critic MLP.

`hrirobust.rl.ppo.minibatch_step` is the readable update every policy can take (autograd, then
`clip_grad_norm_` and `Adam.step` on the policy's two `nn.Sequential`s). This module computes
the same update without autograd, on the actor and the critic stacked into one network
(`StackedActorCritic`, whose halves the policy's parameters view): the forward pass is one
batched matmul per layer for both and keeps its activations, the backward pass two batched
matmuls and one fused activation backward per layer; the gradient norm is clipped with foreach kernels and Adam is
stepped through its fused kernel on the optimiser's own state (state dicts and checkpoints are
unchanged). At MLP sizes the per-op overhead of autograd and the optimiser's bookkeeping is most
of an update's cost, which this avoids.

It calls private torch APIs (`torch._fused_adam_`, `torch._foreach_*`,
`torch.ops.aten.tanh_backward` / `threshold_backward`), so `available()` checks they exist and
that torch is in `TORCH_RANGE`; `applies()` adds the conditions on the policy and the config.
`train_ppo` takes this path wherever `applies()` is true; tests check both paths give the same
gradients and parameters.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch

from hrirobust.rl.policies import LOG_2PI, Policy, linears

TORCH_RANGE = ("2.4", "2.14")
"""Torch versions [low, high) the fast path is enabled on: 2.4 has the first CPU kernel of
`_fused_adam_`; 2.13 is the newest checked against the public path. Widen `high` after
`tests/test_rl_ppo.py`'s equivalence tests pass on a newer torch."""


def available() -> bool:
    """Whether this torch has the private kernels the fast path calls, in a checked version."""
    low, high = TORCH_RANGE
    aten = torch.ops.aten
    return (low <= torch.__version__ < high
            and all(hasattr(torch, f) for f in ("_fused_adam_", "_foreach_add_", "_foreach_norm", "_foreach_mul_"))
            and hasattr(aten, "tanh_backward") and hasattr(aten, "threshold_backward"))


_STEPS: dict[tuple[type, type], tuple[Callable[..., bool], Callable[..., Callable[[dict], torch.Tensor]]]] = {}
"""The closed-form steps, keyed by (policy type, auxiliary loss type); see `register`."""


def register(policy_type: type, loss_type: type, applies: Callable[..., bool],
             stepper: Callable[..., Callable[[dict], torch.Tensor]]) -> None:
    """Give policies of exactly `policy_type` trained with an auxiliary loss of exactly `loss_type`
    (`type(None)`: none) a closed-form step: `applies(policy, cfg, aux_loss)` says where it holds,
    `stepper(policy, opt, cfg, aux_loss)` builds it (see `minibatch_stepper`). Exact types: a
    subclass may change the network. A higher layer registers its own (`hrirobust.palm.fast` on
    import of `hrirobust.palm`), so this module never imports it."""
    _STEPS[(policy_type, loss_type)] = (applies, stepper)


def applies(policy: Policy, cfg, aux_loss=None) -> bool:
    """Whether `policy`'s update under `cfg` (a `PPOConfig`) can take a closed-form step:
    `cfg.fast_update`, no value clipping, `available()`, and a step registered for (type of
    `policy`, type of `aux_loss`) whose own condition holds (a plain `Policy` without auxiliary
    loss: a tanh or relu network)."""
    if not (cfg.fast_update and not cfg.clip_vloss and available()):
        return False
    entry = _STEPS.get((type(policy), type(aux_loss)))
    return entry is not None and bool(entry[0](policy, cfg, aux_loss))


def minibatch_stepper(policy: Policy, opt: torch.optim.Optimizer, cfg, aux_loss=None) -> Callable[[dict], torch.Tensor]:
    """A function that takes one minibatch step of L_PPO (+ `aux_loss`) and returns its per-sample
    stats, (5, batch), or (6, batch) or (6,) with the auxiliary loss sixth: gradients in closed
    form, the global norm clipped to `cfg.max_grad_norm`, one Adam step; for a policy where
    `applies`. A registered step is built from this module's pieces (`StackedActorCritic`,
    `ppo_output_grads`, `clip_grads_`, `adam_stepper`); `hrirobust.palm.fast` is one."""
    return _STEPS[(type(policy), type(aux_loss))][1](policy, opt, cfg, aux_loss)


def _plain_applies(policy: Policy, cfg, aux_loss) -> bool:
    return policy.activation in ("tanh", "relu")


def _plain_stepper(policy: Policy, opt: torch.optim.Optimizer, cfg, aux_loss) -> Callable[[dict], torch.Tensor]:
    params = list(policy.parameters())
    adam_step = adam_stepper(opt, params)

    net = StackedActorCritic(policy)

    def step(mb: dict) -> torch.Tensor:
        with torch.no_grad():
            stats = closed_form_grads(policy, mb, cfg, net)
            clip_grads_([q.grad for q in params if q.grad is not None], cfg.max_grad_norm)
        adam_step()
        return stats

    return step


def clip_grads_(grads: list[torch.Tensor], max_norm: float) -> None:
    """`nn.utils.clip_grad_norm_` on a list of gradients, with foreach kernels."""
    norm = torch.linalg.vector_norm(torch.stack(torch._foreach_norm(grads)))
    torch._foreach_mul_(grads, torch.clamp(max_norm / (norm + 1e-6), max=1.0))


def adam_stepper(opt: torch.optim.Optimizer, params: list) -> Callable[[], None]:
    """`opt.step` for a fused single-group torch Adam, minus its per-call Python bookkeeping
    (grouping tensors by device and dtype, state checks): the two kernels Adam's fused path runs
    (step count + 1, `torch._fused_adam_`) on the optimiser's own state. Falls back to `opt.step`
    until the state exists (first step) or when the optimiser is not a plain fused Adam."""
    g = opt.param_groups[0] if len(opt.param_groups) == 1 else None
    fast = (isinstance(opt, torch.optim.Adam) and g is not None and g.get("fused") and not g["amsgrad"]
            and not g["maximize"] and g["weight_decay"] == 0 and hasattr(torch, "_fused_adam_")
            and all(q in opt.state and "exp_avg" in opt.state[q] for q in params))
    if not fast:
        return opt.step
    st = [opt.state[q] for q in params]
    exp_avgs, exp_avg_sqs, steps = [x["exp_avg"] for x in st], [x["exp_avg_sq"] for x in st], [x["step"] for x in st]
    beta1, beta2 = g["betas"]

    def step() -> None:
        grads = [q.grad for q in params]
        with torch.no_grad():
            torch._foreach_add_(steps, 1)
            torch._fused_adam_(params, grads, exp_avgs, exp_avg_sqs, [], steps, amsgrad=False, lr=g["lr"],
                               beta1=beta1, beta2=beta2, weight_decay=0.0, eps=g["eps"], maximize=False,
                               grad_scale=None, found_inf=None)

    return step


class StackedActorCritic:
    """A `Policy`'s actor and critic as one MLP of stacked layers, one batched matmul per layer
    for both (half the ops of two `nn.Sequential`s): per layer (2, out, in) weights `W` and
    (2, 1, out) biases `b`, actor first, and gradient buffers `gW`, `gb` of those shapes.

    Given a list of K policies of one architecture (a population trained together,
    `hrirobust.rl.population`) the layers stack all of them: (2K, out, in) weights, member k's
    actor at 2k and critic at 2k + 1, so each member's slice `W[2k:2k + 2]` is the layout a policy
    of its own has; inputs are then (K, B, in), one row block per member.

    The layers' parameters become views into `W` and `b` (their `.data` is re-pointed; the
    `nn.Parameter`s, and so the optimiser's state, stay) and their `.grad` views into `gW` and
    `gb`, so the step computes in the stacked layout and Adam updates the policy's own parameters.
    The critic's last layer (one output) fills the first row of a layer as wide as the actor's;
    the zero rows beyond give outputs 0 whose gradients land in the padding only. Build one per
    update: a copy of the policy (`copy.deepcopy`) owns parameters of its own again."""

    def __init__(self, p: Policy | list[Policy]):
        pols = p if isinstance(p, list) else [p]
        self.members = len(pols) if isinstance(p, list) else None
        self.tanh = pols[0].activation == "tanh"
        self.W, self.b, self.gW, self.gb = [], [], [], []
        K = len(pols)
        with torch.no_grad():
            for layers in zip(*(zip(linears(q.actor_net), linears(q.critic_net)) for q in pols)):
                a0 = layers[0][0]
                W, b = torch.zeros(2 * K, a0.out_features, a0.in_features), torch.zeros(2 * K, 1, a0.out_features)
                gW, gb = torch.zeros_like(W), torch.zeros_like(b)
                for j, (a, c) in enumerate(layers):
                    k = c.out_features
                    ia, ic = 2 * j, 2 * j + 1
                    W[ia], W[ic, :k], b[ia, 0], b[ic, 0, :k] = a.weight, c.weight, a.bias, c.bias
                    a.weight.data, c.weight.data, a.bias.data, c.bias.data = W[ia], W[ic, :k], b[ia, 0], b[ic, 0, :k]
                    a.weight.grad, c.weight.grad, a.bias.grad, c.bias.grad = gW[ia], gW[ic, :k], gb[ia, 0], gb[ic, 0, :k]
                self.W.append(W)
                self.b.append(b)
                self.gW.append(gW)
                self.gb.append(gb)
        self.Wt = [W.transpose(1, 2) for W in self.W]  # (2K, in, out) views for the forward pass
        # a layer narrower in than out (the input layer) takes its weight gradient as the transpose
        # of h^T d: a product with few output columns and a long inner dimension is slow on CPU
        # BLAS (d^T x of (2, 64, 512) @ (2, 512, 10): 78 us; x^T d and a copy: 23 us)
        self.gWt = [torch.empty(W.shape[0], W.shape[2], W.shape[1]) if W.shape[2] < W.shape[1] else None
                    for W in self.W]

    def forward(self, x: torch.Tensor) -> list[torch.Tensor]:
        """The activations on actor-critic inputs `x` (B, in), or (K, B, in) for K members: a list
        of (2, B, width) or (2K, B, width) tensors, the input first and the outputs (actor output,
        value in column 0) last."""
        n = len(self.W)
        if x.dim() == 3:
            hs = [x.unsqueeze(1).expand(x.shape[0], 2, *x.shape[1:]).reshape(2 * x.shape[0], *x.shape[1:])]
        else:
            hs = [x.unsqueeze(0).expand(2, *x.shape)]
        for i in range(n):
            z = torch.baddbmm(self.b[i], hs[-1], self.Wt[i])
            hs.append((tanh_(z) if self.tanh else torch.relu(z)) if i < n - 1 else z)
        return hs

    def backward(self, hs: list[torch.Tensor], d_out: torch.Tensor, input_grad: bool = False) -> torch.Tensor | None:
        """Backpropagate d loss / d outputs `d_out` (2, B, width) through `forward`'s activations
        `hs` into the parameters' .grad; with `input_grad`, return d loss / d input (B, in), the
        actor's and the critic's summed ((K, B, in) for K members)."""
        W = self.W
        d = d_out
        for i in reversed(range(len(W))):
            if self.gWt[i] is None:
                torch.bmm(d.transpose(1, 2), hs[i], out=self.gW[i])
            else:
                torch.bmm(hs[i].transpose(1, 2), d, out=self.gWt[i])
                self.gW[i].copy_(self.gWt[i].transpose(1, 2))
            torch.sum(d, 1, keepdim=True, out=self.gb[i])
            if i > 0:
                da = torch.bmm(d, W[i])
                # fused activation backward: da * (1 - h^2) for tanh, da * (h > 0) for relu
                d = (torch.ops.aten.tanh_backward(da, hs[i]) if self.tanh
                     else torch.ops.aten.threshold_backward(da, hs[i], 0.0))
        if not input_grad:
            return None
        if self.members is not None:  # K members: (K, B, in), each member's actor's and critic's summed
            return torch.bmm(d, W[0]).view(self.members, 2, *d.shape[1:-1], W[0].shape[2]).sum(1)
        return torch.addmm(d[0] @ W[0][0], d[1], W[0][1])


def tanh_(z: torch.Tensor) -> torch.Tensor:
    """tanh of `z` in place (returned), by numpy's SIMD tanh where `z` is a contiguous float32 CPU
    tensor outside autograd, else `torch.tanh`. Both are within an ulp of the exact tanh, and
    numpy's value of an element does not depend on the array it sits in (so K stacked members get
    what one gets); torch 2.13's CPU kernel is ~12x slower at update sizes (174 vs 14 us on
    (2, 512, 64) here), a third of a minibatch step. Acting keeps torch's kernel (`Policy`'s
    `nn.Tanh`; `rl.population` computes its stacked acting the same way)."""
    if z.dtype == torch.float32 and z.device.type == "cpu" and z.is_contiguous() and not z.requires_grad:
        a = z.numpy()
        np.tanh(a, out=a)
        return z
    return torch.tanh(z)


def closed_form_grads(p: Policy, mb: dict, cfg, net: StackedActorCritic | None = None) -> torch.Tensor:
    """The gradient of `ppo.ppo_loss` without value clipping (clipped surrogate + vf_coef * MSE -
    ent_coef * entropy) of one minibatch, written into the parameters' .grad. Returns the
    per-sample stats (pg_loss, v_loss, entropy, approx_kl, clipfrac), (5, batch), whose means
    are `ppo_loss`'s stats. `net`: the policy's `StackedActorCritic`, where the caller has one.
    Call under `torch.no_grad()`."""
    net = net or StackedActorCritic(p)
    hs = net.forward(mb["obs"])
    d_out, stats = ppo_output_grads(p, hs[-1], mb, cfg)
    net.backward(hs, d_out)
    return stats


def ppo_output_grads(p: Policy, out2: torch.Tensor, mb: dict, cfg) -> tuple[torch.Tensor, torch.Tensor]:
    """(d loss / d outputs (2, B, width): actor output and value, per-sample stats (5, B)) of the
    PPO loss at the outputs `out2` (`StackedActorCritic.forward(...)[-1]`); writes `p.log_std.grad` (Box actions)."""
    if not p.discrete:
        d_out, stats, p.log_std.grad = gaussian_output_grads(p.log_std, out2, mb, cfg)
        return d_out, stats
    adv = mb["adv"]
    B = adv.shape[0]
    out, v = out2[0], out2[1, :, 0]
    logp_all = torch.log_softmax(out, -1)
    probs = logp_all.exp()
    idx = mb["actions"].long().reshape(-1, 1)
    logp = logp_all.gather(-1, idx).squeeze(-1)
    ent = -(probs * logp_all).sum(-1)
    ratio, surr1, surr2, g_logp, stats_of = _surrogate(logp, mb, cfg, B)
    d_out = torch.zeros_like(out2)
    # d logp / d logits = onehot - p; d H / d logits = -p (log p + H)
    g = -g_logp[:, None] * probs
    g.scatter_add_(1, idx, g_logp[:, None])
    g += (cfg.ent_coef / B) * probs * (logp_all + ent[:, None])
    d_out[0] = g
    err = v - mb["returns"]
    d_out[1, :, 0] = (2 * cfg.vf_coef / B) * err
    return d_out, stats_of(err, ent)


def gaussian_output_grads(log_std: torch.Tensor, out2: torch.Tensor, mb: dict, cfg):
    """`ppo_output_grads` of Gaussian policies with action log std `log_std` (act,), at outputs
    `out2` (2, B, width) and minibatch `mb` ((B, ...) tensors); or of K members at once: `log_std`
    (K, act), `out2` (K, 2, B, width), `mb` (K, B, ...). Returns (d loss / d outputs, stats (5, B)
    or (K, 5, B), d loss / d log_std)."""
    adv = mb["adv"]
    B = adv.shape[-1]
    out, v = out2[..., 0, :, :], out2[..., 1, :, 0]
    ls = log_std.unsqueeze(-2)  # (..., 1, act) against (..., B, act)
    inv_std = torch.exp(-ls)
    zq = (mb["actions"] - out) * inv_std
    logp = (-0.5 * zq.square() - ls - 0.5 * LOG_2PI).sum(-1)
    ent = (0.5 + 0.5 * LOG_2PI + ls).sum(-1).expand(*adv.shape)
    ratio, surr1, surr2, g_logp, stats_of = _surrogate(logp, mb, cfg, B)
    d_out = torch.zeros_like(out2)
    d_out[..., 0, :, :] = g_logp[..., None] * zq * inv_std  # d logp / d mean = z / std
    # d logp / d log_std = z^2 - 1; the entropy's is 1
    g_ls = (g_logp[..., None] * (zq.square() - 1)).sum(-2) - cfg.ent_coef
    err = v - mb["returns"]
    d_out[..., 1, :, 0] = (2 * cfg.vf_coef / B) * err
    return d_out, stats_of(err, ent), g_ls


def _surrogate(logp: torch.Tensor, mb: dict, cfg, B: int):
    """The clipped surrogate's pieces at log-probabilities `logp`: (ratio, -adv * ratio, its
    clipped twin, d loss / d logp, a function of (value error, entropy) giving the stats)."""
    adv = mb["adv"]
    log_ratio = logp - mb["logp"]
    ratio = log_ratio.exp()
    surr1, surr2 = -adv * ratio, -adv * ratio.clamp(1 - cfg.clip_coef, 1 + cfg.clip_coef)
    # d loss / d logp: the unclipped branch's gradient, except where the clipped branch is larger
    # (then the ratio lies outside the clip range and the clamp has zero gradient)
    g_logp = torch.where(surr2 > surr1, 0.0, -adv) * ratio / B

    def stats_of(err, ent):
        return torch.stack([torch.maximum(surr1, surr2), err.square(), ent, (ratio - 1) - log_ratio,
                            ((ratio - 1).abs() > cfg.clip_coef).float()], dim=-2)

    return ratio, surr1, surr2, g_logp, stats_of


register(Policy, type(None), _plain_applies, _plain_stepper)
