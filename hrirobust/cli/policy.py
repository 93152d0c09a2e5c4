"""`hrirobust policy-train | policy-eval | policy-rollout`: PPO and SAC policies on the benchmark envs."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Optional

import typer

from hrirobust.cli.options import ConfigFile, Format, Out, Seed, Sets
from hrirobust.cli.output import check_format, emit, install_progress
from hrirobust.core.errors import UsageError

ORDER = 10

PolicyDir = Annotated[Path, typer.Option("--policy", help="Policy artifact (policy-train --out).", show_default=False)]
Episodes = Annotated[Optional[int], typer.Option("--episodes", "-n", help="Number of episodes.")]
RewardOpt = Annotated[Optional[str], typer.Option("--reward", help="'true' or a reward artifact directory (reward-fit --out).")]
Stochastic = Annotated[bool, typer.Option("--stochastic", help="Sample actions instead of taking the mean / most likely one.")]
MaxSteps = Annotated[Optional[int], typer.Option("--max-steps", help="Cut episodes at this many steps (default: the env's limit).")]


def _parse_epsilons(text: str) -> list[float]:
    try:
        eps = [float(x) for x in text.split(",") if x.strip()]
    except ValueError as e:
        raise UsageError(f"--epsilon {text!r}: give a number or comma-separated numbers in [0, 1]") from e
    if not eps or any(not 0.0 <= e <= 1.0 for e in eps):
        raise UsageError(f"--epsilon {text!r}: every value must be in [0, 1]")
    return eps


def _load_reward(reward: str | None, env_id: str):
    """None for 'true' (or no --reward), else the learned reward callable of a reward artifact."""
    if reward in (None, "true"):
        return None
    if not Path(reward).exists():
        raise UsageError(f"--reward {reward}: give 'true' or the directory of a reward artifact (reward-fit --out)")
    from hrirobust.reward.model import load_reward_fn

    return load_reward_fn(reward, env_id)


def register(app: typer.Typer) -> None:
    @app.command("policy-train", rich_help_panel="RL engine", short_help="Train a PPO or SAC policy on a true or learned reward.")
    def policy_train(
        out: Out,
        env: Annotated[Optional[str], typer.Option("--env", help="Env id, e.g. hrirobust/Reacher-v0.")] = None,
        algo: Annotated[Optional[str], typer.Option("--algo", help="Learner: ppo (default) or sac (Box actions, one agent).")] = None,
        reward: RewardOpt = None,
        steps: Annotated[Optional[int], typer.Option("--steps", help="Environment steps to train for.")] = None,
        num_envs: Annotated[Optional[int], typer.Option("--num-envs", help="Parallel envs.")] = None,
        fresh: Annotated[bool, typer.Option("--fresh", help="Ignore and delete an existing checkpoint (OUT.ckpt) instead of resuming from it.")] = False,
        init: Annotated[Optional[str], typer.Option("--init", help="Warm start from this policy artifact of the same env (weights and observation statistics; fresh optimiser).")] = None,
        seed: Seed = None,
        config: ConfigFile = None,
        sets: Sets = None,
        fmt: Format = "human",
    ) -> None:
        """Train a policy with batched PPO or SAC (--algo) on the env's true reward or a learned
        reward artifact.

        Hyperparameters start from the env's preset for the algorithm (see docs/rl.md) and can be
        changed with --config / --set (keys of PolicyTrainConfig: env, algo, reward, seed,
        eval_episodes, init, the ppo section: ppo.lr, ppo.gamma, ppo.n_steps, ppo.epochs,
        ppo.hidden, ..., and the sac section: sac.lr, sac.tau, sac.gradient_steps, sac.batch_size,
        ...; the flat PPO keys of earlier releases still work, with a warning). --steps and
        --num-envs set the chosen algorithm's section.
        A checkpoint OUT.ckpt is written every checkpoint_every iterations; rerunning the same
        command after a kill resumes from it.

        Example: hrirobust policy-train --env hrirobust/Reacher-v0 --reward true --steps 1000000 --num-envs 64 --out runs/reacher-gt

        Example: hrirobust policy-train --env hrirobust/Reacher-v0 --algo sac --steps 200000 --out runs/reacher-sac
        """
        from hrirobust.rl.train import resolve_train_config, train_policy

        fmt = check_format(fmt)
        cfg = resolve_train_config(config, sets or [], env=env, algo=algo, reward=reward, total_steps=steps,
                                   num_envs=num_envs, seed=seed, init=init)
        reward_fn = _load_reward(cfg.reward, cfg.env)
        install_progress(fmt)
        summary = train_policy(cfg, out, fresh=fresh, reward_fn=reward_fn)
        emit({"out": str(out), **summary}, fmt, title="policy-train")

    @app.command("policy-eval", rich_help_panel="RL engine", short_help="Evaluate a policy's return and success rate.")
    def policy_eval(
        policy: PolicyDir,
        episodes: Episodes = 100,
        reward: RewardOpt = None,
        out: Annotated[Optional[Path], typer.Option("--out", "-o", help="Also write the table to this .json or .csv file.")] = None,
        agent: Annotated[Optional[str], typer.Option("--agent", help="Agent of a multi-agent policy.")] = None,
        stochastic: Stochastic = False,
        max_steps: MaxSteps = None,
        seed: Seed = None,
        fmt: Format = "human",
    ) -> None:
        """Evaluate a policy: mean and std of true return, success rate, and the learned return
        when --reward gives a reward artifact.

        Example: hrirobust policy-eval --policy runs/reacher-gt --episodes 100 --reward runs/reward
        """
        import numpy as np

        from hrirobust.core.artifacts import atomic_file, to_csv
        from hrirobust.rl.policies import load_policy
        from hrirobust.rl.rollout import evaluate

        fmt = check_format(fmt)
        if out is not None and out.suffix.lower() not in (".json", ".csv"):
            raise UsageError(f"--out {out}: give a .json or .csv file name")
        pol = load_policy(policy, agent=agent)
        reward_fn = _load_reward(reward, pol.env_id)
        res = evaluate(pol, pol.env_id, int(episodes), np.random.default_rng(0 if seed is None else seed),
                       reward_fn=reward_fn, deterministic=not stochastic, max_steps=max_steps)
        row = {"policy": str(policy), "env": pol.env_id, **res}
        if out is not None:
            with atomic_file(out) as f:
                f.write(json.dumps(row, indent=2) + "\n" if out.suffix.lower() == ".json" else to_csv([row]))
        emit(row, fmt, title="policy-eval")

    @app.command("policy-rollout", rich_help_panel="RL engine", short_help="Roll a policy out with noise into trajectories.")
    def policy_rollout(
        policy: PolicyDir,
        out: Out,
        episodes: Episodes = 10,
        epsilon: Annotated[str, typer.Option("--epsilon", help="Probability of a uniformly random action per step; a comma list (0,0.2,0.4) gives --episodes episodes per value.")] = "0",
        video: Annotated[Optional[Path], typer.Option("--video", help="Also render one episode to FILE.mp4 (H.264 via imageio-ffmpeg) or FILE.gif; MuJoCo envs render offscreen with MUJOCO_GL=egl (default) or osmesa.")] = None,
        agent: Annotated[Optional[str], typer.Option("--agent", help="Agent of a multi-agent policy.")] = None,
        stochastic: Stochastic = False,
        max_steps: MaxSteps = None,
        seed: Seed = None,
        fmt: Format = "human",
    ) -> None:
        """Roll a policy out with epsilon-greedy noise and write the trajectories (observations,
        actions, features, true rewards, success) as a "trajectories" artifact.

        Example: hrirobust policy-rollout --policy runs/reacher-gt --episodes 20 --epsilon 0,0.2,0.4,0.6,0.8,1 --out runs/trajs
        """
        import numpy as np

        from hrirobust.core.trajectories import Trajectories, save_trajectories
        from hrirobust.rl.policies import load_policy
        from hrirobust.rl.rollout import render_episode, rollout

        fmt = check_format(fmt)
        eps = _parse_epsilons(epsilon)
        if video is not None and video.suffix.lower() not in (".mp4", ".gif"):
            raise UsageError(f"--video {video}: give a .mp4 or .gif file name")
        pol = load_policy(policy, agent=agent)
        rng = np.random.default_rng(0 if seed is None else seed)
        parts = [rollout(pol, pol.env_id, int(episodes), rng, epsilon=e, max_steps=max_steps,
                         deterministic=not stochastic) for e in eps]
        trajs = Trajectories.concat(parts)
        metrics = {"episodes": len(trajs), "true_return_mean": float(trajs.returns.mean()),
                   **({"success_rate": float(trajs.success.mean())} if trajs.success is not None else {})}
        save_trajectories(out, trajs, config={"policy": str(policy), "episodes": episodes, "epsilon": eps,
                                              "seed": seed, "stochastic": stochastic, "max_steps": max_steps},
                          inputs=[policy], metrics=metrics)
        result = {"out": str(out), "env": pol.env_id, **metrics}
        if video is not None:
            result["video_frames"] = render_episode(pol, pol.env_id, video, rng, deterministic=not stochastic)
            result["video"] = str(video)
        emit(result, fmt, title="policy-rollout")
