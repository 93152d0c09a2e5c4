"""Natural adversarial humans (thesis ch. 6, eq. 6.10).

For a frozen robot policy pi_R and a canonical dataset of the synthetic human pi_H with that
robot, an adversary pi'_H maximises

    -R(pi_R, pi'_H) - lambda * D(pi'_H || pi_H)

with R the robot's task reward (the env reward less the human's own action penalty) and D a
naturalness cost from `hrirobust.rigid.measures` (LS-GAN, KL or MMD). As in GAIL, training
interleaves one PPO iteration of the human (`hrirobust.rl.ppo.train_ppo`, robot frozen as the
fixed partner of a `FixedPartnerVecEnv`; the discriminator runs in its `callback` hook) and
discriminator steps on the states that iteration visited against the canonical ones
(`measure.update(canonical, visited)`; `disc_steps` per iteration, thesis: one). The adversary starts
from the synthetic human's weights (or a shared base adversary, thesis §6.7), so a run is a
fine-tune rather than training from scratch.

After training, the adversary is rolled out with the robot: its naturalness is the fraction of its
states the run's discriminator classes as canonical (thesis §6.4), its adversarialness the robot's
return mapped to [0, 1] over a *return range* (natural, worst): natural = the canonical pair's own
mean episode return (a natural human is ~0 adversarial by construction), worst = the return of the
synthetic human with a robot that does nothing (`reference_range`): adversarialness 1 means the
human took away all the help the robot gives. The adversary's reward term is the robot's return
divided by that range's width (`scale_free`), so lambda means the same on every task and reward
scale. `RETURN_RANGE` keeps the fixed per-env ranges of the earlier form (`scale_free` false).

One concern, over ~450 lines: one adversary run (its settings and presets, return range, GAIL
loop, rollout and artifact); the measures are `measures`, the key features `features`.
"""

from __future__ import annotations

import copy
import dataclasses
import time
from typing import Any

import numpy as np

from hrirobust.core.config import check_positive
from hrirobust.core.config import preset as lookup_preset
from hrirobust.core.errors import UsageError
from hrirobust.core.rng import torch_seed
from hrirobust.core.trajectories import PairTrajectories
from hrirobust.rigid.measures import MeasureConfig
from hrirobust.rl.ppo import PPOConfig

HUMAN_ACTION_TERM = "reward_human_action"
"""The reward term that is the human's own effort (eq. 5.3), not the robot's reward."""

RETURN_RANGE: dict[str, tuple[float, float]] = {
    # The earlier form's fixed (natural, worst) robot returns per episode (`scale_free` false),
    # mapped to adversarialness 0 and 1. Reacher (40 steps): a co-optimised pair
    # loses ~10-25; a human walking away from the target costs the robot ~40-60.
    "hrirobust/AssistiveReacher-v0": (-10.0, -60.0),
    # itch, rigid preset, 100 steps: a scratching pair gains up to ~+200 (the two-point pairs of
    # recipes/rigid.yaml with their vanilla robot: 181 +- 25); an arm kept away from the tool costs
    # the robot ~-150 (the distance term alone)
    "hrirobust/ItchScratching-v0": (200.0, -150.0),
    "hrirobust/Feeding-v0": (100.0, -150.0),
}


PRESETS: dict[str, dict[str, Any]] = {
    # the defaults: 4 discriminator steps per PPO iteration, 100 warm-up steps, the hinge cost and
    # the exploration floor (docs/rigid.md says why each)
    "hrirobust": {},
    # thesis §6.4-6.5: one discriminator step per PPO iteration (GAIL), no warm-up, eq. 6.6's cost
    # D^2/2 on every state, no exploration floor; LS-GAN with instance noise annealed as the
    # measure's defaults. The budget stays ours (160 k steps warm-started; thesis ~0.5 M from scratch).
    "thesis": {"disc_steps": 1, "disc_warmup": 0, "min_log_std": None, "measure": {"cost_form": "eq6.6"}},
}
"""Named adversary settings (`rigid-adversary --preset`, `rigid-frontier --preset`), applied
above the defaults and below `--config` / `--set`."""


def preset(name: str | None) -> dict[str, Any] | None:
    """The settings of preset `name` (None: none)."""
    return lookup_preset(PRESETS, name, "--preset")


def _adversary_ppo() -> PPOConfig:
    """Small, short PPO for one adversary fine-tune (the cost goal: a 54-run curve in about 2
    CPU-core-hours); the network shape comes from the warm start."""
    return PPOConfig(total_steps=160_000, num_envs=16, n_steps=100, epochs=5, minibatch_size=400, lr=3e-4,
                     checkpoint_every=0, anneal_lr=True)


@dataclasses.dataclass(frozen=True)
class AdversaryConfig:
    lam: float = 1.0
    """lambda of eq. 6.10: the weight of the naturalness cost (0: purely adversarial)."""
    method: str = "lsgan"
    """Naturalness measure: lsgan, kl or mmd (`hrirobust.rigid.measures`)."""
    measure: MeasureConfig = dataclasses.field(default_factory=MeasureConfig)
    """The discriminator's settings, the keys `rigid-naturalness` takes (`--set measure.lr=...`,
    `--set measure.cost_form=eq6.6`); its seed is the adversary's `seed`."""
    ppo: PPOConfig = dataclasses.field(default_factory=_adversary_ppo)
    """The adversary's PPO (`--set ppo.total_steps=...`)."""
    disc_steps: int = 4
    """Discriminator steps after every PPO iteration (thesis: one, as GAIL). With the measure's
    noise annealed by 0.98 per step, a run of ~100 iterations needs a few steps per iteration for
    the discriminator to separate anything by the end (one step each leaves the noise at 1.3 std)."""
    min_log_std: float | None = -1.0
    """Exploration floor (None: none). Where the warm start's action log-std is below it, the run
    starts at the floor and anneals linearly back to the warm start's value by its last iteration
    (those dimensions are scheduled, not learned). Co-optimised humans with an action penalty end
    near-deterministic (itch: log-std -2.6, std 0.07): too little exploration for a short run to find
    anything, while an adversary that kept a raised std would be told apart by its jitter alone."""
    disc_warmup: int = 100
    """Discriminator steps on the warm start's own rollouts before the first policy step (lambda > 0)."""
    eval_episodes: int = 32
    """Episodes of the adversary with the robot that score naturalness and adversarialness."""
    deterministic: bool = False
    """Evaluate with mean actions (True) or sampled ones, as PPO trained them (False)."""
    return_range: tuple[float, ...] | None = None
    """(natural, worst) robot returns mapped to adversarialness 0 and 1. Default: `reference_range`
    of `range_from` (else of the canonical data) when `scale_free`, else `RETURN_RANGE` of the env
    (thesis §6.4 normalises -R over [200, 1400], found by acting out motions in VR)."""
    range_from: str | None = None
    """Where the default return range comes from: a `pair-rollout` artifact of the reference pair
    (natural end: its mean robot return) or a `rigid-frontier` artifact (its range). Default: the
    canonical data. Frontiers of several robots compare only under one range: give each the
    reference robot's canonical data (or frontier) here."""
    scale_free: bool = True
    """The adversary's reward is -R / (natural - worst) - lambda * cost, so that lambda has one
    meaning on every task and reward scale (False: -R - lambda * cost with the raw return, the
    earlier form, whose lambda depends on the reward's scale)."""
    seed: int = 0

    def __post_init__(self):
        if not np.isfinite(self.lam) or self.lam < 0:
            raise UsageError(f"--lambda {self.lam} must be a finite number >= 0")
        check_positive(self, "disc_warmup", allow_zero=True)
        check_positive(self, "disc_steps", "eval_episodes")
        r = self.return_range
        if r is not None and (len(r) != 2 or not r[1] < r[0]):
            raise UsageError(f"config key 'return_range' = {list(r)}: give two returns, natural then worst (lower)")


def return_range_for(env_id: str, given=None) -> tuple[float, float]:
    """The earlier form's range: `given`, else the env's fixed `RETURN_RANGE`."""
    if given is not None:
        return float(given[0]), float(given[1])
    if env_id not in RETURN_RANGE:
        raise UsageError(f"no default return range for {env_id}; give --set return_range=NATURAL,WORST")
    return RETURN_RANGE[env_id]


def static_robot_return(canonical: PairTrajectories, human, episodes: int, seed: int = 0,
                        deterministic: bool = False) -> np.ndarray:
    """(episodes,) robot returns of `human` with a robot that does nothing (zero actions), on the
    canonical data's env and kwargs."""
    from hrirobust.rl.pair_rollout import pair_rollout

    trajs = pair_rollout(canonical.env_id, None, human, int(episodes), np.random.default_rng([seed, 5]),
                         env_kwargs=dict(canonical.env_kwargs), deterministic=deterministic,
                         num_envs=min(16, int(episodes)))
    return episode_robot_returns(trajs)


def reference_range(canonical: PairTrajectories, human, seed: int = 0, deterministic: bool = False,
                    what: str = "--canonical") -> tuple[float, float]:
    """The scale-free return range (natural, worst) of a reference pair.

    natural: the mean robot return per episode of `canonical` (the reference pair's own rollout);
    worst: the mean robot return of the synthetic `human` with a robot that does nothing, over as
    many episodes. Both scale with the reward, so adversarialness and the adversary's normalised
    reward do not depend on it. A task where the static robot is not clearly worse (the gap within
    three standard errors, e.g. the reacher's `carry` dynamics, where the human does the task alone)
    has no robustness to measure: a usage error.
    """
    nat = episode_robot_returns(canonical)
    n = max(int(canonical.mask.shape[0]), 2)
    static = static_robot_return(canonical, human, n, seed, deterministic)
    natural, worst = float(nat.mean()), float(static.mean())
    se = float(np.sqrt(nat.var() / max(nat.size, 1) + static.var() / max(static.size, 1)))
    if not natural - worst > max(3 * se, 1e-9 * max(abs(natural), 1.0)):
        raise UsageError(f"{what}: a robot that does nothing earns {worst:.4g} per episode with the human, the "
                         f"reference pair {natural:.4g}: the robot does not matter on this task, so no frontier can "
                         "rank robots; choose a task where it does (e.g. the reacher's dynamics=hold, or itch) or "
                         "give --set return_range=NATURAL,WORST")
    return natural, worst


def resolve_range(cfg: AdversaryConfig, canonical: PairTrajectories, human) -> tuple[float, float]:
    """The (natural, worst) return range of `cfg`: `return_range`, else (`scale_free`) the
    `reference_range` of `range_from` (a pair-rollout or a rigid-frontier artifact) or of the
    canonical data, else the env's fixed `RETURN_RANGE`."""
    if cfg.return_range is not None:
        return float(cfg.return_range[0]), float(cfg.return_range[1])
    if not cfg.scale_free:
        return return_range_for(canonical.env_id)
    ref = canonical
    if cfg.range_from:
        from hrirobust.core.artifacts import load_artifact
        from hrirobust.core.trajectories import load_pair_trajectories

        art = load_artifact(cfg.range_from, what="range_from")
        if art.kind == "rigid-frontier":
            r = art.meta.get("return_range")
            if not (isinstance(r, list) and len(r) == 2 and all(isinstance(v, (int, float)) for v in r)):
                raise UsageError(f"range_from {cfg.range_from}: the frontier records no return range; "
                                 "recompute it, or give its pair-rollout artifact")
            return float(r[0]), float(r[1])
        ref = load_pair_trajectories(cfg.range_from, "range_from")
        if ref.env_id != canonical.env_id or dict(ref.env_kwargs) != dict(canonical.env_kwargs):
            raise UsageError(f"range_from {cfg.range_from}: its env ({ref.env_id}, {dict(ref.env_kwargs)}) is not the "
                             f"canonical data's ({canonical.env_id}, {dict(canonical.env_kwargs)}); give the "
                             "reference pair's rollout of the same task")
    return reference_range(ref, human, cfg.seed, cfg.deterministic,
                           what="range_from" if cfg.range_from else "--canonical")


def robot_rewards(rew: np.ndarray, terms: dict) -> np.ndarray:
    """The robot's task reward of a step: the env reward less the human's own action penalty."""
    h = terms.get(HUMAN_ACTION_TERM)
    return np.asarray(rew, dtype=np.float64) - (0.0 if h is None else np.asarray(h, dtype=np.float64))


class AdversaryVecEnv:
    """The human's env with the robot frozen as its partner, and eq. 6.10's reward.

    Wraps a `FixedPartnerVecEnv(task, learner="human", partner=robot)`; each step's reward is
    -R_robot / scale - lambda * measure.cost(key features of the human's transition) (scale: the
    return range's width, `AdversaryConfig.scale_free`; 1 for the raw form), and the key features
    are kept for the discriminator step (`take_states`). The robot's reward and the cost of each
    step are in `info["robot_reward"]` / `info["cost"]`.
    """

    def __init__(self, inner, measure, env_id: str, lam: float, scale: float = 1.0):
        from hrirobust.rigid.features import key_features_from_obs

        self.inner, self.measure, self.env_id, self.lam = inner, measure, env_id, float(lam)
        self.scale = float(scale)
        self._feat = key_features_from_obs
        self.num_envs = inner.num_envs
        for k in ("single_observation_space", "single_action_space", "observation_space", "action_space",
                  "feature_names", "feature_tags", "reward_terms", "max_episode_steps", "metadata"):
            setattr(self, k, getattr(inner, k))
        self._states: list[np.ndarray] = []
        self._obs = None

    @property
    def unwrapped(self):
        return self

    def reset(self, *, seed=None, options=None):
        obs, info = self.inner.reset(seed=seed, options=options)
        self._obs = np.array(obs, copy=True)
        return obs, info

    def step(self, actions):
        obs, rew, term, trunc, info = self.inner.step(actions)
        done = np.logical_or(term, trunc)
        nxt = obs
        if done.any() and "final_obs" in info:  # an episode's last transition ends in its final obs
            nxt = np.array(obs, copy=True)
            nxt[done] = info["final_obs"][done]
        x = np.asarray(self._feat(self.env_id, self._obs, nxt), dtype=np.float32)
        self._obs = np.array(obs, copy=True)
        self._states.append(x)
        r_robot = robot_rewards(rew, info["reward_terms"])
        cost = np.asarray(self.measure.cost(x), dtype=np.float64) if self.lam > 0 else np.zeros(self.num_envs)
        info = dict(info)
        info["robot_reward"], info["cost"] = r_robot, cost
        return obs, -r_robot / self.scale - self.lam * cost, term, trunc, info

    def take_states(self) -> np.ndarray:
        x = np.concatenate(self._states, 0) if self._states else np.zeros((0, 0), np.float32)
        self._states = []
        return x

    def close(self, **kw):
        self.inner.close()


# ------------------------------------------------------------------ training and scoring


def check_canonical(canonical: PairTrajectories, robot=None, human=None) -> None:
    """Usage errors for a canonical dataset that cannot serve: not a two-agent task, too few
    steps, or policies of other spaces than its env's."""
    from hrirobust.envs.assistive import TWO_AGENT
    from hrirobust.rigid.features import key_feature_names

    if canonical.env_id not in TWO_AGENT:
        raise UsageError(f"--canonical: its env {canonical.env_id!r} is not a two-agent assistive task")
    try:
        key_feature_names(canonical.env_id)
    except (KeyError, ValueError, UsageError) as e:
        raise UsageError(f"--canonical: no naturalness key features for {canonical.env_id} ({e})") from e
    if int(canonical.mask.sum()) < 2:
        raise UsageError("--canonical holds fewer than 2 steps; roll out at least one episode (pair-rollout)")
    for agent, p in (("robot", robot), ("human", human)):
        dims = getattr(p, "obs_dim", None), getattr(p, "act_dim", None)
        want = (getattr(canonical, f"{agent}_obs").shape[2], getattr(canonical, f"{agent}_actions").shape[2])
        if p is not None and dims[0] is not None and dims != want:
            raise UsageError(f"--{agent}: the policy takes {dims[0]} observations and gives {dims[1]} actions, but "
                             f"the canonical env's {agent} has {want[0]} and {want[1]}: give a {agent} of "
                             f"{canonical.env_id} or a canonical of the robot's env")


def new_measure(method: str, canonical: PairTrajectories, seed: int = 0, settings: MeasureConfig | None = None):
    """A fresh measure of `method` on the canonical env's key features, with `settings`."""
    from hrirobust.rigid.features import key_feature_names
    from hrirobust.rigid.measures import METHODS, make_measure

    if method not in METHODS:
        raise UsageError(f"--method {method!r} is not one of {', '.join(METHODS)}")
    cfg = {**dataclasses.asdict(settings or MeasureConfig()), "seed": seed}
    return make_measure(method, len(key_feature_names(canonical.env_id)), **cfg)


def exploration_floor(start, floor: float | None):
    """The `min_log_std` schedule of a warm start (`rl.ppo.LogStdSchedule`), or None: where the
    start's action log std is below `floor`, the run starts at the floor and anneals linearly
    back to the start's own value by its last iteration (those dimensions are scheduled, not
    learned); the others are left to PPO."""
    import torch

    if floor is None or not hasattr(start, "log_std"):
        return None
    orig = start.log_std.detach().clone()
    low = orig < float(floor)
    if not bool(low.any()):
        return None

    def schedule(policies, it: int, n_iter: int) -> None:
        frac = 1.0 - min(it, n_iter - 1) / max(n_iter - 1, 1)
        with torch.no_grad():
            for p in policies.values():
                p.log_std[low] = orig[low] + (float(floor) - orig[low]) * frac

    return schedule


def train_adversary(robot, human, canonical: PairTrajectories, cfg: AdversaryConfig, init=None,
                    measure=None) -> dict[str, Any]:
    """Train one adversary (eq. 6.10) against the frozen `robot` and score it.

    Args:
        robot: the robot policy (anything with `act(obs, deterministic, rng)`), frozen.
        human: the synthetic human `Policy` (the warm start, unless `init` is given).
        canonical: the canonical dataset (its env and env kwargs are the task's).
        cfg: see `AdversaryConfig`.
        init: a base adversary `Policy` to start from instead of `human`.
        measure: a naturalness measure to continue from (default: a fresh one of `cfg.method`).

    Returns:
        {policy, measure, history, metrics}; metrics: lambda, naturalness, canonical_naturalness,
        robot_return, adversarialness, success, cost_mean, train_steps, wall_s, cpu_s.
    """
    from hrirobust.rl.ppo import train_ppo

    run = AdversaryRun(robot, human, canonical, cfg, init, measure)
    with torch_seed(cfg.seed):  # the measure's updates in the callback draw from torch's generator
        res = train_ppo(run.env, cfg.ppo, seed=cfg.seed, policies=run.policies, callback=run.disc_step,
                        log_std_schedule=run.floor)
    return run.finish(res)


def train_adversaries(runs: list[tuple], batch_members: int | None = None) -> list[dict[str, Any]]:
    """`train_adversary(*args)` for each `args` of `runs`, trained together by population-batched
    PPO (`hrirobust.rl.population`; one round of a frontier: the same PPO settings, other lambdas
    and seeds): each adversary is the one `train_adversary` gives it. `wall_s` and `cpu_s` are
    each run's share of its batch's."""
    from hrirobust.rl.population import Member, train_population

    if not runs:
        return []
    t0, c0 = time.perf_counter(), time.process_time()
    prepared = [AdversaryRun(*args) for args in runs]
    ppo = prepared[0].cfg.ppo
    if any(r.cfg.ppo != ppo for r in prepared):
        raise ValueError("train_adversaries: every run must have the same PPO settings")
    members = [Member(r.env, r.cfg.seed, policies=r.policies, callback=r.disc_step, log_std_schedule=r.floor,
                      torch_seed=r.cfg.seed) for r in prepared]
    results = train_population(members, ppo, batch_members=batch_members, name="rigid-adversaries")
    k = len(prepared)
    spent = ((time.perf_counter() - t0) / k, (time.process_time() - c0) / k)
    return [r.finish(res, spent=spent, share=k) for r, res in zip(prepared, results)]


class AdversaryRun:
    """One adversary run's pieces around its PPO (`train_adversary`): the env (task, frozen robot,
    naturalness cost), the warm start, the discriminator step of every iteration, the exploration
    floor; `finish` scores the trained adversary. The discriminator is warmed up on the warm
    start's own rollouts when the run is made (lambda > 0)."""

    def __init__(self, robot, human, canonical: PairTrajectories, cfg: AdversaryConfig, init=None, measure=None):
        from hrirobust.envs.assistive import make_vec
        from hrirobust.envs.assistive.wrappers import FixedPartnerVecEnv
        from hrirobust.rigid.features import key_features

        check_canonical(canonical, robot, human)
        self.robot, self.canonical, self.cfg = robot, canonical, cfg
        env_id = canonical.env_id
        self.t0, self.c0 = time.perf_counter(), time.process_time()
        self.canon_x = np.asarray(key_features(canonical), dtype=np.float32)
        self.measure = measure if measure is not None else new_measure(cfg.method, canonical, cfg.seed, cfg.measure)
        self.measure.fix_scale(self.canon_x)  # without a warm-up, the first iteration asks for costs already
        start = copy.deepcopy(init if init is not None else human)
        self.floor = exploration_floor(start, cfg.min_log_std)
        pcfg = cfg.ppo
        task = make_vec(env_id, pcfg.num_envs, **dict(canonical.env_kwargs))
        # the robot acts as it will when the adversary is scored (sampled by default, as PPO trained it)
        inner = FixedPartnerVecEnv(task.unwrapped if hasattr(task, "unwrapped") else task, "human", robot,
                                   deterministic=cfg.deterministic, rng=np.random.default_rng([cfg.seed, 11]))
        self.range = resolve_range(cfg, canonical, human)
        scale = self.range[0] - self.range[1] if cfg.scale_free else 1.0
        self.env = AdversaryVecEnv(inner, self.measure, env_id, cfg.lam, scale)
        self.gen = np.random.default_rng([cfg.seed, 17])
        self.policies = {"agent": start}
        # warm-up: anneal the discriminator's noise on the warm start's own states first, so that the
        # first policy iterations already meet an informative cost instead of drifting while D is blind
        if cfg.disc_warmup and cfg.lam > 0:
            from hrirobust.rl.pair_rollout import pair_rollout

            warm = pair_rollout(env_id, robot, init if init is not None else human, pcfg.num_envs,
                                np.random.default_rng([cfg.seed, 3]), env_kwargs=dict(canonical.env_kwargs),
                                deterministic=False, num_envs=pcfg.num_envs)
            wx = np.asarray(key_features(warm), dtype=np.float32)
            for _ in range(cfg.disc_warmup):
                self.measure.update(self.canon_x, wx)

    def disc_step(self, it: int, row: dict) -> None:
        """`cfg.disc_steps` discriminator steps on the states the iteration visited (the PPO callback)."""
        visited = self.env.take_states()
        stats = None
        canon_x = self.canon_x
        for _ in range(self.cfg.disc_steps):
            pick = self.gen.choice(len(canon_x), size=min(len(visited), len(canon_x)), replace=False)
            stats = self.measure.update(canon_x[pick], visited)
        if isinstance(stats, dict):
            row.update({f"disc/{k}": float(v) for k, v in stats.items() if isinstance(v, (int, float))})

    def finish(self, res, spent: tuple[float, float] | None = None, share: int = 1) -> dict[str, Any]:
        """Score the trained adversary of PPO result `res`: {policy, measure, history, metrics}.
        `spent`: (wall, CPU) seconds of this run's set-up and training (default: since it was
        made), for a run that trained with `share` - 1 others, its share of theirs."""
        self.env.close()
        adv = res.policies["agent"]
        adv.env_id, adv.agent = self.canonical.env_id, "human"
        if spent is None:
            spent = (time.perf_counter() - self.t0, time.process_time() - self.c0)
        t1, c1 = time.perf_counter(), time.process_time()
        metrics = score_adversary(self.robot, adv, self.canonical, self.measure, self.cfg, return_range=self.range)
        metrics.update(train_steps=res.global_step, wall_s=round(spent[0] + time.perf_counter() - t1, 2),
                       cpu_s=round(spent[1] + time.process_time() - c1, 2))
        if share > 1:
            metrics["batch_members"] = share
        return {"policy": adv, "measure": self.measure, "history": res.history, "metrics": metrics}


def score_adversary(robot, adversary, canonical: PairTrajectories, measure, cfg: AdversaryConfig,
                    episodes: int | None = None, return_range: tuple[float, float] | None = None) -> dict[str, Any]:
    """Roll `adversary` out with `robot` and score naturalness and adversarialness (thesis §6.4)
    over `return_range` (default: `cfg.return_range`, else the env's fixed one)."""
    from hrirobust.rl.pair_rollout import pair_rollout

    n = int(episodes or cfg.eval_episodes)
    trajs = pair_rollout(canonical.env_id, robot, adversary, n, np.random.default_rng([cfg.seed, 1]),
                         env_kwargs=dict(canonical.env_kwargs), deterministic=cfg.deterministic,
                         num_envs=min(16, n))
    return score_trajs(trajs, canonical, measure, cfg, return_range)


def episode_robot_returns(trajs: PairTrajectories) -> np.ndarray:
    return (robot_rewards(trajs.rewards, trajs.reward_terms) * trajs.mask).sum(1)


def score_trajs(trajs: PairTrajectories, canonical: PairTrajectories, measure, cfg: AdversaryConfig,
                return_range: tuple[float, float] | None = None) -> dict[str, Any]:
    """Naturalness (fraction of states classed canonical) and adversarialness of rolled-out episodes
    over `return_range` (default: `cfg.return_range`, else the env's fixed one)."""
    from hrirobust.rigid.features import key_features
    from hrirobust.rigid.frontier_math import adversarialness

    x = np.asarray(key_features(trajs), dtype=np.float32)
    r = episode_robot_returns(trajs)
    natural, worst = return_range if return_range is not None else return_range_for(canonical.env_id, cfg.return_range)
    return {"lambda": cfg.lam, "naturalness": round(float(np.mean(measure.is_canonical(x))), 4),
            "canonical_naturalness": round(float(measure.naturalness(np.asarray(key_features(canonical), np.float32))), 4),
            "robot_return": round(float(r.mean()), 4), "robot_return_std": round(float(r.std()), 4),
            "adversarialness": round(float(adversarialness(r.mean(), natural, worst)), 4),
            "success": round(float(trajs.success.mean()), 4),
            "cost_mean": round(float(np.mean(measure.cost(x))), 4),
            "return_range": [round(float(natural), 6), round(float(worst), 6)]}


def write_adversary(out, res: dict, canonical: PairTrajectories, cfg: AdversaryConfig, meta: dict | None = None,
                    inputs=()) -> None:
    """An adversary as a "policy" artifact (agent "human", so `render --human` and `pair-rollout
    --human` take it) with its run's measure (`measure.npz`) and metrics in the manifest."""
    from hrirobust.core.artifacts import write_artifact
    from hrirobust.rigid.measures import save_measure
    from hrirobust.rl.policies import KIND, SCHEMA

    pol = res["policy"]
    with write_artifact(out, KIND, SCHEMA, config=dataclasses.asdict(cfg), inputs=inputs) as w:
        w.save_tensors(pol.state_dict(), "policy-human.safetensors")
        w.meta.update(env_id=canonical.env_id, agents={"human": pol.spec()}, **pol.spec())
        w.meta["rigid"] = {**(meta or {}), "env_kwargs": dict(canonical.env_kwargs)}
        w.metrics.update(res["metrics"])
        if res.get("history"):
            w.save_csv(list(res["history"]), "train.csv")
        save_measure(w, res["measure"])
