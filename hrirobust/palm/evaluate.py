"""Test-time adaptation (thesis Alg. 4) and evaluation of PALM robots and their baselines.

Adaptation: roll the robot out with the new human for `episodes` episodes, hold out a fifth of
them, take 1..`steps` Adam steps (lr 1e-4) on L_pred (eq. 5.2) of the rest, and keep the step
whose held-out L_pred is lowest. Only the encoder and the decoder change; the policy network,
the observation statistics and everything else are as trained. Only methods whose prediction
target is observable without rewards (PALM and its ablations) adapt: LILI and RILI predict rewards,
which a new user does not give, and the other baselines have no L_pred.

Normalised reward, per test human and used everywhere in hrirobust's PALM results:

    (R - R_random) / (R_expert - R_random)

with R the robot's mean episode return with that human, R_expert the return of the human's own
co-optimised expert robot (which saw what it saw in co-optimisation, e.g. the itch) and R_random
that of a robot acting uniformly at random, all three on the same episodes (same seeds: same
start states, same human). 1 is the expert, 0 is random; a robot can exceed 1 or fall below 0.
Success (the task's own, at the episode's last step) is reported beside it.
"""

from __future__ import annotations

import copy
import dataclasses
import time
from pathlib import Path

import numpy as np
import torch

from hrirobust.core.config import check_positive
from hrirobust.core.device import torch_threads
from hrirobust.core.errors import UsageError
from hrirobust.humans.mixture import MixtureVecEnv, population_members
from hrirobust.palm.artifact import human_signal_of
from hrirobust.palm.envs import build_train_env, make_task, patch_late
from hrirobust.palm.model import ADAPTABLE, PalmPolicy, pred_loss


@dataclasses.dataclass(frozen=True)
class AdaptConfig:
    episodes: int = 25
    """Episodes with the new human (N_adapt)."""
    steps: int = 5
    """Gradient steps tried; the one with the lowest held-out L_pred is kept."""
    lr: float = 1e-4
    """Adam learning rate of the adaptation steps."""
    holdout: float = 0.2
    """Fraction of the episodes held out to choose the step."""
    anchor: float = 0.0
    """Weight of an anchor that keeps the adapted encoding near the unadapted one: the mean of
    |mu_adapted(window) - mu_before(window)|^2 over the adaptation windows is added to L_pred
    (0: Alg. 4 as the thesis gives it). Lowering L_pred alone moves z off the region the policy
    was trained on (docs/palm.md, "Adaptation")."""
    seed: int = 0
    """Seeds the adaptation episodes."""

    def __post_init__(self):
        check_positive(self, "episodes", "steps")
        if not 0.0 < self.holdout < 1.0:
            raise UsageError(f"config key 'holdout' = {self.holdout} must be in (0, 1)")
        if not (self.anchor >= 0.0 and np.isfinite(self.anchor)):
            raise UsageError(f"--anchor {self.anchor} must be a finite number >= 0")
        if self.lr <= 0:
            raise UsageError(f"config key 'lr' = {self.lr} must be positive")
        if self.episodes < 2:
            raise UsageError(f"--episodes {self.episodes}: adaptation needs at least 2 episodes (one held out)")


def check_adaptable(method: str) -> None:
    if method not in ADAPTABLE:
        why = ("it predicts rewards, which a new user does not give at test time" if method in ("lili", "rili")
               else "it has no prediction loss to adapt")
        raise UsageError(f"--model is a {method} robot: test-time adaptation is not available because {why}; "
                         "adapt a palm model (or evaluate without --adapt)")


def run_episodes(env, act, steps: int, seed: int, on_obs=None, on_info=None) -> tuple[np.ndarray, np.ndarray]:
    """One episode per row of `env`, the robot acting by `act(obs)`: returns (N,) and the last
    step's success (N,). `on_obs(t, obs)` sees each step's observation before the action,
    `on_info(t, info)` the info of the step it was taken in.

    Not `rl.pair_rollout` (the two-agent evaluation of populations and RIGID): `env` is the
    robot's single-agent view (`PalmTrainVecEnv`: the humans inside its mixture, the window in its
    observation), and the robot, its expert and a random robot must meet the same humans on the
    same episodes, one per row in lock-step, for the normalised reward."""
    obs, _ = env.reset(seed=seed)
    ret = np.zeros(env.num_envs)
    success = np.zeros(env.num_envs, bool)
    for t in range(steps):
        if on_obs is not None:
            on_obs(t, obs)
        obs, rew, _, _, info = env.step(act(obs))
        if on_info is not None:
            on_info(t, info)
        ret += rew
        success = np.asarray(info["success"], bool)
    return ret, success


def rollout(policy, env, steps: int, seed: int, latents: bool = False, deterministic: bool = True):
    """One episode per row of `env` (a `PalmTrainVecEnv`): raw obs (T, N, dim), returns (N,),
    success (N,), and the per-row mean latent (N, feat) when asked. `deterministic` False
    samples the robot's actions (seeded from `seed`)."""
    rng = np.random.default_rng([seed, 11])
    buf = np.zeros((steps, env.num_envs, env.single_observation_space.shape[0]), np.float32)
    zs = []

    def record(t, obs):
        buf[t] = obs
        if latents:
            zs.append(policy.latent(obs))

    ret, success = run_episodes(env, lambda o: policy.act(o, deterministic=deterministic, rng=rng), steps, seed,
                                record, lambda t, info: patch_late(buf[t], info))
    z = np.mean(zs[min(len(zs) - 1, policy.layout.window - 1):], 0) if latents else None
    return buf, ret, success, z


def adapt(policy: PalmPolicy, meta: dict, member: dict, cfg: AdaptConfig) -> tuple[PalmPolicy, dict]:
    """Alg. 4 with `member`'s human: (adapted copy of `policy`, report)."""
    check_adaptable(policy.method)
    t0 = time.perf_counter()
    N = cfg.episodes
    env = build_train_env(meta["env_id"], meta["env_kwargs"], [member], N, int(meta["window"]), policy.method,
                          cfg.seed, experts=False, assign=np.zeros(N, dtype=np.int64), ident_dim=policy.tail.ident_dim,
                          human_signal=human_signal_of(meta))
    with torch_threads(1):
        raw, _, _, _ = rollout(policy, env, env.max_episode_steps, seed=cfg.seed)
        env.close()
        n_hold = max(1, int(round(cfg.holdout * N)))
        fit_raw = raw[:, :N - n_hold].reshape(-1, raw.shape[-1])
        hold_raw = raw[:, N - n_hold:].reshape(-1, raw.shape[-1])
        new = copy.deepcopy(policy)
        x_fit, r_fit = new.norm_obs(fit_raw), torch.from_numpy(fit_raw)
        x_hold, r_hold = new.norm_obs(hold_raw), torch.from_numpy(hold_raw)
        c_kl = float(meta.get("c_kl", 0.1))
        params = new.encoder_parameters() + new.decoder_parameters()
        for q in params:
            q.requires_grad_(True)
        opt = torch.optim.Adam(params, lr=cfg.lr)

        with torch.no_grad():
            mu_before = policy.encode(x_fit)[0] if cfg.anchor > 0 else None

        def fit_loss(gen):
            """L_pred on the adaptation windows, plus the anchor where one is set."""
            loss = pred_loss(new, x_fit, r_fit, c_kl, gen)
            if mu_before is not None:
                loss = loss + cfg.anchor * (new.encode(x_fit)[0] - mu_before).square().sum(-1).mean()
            return loss

        def held_out() -> float:
            with torch.no_grad():
                return float(pred_loss(new, x_hold, r_hold, c_kl, torch.Generator().manual_seed(cfg.seed)))

        losses = [held_out()]
        best, best_state = None, None
        gen = torch.Generator().manual_seed(cfg.seed + 1)
        for _ in range(cfg.steps):
            loss = fit_loss(gen)
            opt.zero_grad()
            loss.backward()
            opt.step()
            losses.append(held_out())
            if best is None or losses[-1] < best:
                best, best_state = losses[-1], [q.detach().clone() for q in params]
        with torch.no_grad():
            for q, v in zip(params, best_state):
                q.copy_(v)
        if new.frozen_encoder:
            for q in new.encoder_parameters():
                q.requires_grad_(False)
        new.eval()
    chosen = int(np.argmin(losses[1:])) + 1
    report = {"member": member["name"], "episodes": N, "steps": cfg.steps, "lr": cfg.lr, "anchor": cfg.anchor,
              "heldout_loss_before": round(losses[0], 6), "heldout_loss": [round(v, 6) for v in losses[1:]],
              "chosen_step": chosen, "adapt_seconds": round(time.perf_counter() - t0, 3)}
    return new, report


def adapt_model(model: str | Path, human: str, cfg: AdaptConfig, out: str | Path) -> dict:
    """palm-adapt: adapt the palm-model at `model` to the population member `human`
    (POPULATION_DIR#member; its policies are loaded only once the model is known adaptable) and
    write the adapted palm-model at `out`; returns the adaptation report (`adapt`)."""
    from hrirobust.humans.partners import parse_partner
    from hrirobust.humans.population import load_member
    from hrirobust.palm.artifact import load_model, save_adapted

    policy, _, meta = load_model(model)
    check_adaptable(policy.method)
    path, name = parse_partner(human, "--human")
    if name is None:
        raise UsageError(f"--human {human!r}: give a population member as POPULATION_DIR#member")
    member = load_member(path, name, what="--human")
    if member["env_id"] != meta["env_id"]:
        raise UsageError(f"--human {member['name']} lives in {member['env_id']}, the model in {meta['env_id']}")
    new, report = adapt(policy, meta, member, cfg)
    save_adapted(out, model, new, {"adapt_seconds": report["adapt_seconds"], "adapt_chosen_step": report["chosen_step"],
                                   "adapt_heldout_loss": min(report["heldout_loss"]),
                                   "adapt_heldout_loss_before": report["heldout_loss_before"]})
    return report


def evaluate_model(model: str | Path, population: str | Path, split: str, episodes: int, seed: int,
                   acfg: AdaptConfig | None = None, deterministic: bool = True, label: str | None = None) -> dict:
    """palm-eval: the palm-model at `model` with each member of `population`'s `split` (adapted
    to each first with `acfg`); returns the palm-eval document (`palm.report.write_eval`). Its
    rows' `label` is `label`, else the model's own (`palm-train --set label=...`), else
    method[/ablation]; +adapt (+anchor) is appended when adapted."""
    from hrirobust.humans.population import load_population
    from hrirobust.palm.artifact import load_model

    policy, _, meta = load_model(model)
    if acfg is not None:
        check_adaptable(policy.method)
    members, pmeta = load_population(population)
    if pmeta["env_id"] != meta["env_id"]:
        raise UsageError(f"--population {population} lives in {pmeta['env_id']}, the model in {meta['env_id']}")
    chosen = [m for m in members if m["split"] == split]
    if not chosen:
        raise UsageError(f"--split {split}: the population has splits {', '.join(sorted({m['split'] for m in members}))}")
    rows = evaluate_members(policy, meta, chosen, pmeta.get("env_kwargs", {}), episodes, seed, acfg,
                            latents=True, deterministic=deterministic)
    ablation = meta.get("ablation", "none")
    base = label or meta.get("label") or (meta["method"] + ("" if ablation == "none" else f"/{ablation}"))
    label = base + ("+adapt" if acfg is not None else "") + ("+anchor" if acfg is not None and acfg.anchor > 0 else "")
    return {"kind": "palm-eval", "model": str(model), "population": str(population), "split": split,
            "method": meta["method"], "ablation": ablation, "adapt": acfg is not None, "label": label,
            "deterministic": deterministic, "seed": meta.get("seed"), "env_id": meta["env_id"],
            "summary": summarise(rows), "members": rows}


def _baseline_returns(meta: dict, pop_env_kwargs: dict, member: dict, episodes: int, seed: int,
                      deterministic: bool = True):
    """(R_expert (N,), success, R_random (N,), success) of `member` on the same episodes."""
    out = []
    for kind in ("expert", "random"):
        env = MixtureVecEnv(make_task(meta["env_id"], episodes, pop_env_kwargs), population_members([member]),
                            rng=np.random.default_rng([seed, 3]), assign=np.zeros(episodes, dtype=np.int64),
                            deterministic=deterministic)
        rng = np.random.default_rng([seed, 9])
        dim = env.single_action_space.shape[0]
        act = ((lambda o, rng=rng: member["robot"].act(o, deterministic=deterministic, rng=rng)) if kind == "expert"
               else (lambda o, rng=rng, dim=dim: rng.uniform(-1.0, 1.0, (episodes, dim))))
        ret, succ = run_episodes(env, act, env.max_episode_steps, seed)
        env.close()
        out += [ret, succ]
    return out


EXPERT_GATE = 0.95
"""Success an expert must reach with its human for "1" of the normalised reward to mean a good
robot (issue 33): below it a member's row says so (`expert_gate`)."""


def expert_success(member: dict, evaluated: float) -> tuple[float, str]:
    """(the member's expert success, where it was measured): the population's own evaluation
    (`metrics.eval_success`, its co-optimisation's episodes) when recorded, else these episodes'."""
    met = member.get("metrics") or {}
    if isinstance(met.get("eval_success"), (int, float)):
        return float(met["eval_success"]), "population"
    return float(evaluated), "evaluation"


def normalised(r: float, r_expert: float, r_random: float) -> float:
    """(R - R_random) / (R_expert - R_random); nan when the expert is no better than random."""
    span = r_expert - r_random
    return float((r - r_random) / span) if abs(span) > 1e-9 else float("nan")


def evaluate_members(policy: PalmPolicy, meta: dict, members: list[dict], pop_env_kwargs: dict, episodes: int = 20,
                     seed: int = 0, adapt_cfg: AdaptConfig | None = None, latents: bool = False,
                     deterministic: bool = True) -> list[dict]:
    """One row per member: the robot's return and success with that human, the expert's and a
    random robot's on the same episodes, the normalised reward and (with `latents`) the mean latent
    of each episode. With `adapt_cfg`, the robot first adapts to each member (its own episodes,
    seeded apart from the evaluation's). `deterministic` False samples the robots' and the
    humans' actions (the policies as PPO trained them; seeded)."""
    from hrirobust.core import progress

    rows = []
    task = progress.task("palm-eval", total=len(members))
    for i, m in enumerate(members):
        s = seed + 1009 * i
        pol, rep = policy, None
        if adapt_cfg is not None:
            pol, rep = adapt(policy, meta, m, dataclasses.replace(adapt_cfg, seed=adapt_cfg.seed + 50_000 + s))
        env = build_train_env(meta["env_id"], meta["env_kwargs"], [m], episodes, int(meta["window"]), pol.method,
                              s, experts=False, assign=np.zeros(episodes, dtype=np.int64),
                              ident_dim=pol.tail.ident_dim, deterministic_partners=deterministic,
                              human_signal=human_signal_of(meta))
        with torch_threads(1):
            _, ret, succ, z = rollout(pol, env, env.max_episode_steps, seed=s, latents=latents,
                                      deterministic=deterministic)
        env.close()
        r_exp, s_exp, r_rand, s_rand = _baseline_returns(meta, pop_env_kwargs, m, episodes, s, deterministic)
        row = {"member": m["name"], "split": m["split"], "params": m["params"], "c_p": m["c_p"],
               "return": float(ret.mean()), "return_std": float(ret.std()), "success": float(succ.mean()),
               "return_expert": float(r_exp.mean()), "success_expert": float(s_exp.mean()),
               "return_random": float(r_rand.mean()), "success_random": float(s_rand.mean()),
               "normalised": normalised(float(ret.mean()), float(r_exp.mean()), float(r_rand.mean()))}
        gate_s, where = expert_success(m, float(s_exp.mean()))
        row.update(expert_gate=bool(gate_s >= EXPERT_GATE), expert_gate_success=gate_s, expert_gate_from=where)
        if rep is not None:
            row["adapt"] = rep
        if z is not None:
            row["latents"] = z.tolist()
        rows.append(row)
        task.advance(1)
    task.close()
    return rows


def summarise(rows: list[dict]) -> dict:
    """Mean and std over members of the normalised reward, mean success, of evaluation rows."""
    n = np.array([r["normalised"] for r in rows], dtype=np.float64)
    return {"members": len(rows), "normalised_mean": float(np.nanmean(n)), "normalised_std": float(np.nanstd(n)),
            "success": float(np.mean([r["success"] for r in rows])),
            "success_expert": float(np.mean([r["success_expert"] for r in rows])),
            "return": float(np.mean([r["return"] for r in rows])),
            # how much better than random the experts are: the normalised reward's denominator;
            # near 0 (or below) the normalised reward says nothing
            "expert_margin": float(np.mean([r["return_expert"] - r["return_random"] for r in rows])),
            # members whose expert succeeds in fewer than EXPERT_GATE of its episodes: their "1" is a weak robot
            "experts_below_gate": int(sum(not r.get("expert_gate", True) for r in rows))}
