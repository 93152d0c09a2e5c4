"""A population mixture: every row of one vector env plays with its own partner, redrawn per episode.

`MixtureVecEnv(env, members, weights)` turns a two-agent `TwoAgentVecEnv` into the learner's
single-agent vector env, like `hrirobust.envs.assistive.wrappers.FixedPartnerVecEnv`, but at every
reset and autoreset each row draws a member (a partner policy and that member's hidden env
parameters) with the given weights. The env starts the row's episode with the member's parameters
through its `row_params` hook (`TwoAgentVecEnv._reset_rows` consults it), so the episode *is*
that person from its first observation. This is how PALM trains on humans sampled per episode from
a population's train split (thesis ch. 5, Alg. 3), and how RIGID mixes adversaries into the
original human's episodes (Robust GT) or trains against several humans at once (Gleave et al.).

Partners are stepped batched: policies of one architecture (population members are) are stacked
into `StackedPolicies`, which acts for every row with that row's own weights in one batched
matmul per layer; other partners are grouped by member. `None` is a static partner (zero
actions; with a mixture the servos are not held, a zero action leaves the joints where they are).

The env contract is `FixedPartnerVecEnv`'s (same-step autoreset, `hrirobust.rl.vec`): `info`
describes the step just taken, with `info["partner_index"]` (N,) the member of each row's episode
that step belonged to; after an autoreset `info["reset_params"]["partner_index"]` holds the new
episodes' members (all rows); `reset`'s info holds them too. `partner_index` (attribute) is always
the current episodes' members, and `next_partner_action` the partner actions the next `step` will
send (computed when the observation is returned, so wrappers can record them).
"""

from __future__ import annotations

from collections.abc import Sequence

import gymnasium as gym
import numpy as np
import torch

from hrirobust.envs.assistive.core import TwoAgentVecEnv
from hrirobust.envs.assistive.wrappers import _other, adopt_learner_view
from hrirobust.rl.policies import Policy
from hrirobust.rl.scripted import ScriptedPolicy, StackedScripted


def base_env(env) -> TwoAgentVecEnv:
    """The `TwoAgentVecEnv` under wrappers that keep it as `.env`."""
    e = env
    while not isinstance(e, TwoAgentVecEnv):
        if not hasattr(e, "env"):
            raise TypeError(f"{type(env).__name__} does not wrap a TwoAgentVecEnv")
        e = e.env
    return e


class StackedPolicies:
    """`Policy`s of one architecture acting per row with the row's own member's weights.

    `act(obs, index, ...)` equals `policies[index[i]].act(obs[i:i+1], ...)` row by row, in one
    batched pass: observation statistics, actor weights and log-stds are gathered per row.
    """

    def __init__(self, policies: Sequence[Policy]):
        if not policies:
            raise ValueError("StackedPolicies needs at least one policy")
        spec0 = policies[0].spec()
        for p in policies[1:]:
            if p.spec() != spec0:
                raise ValueError("StackedPolicies needs policies of one architecture (same spec)")
        p0 = policies[0]
        if p0.discrete:
            raise ValueError("StackedPolicies supports Box actions only")
        self.obs_dim, self.act_dim = p0.obs_dim, p0.act_dim
        self.obs_clip, self.normalize_obs = p0.obs_clip, p0.normalize_obs
        self._fn = p0._act_fn
        with torch.no_grad():
            self.mean = np.stack([p.obs_mean.numpy() for p in policies])
            self.std = np.sqrt(np.stack([p.obs_var.numpy() for p in policies]) + 1e-8)
            n_layers = len(p0.layers()[0])
            self.W = [torch.stack([p.layers()[0][i][0] for p in policies]).detach().clone() for i in range(n_layers)]
            self.b = [torch.stack([p.layers()[1][i][0] for p in policies]).detach().clone() for i in range(n_layers)]
            self.std_a = torch.stack([p.log_std.exp() for p in policies]).detach().clone()
        self.low, self.high = p0.act_low.clone(), p0.act_high.clone()

    def __len__(self) -> int:
        return len(self.W[0])

    @torch.no_grad()
    def mean_action(self, obs: np.ndarray, index: np.ndarray) -> torch.Tensor:
        """(N, act_dim) unclipped mean actions of rows `obs` (N, obs_dim) under members `index` (N,)."""
        x = np.asarray(obs, dtype=np.float64).reshape(-1, self.obs_dim)
        if self.normalize_obs:
            x = np.clip((x - self.mean[index]) / self.std[index], -self.obs_clip, self.obs_clip)
        idx = torch.as_tensor(np.asarray(index), dtype=torch.long)
        h = torch.from_numpy(x.astype(np.float32))[:, None, :]
        n = len(self.W)
        for i in range(n):
            h = torch.baddbmm(self.b[i][idx], h, self.W[i][idx])
            if i < n - 1:
                h = self._fn(h)
        return h[:, 0]

    def act(self, obs: np.ndarray, index: np.ndarray, deterministic: bool = True,
            rng: np.random.Generator | None = None) -> np.ndarray:
        """Actions (N, act_dim), clipped to the action bounds (noise from `rng` unless deterministic)."""
        a = self.mean_action(obs, index)
        if not deterministic:
            if rng is None:
                raise ValueError("StackedPolicies.act(deterministic=False) needs an rng")
            noise = torch.from_numpy(rng.standard_normal(a.shape).astype(np.float32))
            a = a + self.std_a[torch.as_tensor(np.asarray(index), dtype=torch.long)] * noise
        return torch.maximum(torch.minimum(a, self.high), self.low).numpy()


class GroupedPartners:
    """Any partners (objects with `act(obs, deterministic, rng)`, or None): rows grouped by member."""

    def __init__(self, partners: Sequence, act_dim: int):
        self.partners, self.act_dim = list(partners), int(act_dim)
        self.obs_dim = next((p.obs_dim for p in self.partners if hasattr(p, "obs_dim")), None)

    def act(self, obs, index, deterministic=True, rng=None) -> np.ndarray:
        out = np.zeros((len(index), self.act_dim), np.float32)
        for m in np.unique(index):  # one call per member present, not per row
            p = self.partners[m]
            if p is not None:
                rows = np.flatnonzero(index == m)
                out[rows] = np.asarray(p.act(obs[rows], deterministic=deterministic, rng=rng)).reshape(len(rows), -1)
        return out


def batched_partners(partners: Sequence, act_dim: int):
    """`StackedPolicies` when every partner is a plain `Policy` of one architecture,
    `StackedScripted` when every one is a `ScriptedPolicy` of one controller, else
    `GroupedPartners`."""
    try:
        if partners and all(type(p) is Policy for p in partners):
            return StackedPolicies(partners)
        if partners and all(isinstance(p, ScriptedPolicy) for p in partners):
            return StackedScripted(partners)
    except ValueError:
        pass
    return GroupedPartners(partners, act_dim)


class MixtureVecEnv(gym.vector.VectorEnv):
    """The learner's view of a two-agent vector env whose partner is redrawn per row and episode.

    Args:
        env: a `TwoAgentVecEnv` (or a wrapper of one that keeps it as `.env` and forwards its
            interface, e.g. `hrirobust.palm.history.HistoryVecEnv`).
        members: [(partner policy or None, {hidden param: value})], the param names those of the
            task's `row_params` hook (alpha_h, k_h / itch_s, itch_theta; human_action_penalty).
        weights: sampling weights of the members (default uniform); normalised here.
        learner: "robot" (default) or "human".
        deterministic: partners act with their mean actions.
        rng: draws the members and the partners' action noise.
        assign: a fixed member per row (N,) instead of draws (evaluation: every episode of row i
            is with member assign[i]).
    """

    metadata = {"autoreset_mode": gym.vector.AutoresetMode.SAME_STEP, "render_modes": ["rgb_array"]}

    def __init__(self, env, members: Sequence[tuple], weights: Sequence[float] | None = None,
                 learner: str = "robot", deterministic: bool = True, rng: np.random.Generator | None = None,
                 assign: Sequence[int] | None = None):
        if not members:
            raise ValueError("MixtureVecEnv needs at least one member")
        self.env = env
        self.base = base_env(env)
        self.learner, self.partner_name = learner, _other(learner)
        self.partners = [m[0] for m in members]
        self.member_params = [dict(m[1]) for m in members]
        names = set(self.member_params[0])
        if any(set(p) != names for p in self.member_params):
            raise ValueError("every member must give the same hidden-parameter names")
        self.param_names = sorted(names)
        self.param_table = {k: np.array([p[k] for p in self.member_params], dtype=np.float64) for k in self.param_names}
        w = np.ones(len(members)) if weights is None else np.asarray(weights, dtype=np.float64)
        if w.shape != (len(members),) or (w < 0).any() or w.sum() <= 0:
            raise ValueError(f"weights must be {len(members)} non-negative numbers with a positive sum")
        self.weights = w / w.sum()
        self.deterministic = deterministic
        self.rng = rng if rng is not None else np.random.default_rng(0)
        adopt_learner_view(self, env, learner)
        self._act = batched_partners(self.partners, self.base.act_dims[self.partner_name])
        self.partner_index = np.zeros(self.num_envs, dtype=np.int64)
        self.assign = None if assign is None else np.asarray(assign, dtype=np.int64)
        if self.assign is not None and (self.assign.shape != (self.num_envs,) or self.assign.min() < 0
                                        or self.assign.max() >= len(members)):
            raise ValueError(f"assign must give one member index in [0, {len(members)}) per row")
        self.next_partner_action: np.ndarray | None = None
        self.base.row_params = self._draw

    @property
    def unwrapped(self):
        return self

    @property
    def num_members(self) -> int:
        return len(self.partners)

    def _draw(self, rows: np.ndarray) -> dict[str, np.ndarray]:
        """The env's `row_params` hook: a member for each of `rows`, and its parameters."""
        if self.assign is not None:
            idx = self.assign[rows]
        else:
            idx = self.rng.choice(len(self.weights), size=len(rows), p=self.weights)
        self.partner_index[rows] = idx
        return {k: v[idx] for k, v in self.param_table.items()}

    def _prepare(self, partner_obs: np.ndarray) -> None:
        self.next_partner_action = np.asarray(
            self._act.act(partner_obs, self.partner_index, deterministic=self.deterministic, rng=self.rng),
            dtype=np.float32)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self.rng = np.random.default_rng([seed, 2])
        obs, info = self.env.reset(seed=seed, options=options)
        info = dict(info)
        info["partner_index"] = self.partner_index.copy()
        self._prepare(obs[self.partner_name])
        return obs[self.learner], info

    def step(self, actions):
        step_index = self.partner_index.copy()
        act = {self.learner: actions, self.partner_name: self.next_partner_action}
        obs, rew, term, trunc, info = self.env.step(act)
        info = dict(info)
        info["partner_index"] = step_index
        if "final_obs" in info:
            info["final_obs"] = info["final_obs"][self.learner]
        if "reset_params" in info:
            info["reset_params"] = {**info["reset_params"], "partner_index": self.partner_index.copy()}
        self._prepare(obs[self.partner_name])
        return obs[self.learner], rew, term, trunc, info

    def render(self):
        return self.base.render_frame(0)

    def render_frame(self, row: int = 0, **kw):
        return self.base.render_frame(row, **kw)

    def close(self, **kwargs):
        self.env.close()


def population_members(members: Sequence[dict], agent: str = "human") -> list[tuple]:
    """[(member's `agent` policy, its hidden parameters + c_p)] of loaded population members
    (`hrirobust.humans.population.load_population` rows), for `MixtureVecEnv`."""
    return [(m[agent], {**m["params"], "human_action_penalty": float(m["c_p"])}) for m in members]
