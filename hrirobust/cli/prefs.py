"""`hrirobust prefs-generate`: preference datasets from noise-injected expert rollouts."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer

from hrirobust.cli.options import ConfigFile, Format, Out, Seed, Sets
from hrirobust.cli.output import check_format, emit, install_progress

ORDER = 20

Opt = typer.Option


def register(app: typer.Typer) -> None:
    @app.command("prefs-generate", rich_help_panel="Preference learning", short_help="Label noisy expert rollouts with a simulated teacher.")
    def prefs_generate(
        out: Out,
        env: Annotated[Optional[str], Opt("--env", help="Env id (default: the --policy's env, else hrirobust/Reacher-v0).")] = None,
        policy: Annotated[Optional[list[Path]], Opt("--policy", help="Expert policy artifact (repeat for --source checkpoints).")] = None,
        trajectories: Annotated[Optional[list[Path]], Opt("--trajectories", help="Trajectory artifacts to label (--source trajectories).")] = None,
        source: Annotated[Optional[str], Opt("--source", help="noise (epsilon-greedy expert), checkpoints (several policies) or trajectories.")] = None,
        size: Annotated[Optional[str], Opt("--size", help="Training trajectories: S (40), M (120), L (324) or a number.")] = None,
        epsilons: Annotated[Optional[str], Opt("--epsilons", help="Comma-separated noise levels, e.g. 0,0.2,0.4,0.6,0.8,1.")] = None,
        val: Annotated[Optional[int], Opt("--val", help="Validation trajectories (default 60).")] = None,
        test: Annotated[Optional[int], Opt("--test", help="Test trajectories (default 60: 1,770 pairs).")] = None,
        teacher: Annotated[Optional[str], Opt("--teacher", help="oracle, stochastic, myopic, skip, mistakes or equal.")] = None,
        beta: Annotated[Optional[float], Opt("--beta", help="Stochastic teacher rationality (preset 1).")] = None,
        gamma: Annotated[Optional[float], Opt("--gamma", help="Myopic teacher discount (preset 0.99).")] = None,
        skip_threshold: Annotated[Optional[float], Opt("--skip-threshold", help="Skip teacher threshold, fraction of the mean true return (preset 0.1).")] = None,
        equal_threshold: Annotated[Optional[float], Opt("--equal-threshold", help="Equal teacher margin, fraction of |mean true return| (preset 0.1).")] = None,
        mistake_eps: Annotated[Optional[float], Opt("--mistake-eps", help="Mistakes teacher flip probability (preset 0.1).")] = None,
        max_steps: Annotated[Optional[int], Opt("--max-steps", help="Cut episodes at this many steps.")] = None,
        heldout_labels: Annotated[Optional[str], Opt("--heldout-labels", help="Who labels val and test: oracle (default, as the papers) or teacher.")] = None,
        heldout_from: Annotated[Optional[Path], Opt("--heldout-from", help="Take the val and test trajectories from this preference set (same env and features).")] = None,
        seed: Seed = None,
        config: ConfigFile = None,
        sets: Sets = None,
        fmt: Format = "human",
    ) -> None:
        """Roll an expert out with epsilon-greedy noise, hold out disjoint validation and test
        trajectories, and label all pairs in each set with a simulated teacher (B-Pref noise).

        The held-out trajectories depend on the seed only, so S, M and L of one seed share one
        test set; val and test are labelled by the oracle unless --heldout-labels teacher; every
        split holds equal numbers of trajectories per noise level.

        Example: hrirobust prefs-generate --env hrirobust/Reacher-v0 --policy runs/expert
        --size L --teacher oracle --out runs/prefs-L
        """
        from hrirobust.core.config import resolve_config
        from hrirobust.core.errors import UsageError
        from hrirobust.core.rng import make_rng
        from hrirobust.core.trajectories import Trajectories, load_trajectories
        from hrirobust.prefs.dataset import save_dataset
        from hrirobust.prefs.generate import (
            GenerateConfig,
            check_policy,
            from_trajectories,
            generate,
        )

        fmt = check_format(fmt)
        install_progress(fmt)
        if env is None and policy and not _config_sets_env(config, sets or []):
            from hrirobust.core.artifacts import load_artifact

            env = load_artifact(policy[0], "policy", what="--policy").meta.get("env_id")
        cfg = resolve_config(
            GenerateConfig, config, sets or [], env=env, source=source, size=size, epsilons=epsilons,
            val=val, test=test, teacher=teacher, beta=beta, gamma=gamma, skip_threshold=skip_threshold,
            equal_threshold=equal_threshold, mistake_eps=mistake_eps, max_steps=max_steps,
            heldout_labels=heldout_labels, seed=seed,
        )
        rng = make_rng(cfg.seed)
        inputs = list(policy or []) + list(trajectories or []) + ([heldout_from] if heldout_from else [])
        held = None
        if heldout_from is not None:
            from hrirobust.prefs.dataset import load_dataset

            held = load_dataset(heldout_from, "--heldout-from")
        if cfg.source == "trajectories":
            if not trajectories:
                raise UsageError("--source trajectories needs at least one --trajectories artifact")
            trajs = Trajectories.concat([load_trajectories(t) for t in trajectories])
            ds = from_trajectories(trajs, cfg, rng, held, str(heldout_from))
        else:
            from hrirobust.rl.policies import load_policy

            if not policy:
                raise UsageError(f"--source {cfg.source} needs --policy (an expert policy artifact)")
            policies = []
            for p in policy:
                pol = load_policy(p)
                check_policy(pol, str(p), cfg.env)
                policies.append(pol)
            ds = generate(policies, cfg, rng, held, str(heldout_from))
        save_dataset(out, ds, config=cfg, inputs=inputs)
        result = {"out": str(out), "env": ds.env_id, "trajectories": len(ds.trajectories)}
        for name, s in ds.splits.items():
            result[f"{name} pairs"] = len(s)
        result["disagree with oracle (train)"] = round(ds.splits["train"].disagreement, 4)
        result["held-out labels"] = ds.heldout_labels
        r = ds.trajectories.returns
        result["true return mean/min/max"] = f"{r.mean():.2f} / {r.min():.2f} / {r.max():.2f}"
        emit(result, fmt)


def _config_sets_env(config, sets: list[str]) -> bool:
    """Whether --config or --set names the env (else prefs-generate takes the --policy's)."""
    if any(item.split("=", 1)[0].strip() == "env" for item in sets):
        return True
    if config is None:
        return False
    import yaml

    try:
        from hrirobust.core.config import load_yaml_text

        data = load_yaml_text(open(config, encoding="utf-8").read())
    except (OSError, UnicodeDecodeError, yaml.YAMLError):
        return False  # resolve_config reports a bad file
    return isinstance(data, dict) and "env" in data
