"""PALM training (thesis ch. 5, Alg. 3) and its baselines, on the RL engine's PPO.

One vector env holds every training human of the population's train split
(`hrirobust.palm.envs.build_train_env`: the window plus the training tail, the row's member's
co-optimised expert action among it). `train_ppo` then optimises
lambda_PPO L_PPO + lambda_pred L_pred + lambda_BC L_BC through its auxiliary-loss hook (`hrirobust.palm.model.palm_aux_loss`).

Two-phase and pretrained variants: RMA's phase 2 regresses the phase-1 ID encoding from the
window on the learner's on-policy data (`rma_phase2`); the "frozen" ablation first fits PALM's
encoder and decoder to windows of the experts' own episodes and freezes the encoder.

The trained robot is written as the palm-model artifact (`hrirobust.palm.artifact`).
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path
from typing import Literal

import numpy as np
import torch

from hrirobust.core.config import check_positive
from hrirobust.core.errors import UsageError
from hrirobust.core.nets import train_epoch
from hrirobust.palm.artifact import save_model
from hrirobust.palm.envs import PalmTrainVecEnv, build_train_env, learner_env_kwargs, patch_late
from hrirobust.palm.model import (
    ABLATIONS,
    METHODS,
    LossWeights,
    PalmPolicy,
    palm_aux_loss,
    pred_loss,
)
from hrirobust.palm.report import check_label
from hrirobust.rl.ppo import PPOConfig


def _palm_ppo() -> PPOConfig:
    """PPO for PALM runs: 100 x 100 actor-critic as in the thesis, 32 envs."""
    return PPOConfig(total_steps=300_000, num_envs=32, n_steps=80, epochs=10, minibatch_size=640,
                     hidden=(100, 100), checkpoint_every=0, lr=3e-4)


@dataclasses.dataclass(frozen=True)
class PalmConfig:
    population: str = ""
    """Population artifact (`human-cooptimize --out`)."""
    method: Literal["palm", "mlp", "rnn", "rma-param", "rma-onehot", "lili", "rili"] = "palm"
    """Robot encoder: PALM or a baseline of thesis §5.4."""
    ablation: Literal["none", "no-pred", "no-kl", "frozen"] = "none"
    """PALM ablation: no L_pred, c_KL = 0, or an encoder pretrained on expert data and frozen."""
    split: str = "train"
    """Population split(s) the training humans come from: a name, or names joined by commas
    ("train,test": every human, Fig. 5.6's didactic run over alpha_H in [-pi, pi])."""
    window: int = 4
    """History window w."""
    human_signal: Literal["pose", "action"] = "pose"
    """What the window records as the human's action: the change of their pose (thesis §5.3) or the
    action their policy sent (a scripted human's push), the toolkit's first version."""
    latent_dim: int = 4
    """Latent size (PALM, RMA, LILI, RILI)."""
    enc_hidden: int = 32
    """GRU hidden size of the encoders."""
    enc_layers: int = 1
    """GRU layers of the encoders (thesis: six in ch. 5, four with hidden 24 in §6.5; docs/palm.md,
    "The thesis' PALM"). One layer takes PALM's fast PPO step; more take autograd's."""
    lambda_pred: float = 0.1
    """Weight of L_pred."""
    lambda_ppo: float = 0.1
    """Weight of the PPO loss."""
    lambda_bc: float = 1.0
    """Weight of L_BC (towards each member's co-optimised expert)."""
    c_kl: float = 0.1
    """KL weight c_KL (eq. 5.2)."""
    ppo: PPOConfig = dataclasses.field(default_factory=_palm_ppo)
    """PPO settings (`--steps` is `ppo.total_steps`)."""
    phase2_steps: int = 0
    """RMA phase 2: env steps of on-policy regression (0: a third of `ppo.total_steps`)."""
    pretrain_steps: int = 0
    """Frozen ablation: env steps of expert episodes the encoder is fitted on (0: a fifth of
    `ppo.total_steps`)."""
    learner_log_std: Literal["population", "free"] = "population"
    """The learner's action log std: `population` holds it as the population's experts' was held
    in co-optimisation (its `ppo.max_log_std` schedule: the itch populations' -1.5), unless
    `ppo.max_log_std` is set here; `free` leaves it to PPO (before 2026-12-24 the only choice).
    A population that held nothing (the reacher's) leaves it free either way."""
    seed: int = 0
    """Seeds the networks, the member draws and PPO."""
    label: str | None = None
    """The model's name in palm-eval / palm-table rows (default: method[/ablation]), so that two
    settings of one method tabulate apart (docs/configs/palm-thesis.yaml: palm-thesis)."""

    def __post_init__(self):
        check_positive(self, "window", "latent_dim", "enc_hidden", "enc_layers")
        if self.label is not None:
            check_label(self.label, "label")
        check_positive(self, "phase2_steps", "pretrain_steps", allow_zero=True)
        check_positive(self, "lambda_pred", "lambda_bc", "c_kl", allow_zero=True)
        check_positive(self, "lambda_ppo")
        if self.method not in METHODS:
            raise UsageError(f"--method {self.method!r} is not one of {', '.join(METHODS)}")
        if self.ablation not in ABLATIONS:
            raise UsageError(f"--ablation {self.ablation!r} is not one of {', '.join(ABLATIONS)}")
        if self.ablation != "none" and self.method != "palm":
            raise UsageError(f"--ablation {self.ablation} is an ablation of PALM; use it with --method palm")

    def weights(self) -> LossWeights:
        pred = 0.0 if self.ablation == "no-pred" else self.lambda_pred
        c_kl = 0.0 if self.ablation == "no-kl" else self.c_kl
        return LossWeights(pred=pred, ppo=self.lambda_ppo, bc=self.lambda_bc, c_kl=c_kl)


# ------------------------------------------------------------------ training


def _collect(env: PalmTrainVecEnv, steps: int, act, seed: int) -> np.ndarray:
    """(steps, N, obs_dim) raw observations of `env` driven by `act(obs) -> actions`."""
    obs, _ = env.reset(seed=seed)
    out = np.zeros((steps, env.num_envs, obs.shape[1]), np.float32)
    for t in range(steps):
        out[t] = obs
        obs, _, _, _, info = env.step(act(obs))
        patch_late(out[t], info)
    return out


def pretrain_encoder(policy: PalmPolicy, env: PalmTrainVecEnv, steps: int, c_kl: float, seed: int,
                     epochs: int = 20, lr: float = 1e-3) -> list[float]:
    """The frozen ablation's first stage: fit PALM's encoder and decoder (L_pred) to windows of the
    experts' own episodes with their humans, then freeze the encoder. Returns the loss per epoch."""
    T = env.tail
    n = max(1, steps // env.num_envs)
    raw = _collect(env, n, lambda o: o[:, env.layout.dim + T.expert.start:env.layout.dim + T.expert.stop], seed)
    raw = raw.reshape(-1, raw.shape[-1])
    policy.update_obs_stats(raw)
    x_all, r_all = policy.norm_obs(raw), torch.from_numpy(raw)
    params = policy.encoder_parameters() + policy.decoder_parameters()
    opt = torch.optim.Adam(params, lr=lr)
    gen = torch.Generator().manual_seed(seed)
    losses = []
    for _ in range(epochs):
        losses.append(train_epoch(torch.randperm(len(x_all), generator=gen), 512,
                                  lambda i: pred_loss(policy, x_all[i], r_all[i], c_kl, gen), opt))
    policy.freeze_encoder()
    return losses


def rma_phase2(policy: PalmPolicy, env: PalmTrainVecEnv, steps: int, seed: int, n_steps: int = 80,
               epochs: int = 5, lr: float = 1e-3) -> list[float]:
    """RMA phase 2: the adaptation module (GRU on the window) regresses the phase-1 ID encoding on
    the learner's own data: every round rolls out the phase-2 policy (sampled actions), then
    fits the module to those windows. Returns the mean loss per round."""
    policy.phase.fill_(2)
    params = list(policy.gru.parameters()) + list(policy.head.parameters())
    opt = torch.optim.Adam(params, lr=lr)
    rng = np.random.default_rng([seed, 5])
    gen = torch.Generator().manual_seed(seed)
    rounds = max(1, steps // (n_steps * env.num_envs))
    losses = []
    obs, _ = env.reset(seed=seed + 1)
    for _ in range(rounds):
        buf = np.zeros((n_steps, env.num_envs, obs.shape[1]), np.float32)
        for t in range(n_steps):
            buf[t] = obs
            obs, *_ = env.step(policy.act(obs, deterministic=False, rng=rng))
        raw = buf.reshape(-1, buf.shape[-1])
        x = policy.norm_obs(raw)
        with torch.no_grad():
            target = policy.id_latent(x)
        tot = [train_epoch(torch.randperm(len(x), generator=gen), 512,
                           lambda i, x=x, target=target: (policy.encode(x[i])[0] - target[i]).square().sum(-1).mean(),
                           opt)
               for _ in range(epochs)]
        losses.append(float(np.mean(tot)))
    return losses


def make_palm_policy(cfg: PalmConfig, env: PalmTrainVecEnv) -> PalmPolicy:
    from hrirobust.core.rng import torch_seed
    from hrirobust.rl.policies import space_spec

    with torch_seed(cfg.seed):
        p = PalmPolicy(cfg.method, env.layout, env.tail.ident_dim, space_spec(env.single_action_space),
                       cfg.ppo.hidden, cfg.ppo.activation, cfg.ppo.log_std_init, cfg.latent_dim, cfg.enc_hidden,
                       enc_layers=cfg.enc_layers)
    p.normalize_obs = cfg.ppo.norm_obs
    return p


LOG_STD_KEYS = ("max_log_std", "max_log_std_start", "max_log_std_frac")


def with_population_log_std(cfg: PalmConfig) -> PalmConfig:
    """`cfg` with the population's log-std ceiling (`LOG_STD_KEYS` of its co-optimisation's `ppo`)
    in `cfg.ppo`, where `learner_log_std` is "population", `cfg.ppo.max_log_std` is unset and the
    population held one; else `cfg` as it is."""
    from hrirobust.humans.population import held_log_std

    if cfg.learner_log_std != "population" or cfg.ppo.max_log_std is not None:
        return cfg
    held = held_log_std(cfg.population)
    if held is None:
        return cfg
    return dataclasses.replace(cfg, ppo=dataclasses.replace(cfg.ppo, **held))


def _training_humans(cfg: PalmConfig) -> tuple[PalmConfig, list[dict], str, dict]:
    """(cfg with the population's log-std hold, the training members, env id, learner env kwargs)."""
    from hrirobust.humans.population import load_population

    members, meta = load_population(cfg.population)
    cfg = with_population_log_std(cfg)
    wanted = {x.strip() for x in cfg.split.split(",")}
    train = [m for m in members if m["split"] in wanted]
    if not train or not wanted <= {m["split"] for m in members}:
        raise UsageError(f"--population {cfg.population} has no members in split {cfg.split!r}; "
                         f"splits: {', '.join(sorted({m['split'] for m in members}))}")
    env_id = meta["env_id"]
    return cfg, train, env_id, learner_env_kwargs(env_id, meta.get("env_kwargs", {}))


def _robot(cfg: PalmConfig, train: list[dict], env_id: str, env_kwargs: dict):
    """(the learner env of `cfg.seed`, a fresh robot, its auxiliary loss, extra metrics): the
    frozen ablation's encoder pretrained and frozen."""
    from hrirobust.core.device import torch_threads

    env = build_train_env(env_id, env_kwargs, train, cfg.ppo.num_envs, cfg.window, cfg.method, cfg.seed,
                          human_signal=cfg.human_signal)
    policy = make_palm_policy(cfg, env)
    weights = cfg.weights()
    extra: dict = {}
    with torch_threads(cfg.ppo.threads):
        if cfg.ablation == "frozen":
            steps = cfg.pretrain_steps or cfg.ppo.total_steps // 5
            extra["pretrain_loss"] = pretrain_encoder(policy, env, steps, weights.c_kl, cfg.seed)[-1]
    return env, policy, palm_aux_loss(weights, seed=cfg.seed), extra


def _finish(cfg: PalmConfig, res, env, extra: dict, train: list[dict], env_id: str, env_kwargs: dict,
            out: str | Path | None, wall: float, batched_with: int = 1) -> dict:
    """RMA's phase 2, the summary and, with `out`, the palm-model artifact of one trained robot."""
    from hrirobust.core import progress
    from hrirobust.core.device import torch_threads

    policy = res.policies["agent"]
    if cfg.method.startswith("rma"):
        t0 = time.perf_counter()
        task = progress.task("rma phase 2", total=1)
        with torch_threads(cfg.ppo.threads):
            extra["phase2_loss"] = rma_phase2(policy, env, cfg.phase2_steps or cfg.ppo.total_steps // 3,
                                              cfg.seed, cfg.ppo.n_steps)[-1]
        task.close()
        wall += time.perf_counter() - t0
    policy.eval()
    env.close()
    last = res.history[-1] if res.history else {}
    metrics = {"train_steps": res.global_step, "train_wall_s": round(wall, 1),
               "ppo_wall_s": round(res.wall_s, 1), "steps_per_s": round(res.global_step / max(res.wall_s, 1e-9), 1),
               **({"batched_with": batched_with} if batched_with > 1 else {}),
               **{k.replace("rollout/", "train_"): float(v) for k, v in last.items() if k.startswith("rollout/")},
               **{k: float(v) for k, v in extra.items()}}
    summary = {"method": cfg.method, "ablation": cfg.ablation, "seed": cfg.seed, "members": len(train), **metrics}
    if out is not None:
        save_model(out, policy, cfg, env_id, env_kwargs, train, res.history, metrics)
        summary["out"] = str(out)
    summary["policy"] = policy
    return summary


def train_palm(cfg: PalmConfig, out: str | Path | None = None) -> dict:
    """Train a robot with `cfg.method` on the population's `cfg.split` humans (Alg. 3) and, with
    `out`, write the palm-model artifact. Returns a summary (and "policy", the trained policy)."""
    from hrirobust.rl.ppo import train_ppo

    cfg, train, env_id, env_kwargs = _training_humans(cfg)
    t0 = time.perf_counter()
    env, policy, aux, extra = _robot(cfg, train, env_id, env_kwargs)
    res = train_ppo(env, cfg.ppo, seed=cfg.seed, aux_loss=aux, policies={"agent": policy})
    return _finish(cfg, res, env, extra, train, env_id, env_kwargs, out, time.perf_counter() - t0)


def train_palm_seeds(cfg: PalmConfig, seeds: list[int], outs: list[str | Path | None] | None = None,
                     batch_members: int | None = None) -> list[dict]:
    """`train_palm` of `cfg` at each of `seeds` (writing `outs[i]` where given), the robots trained
    together by population-batched PPO (`hrirobust.rl.population`, `batch_members` at a time;
    default all): each robot is the one `train_palm` trains alone at its seed, its env, draws and
    updates its own, for the methods with a stacked step (PALM and its ablations, RNN:
    `hrirobust.palm.fast`); the other methods train one seed after another in this process.
    Returns one summary per seed; `train_wall_s` is its batch's."""
    from hrirobust.rl.population import Member, train_population, why_not_batched

    if len(set(seeds)) != len(seeds):
        raise UsageError(f"seeds {seeds}: give each seed once")
    outs = list(outs) if outs is not None else [None] * len(seeds)
    cfgs = [dataclasses.replace(cfg, seed=int(s)) for s in seeds]
    base, train, env_id, env_kwargs = _training_humans(cfgs[0])
    cfgs = [dataclasses.replace(base, seed=c.seed) for c in cfgs]
    t0 = time.perf_counter()
    robots = [_robot(c, train, env_id, env_kwargs) for c in cfgs]
    members = [Member(env, c.seed, policies={"agent": policy}, aux_loss=aux)
               for c, (env, policy, aux, _) in zip(cfgs, robots)]
    k = min(batch_members or len(members), len(members))
    batched = why_not_batched(members, base.ppo) is None
    results = train_population(members, base.ppo, batch_members=k, name="palm-train")
    wall = time.perf_counter() - t0
    return [_finish(c, res, env, extra, train, env_id, env_kwargs, out, wall if batched else res.wall_s,
                    k if batched else 1)
            for c, res, (env, _, _, extra), out in zip(cfgs, results, robots, outs)]
