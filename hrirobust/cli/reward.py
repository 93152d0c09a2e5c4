"""`hrirobust reward-fit` and `reward-eval`: Bradley–Terry rewards and their diagnostics."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer

from hrirobust.cli.options import ConfigFile, Device, Format, Out, Seed, Sets
from hrirobust.cli.output import check_format, emit, install_progress

ORDER = 21

Opt = typer.Option


def register(app: typer.Typer) -> None:
    @app.command("reward-fit")
    def reward_fit(
        out: Out,
        prefs: Annotated[Path, Opt("--prefs", help="Preference dataset (prefs-generate).")],
        features: Annotated[Optional[str], Opt("--features", help="Feature view: full, causal, or comma-separated names.")] = None,
        hidden: Annotated[Optional[str], Opt("--hidden", help="Hidden widths, e.g. 128,64.")] = None,
        lr: Annotated[Optional[float], Opt("--lr", help="Adam learning rate (default 1e-2).")] = None,
        weight_decay: Annotated[Optional[float], Opt("--weight-decay", help="Adam weight decay (default 1e-4).")] = None,
        patience: Annotated[Optional[int], Opt("--patience", help="Early-stopping patience in epochs (default 10).")] = None,
        max_epochs: Annotated[Optional[int], Opt("--max-epochs", help="Epochs at most (default 100).")] = None,
        batch_pairs: Annotated[Optional[int], Opt("--batch-pairs", help="Pairs per optimiser step (default 0: train pairs / 16).")] = None,
        env: Annotated[Optional[str], Opt("--env", help="Fail unless the preferences are of this env.")] = None,
        seed: Seed = None,
        device: Device = None,
        config: ConfigFile = None,
        sets: Sets = None,
        fmt: Format = "human",
    ) -> None:
        """Fit a Bradley-Terry reward MLP (LeakyReLU, last layer without bias) to the training
        pairs with Adam and weight decay, early-stopping on the validation loss; each step runs
        the net once per unique trajectory in the batch.

        Example: hrirobust reward-fit --prefs runs/prefs-L --features causal --hidden 128,64
        --lr 1e-2 --weight-decay 1e-4 --out runs/reward-causal
        """
        from hrirobust.core.config import resolve_config
        from hrirobust.core.device import resolve_device
        from hrirobust.envs.features import feature_columns
        from hrirobust.prefs.dataset import load_dataset
        from hrirobust.reward.fit import FitConfig, fit_bradley_terry
        from hrirobust.reward.model import save_reward

        fmt = check_format(fmt)
        install_progress(fmt)
        dev = None if device is None else str(resolve_device(device))
        cfg = resolve_config(FitConfig, config, sets or [], features=features, hidden=hidden, lr=lr,
                             weight_decay=weight_decay, patience=patience, max_epochs=max_epochs,
                             batch_pairs=batch_pairs, seed=seed, device=dev)
        ds = load_dataset(prefs, env_id=env)
        t = ds.trajectories
        cols = feature_columns(t.feature_names, t.feature_tags, cfg.features)
        res = fit_bradley_terry(ds, cols, cfg)
        save_reward(out, res.net, res.columns, cfg.hidden, t, config=cfg, inputs=[prefs],
                    metrics=res.metrics, history=res.history)
        emit({"out": str(out), "env": ds.env_id, "features": ",".join(t.feature_names[c] for c in cols),
              **{k: (round(v, 4) if isinstance(v, float) else v) for k, v in res.metrics.items()}}, fmt)

    @app.command("reward-eval")
    def reward_eval(
        mode: Annotated[str, typer.Argument(help="accuracy, epic, kl, saliency, returns, or table (a markdown report of --eval artifacts).", show_default=False)],
        reward: Annotated[Optional[list[str]], Opt("--reward", help="Reward artifact (epic: two; 'true' is the env's true reward).")] = None,
        prefs: Annotated[Optional[Path], Opt("--prefs", help="accuracy: the preference set.")] = None,
        coverage: Annotated[Optional[list[Path]], Opt("--coverage", help="epic: coverage data (prefs, trajectories or policy artifact; repeatable).")] = None,
        trajectories: Annotated[Optional[list[Path]], Opt("--trajectories", help="kl (two), saliency (one), returns (any): trajectories, prefs or policy artifacts.")] = None,
        episodes: Annotated[Optional[int], Opt("--episodes", help="Episodes to roll out of a policy artifact (default 50).")] = None,
        split: Annotated[Optional[str], Opt("--split", help="accuracy: train, val, test (default) or all.")] = None,
        episode: Annotated[Optional[int], Opt("--episode", help="saliency: which episode (default 0).")] = None,
        eval_dirs: Annotated[Optional[list[Path]], Opt("--eval", help="table: reward-eval artifacts, or folders of them.")] = None,
        out: Annotated[Optional[Path], Opt("--out", "-o", help="Write a reward-eval artifact here (saliency: required, for the PNGs; table: the .md file).")] = None,
        seed: Seed = None,
        config: ConfigFile = None,
        sets: Sets = None,
        fmt: Format = "human",
    ) -> None:
        """Evaluate learned rewards: accuracy on a preference set; EPIC distance between two
        rewards on coverage data; symmetric KL between two state-action distributions via a
        discriminator; gradient saliency and feature spread heatmaps along an episode; learned
        and true returns of rollouts (does the reward prefer PREF over GT?); table: a Table
        3.1-shaped markdown report of such evaluations.

        Example: hrirobust reward-eval returns --reward runs/reward --trajectories runs/pref-policy
        --trajectories runs/gt-policy --episodes 100
        """
        import tempfile

        from hrirobust.core.artifacts import write_artifact
        from hrirobust.core.config import resolve_config
        from hrirobust.core.errors import UsageError
        from hrirobust.core.rng import make_rng
        from hrirobust.reward import diagnose as dg

        fmt = check_format(fmt)
        install_progress(fmt)
        if mode == "table":
            from hrirobust.core.artifacts import atomic_file
            from hrirobust.reward.report import table_markdown

            if not eval_dirs:
                raise UsageError("reward-eval table needs --eval (reward-eval artifacts or a folder of them)")
            text = table_markdown(eval_dirs)
            if out is not None:
                with atomic_file(out) as f:
                    f.write(text)
            if fmt == "json":
                emit({"out": str(out) if out else None, "table": text}, fmt)
            else:
                typer.echo(text, nl=False)
            return
        if mode not in dg.MODES:
            raise UsageError(f"reward-eval {mode!r}: choose one of {', '.join(dg.MODES + ('table',))}")
        cfg = resolve_config(dg.EvalConfig, config, sets or [], episodes=episodes, split=split,
                             episode=episode, seed=seed)
        rng = make_rng(cfg.seed)
        rewards, data = list(reward or []), [str(t) for t in trajectories or []]

        def need_one_reward() -> str:
            if len(rewards) != 1:
                raise UsageError(f"reward-eval {mode} needs exactly one --reward; got {len(rewards)}")
            return rewards[0]

        inputs = [r for r in rewards if r != "true"] + data + [str(c) for c in coverage or []]
        inputs += [str(prefs)] if prefs else []
        tmp = None
        if mode == "accuracy":
            if prefs is None:
                raise UsageError("reward-eval accuracy needs --prefs (a preference dataset)")
            result = dg.accuracy(need_one_reward(), str(prefs), cfg)
        elif mode == "epic":
            result = dg.epic(rewards, [str(c) for c in coverage or []], cfg, rng)
        elif mode == "kl":
            result = dg.kl(data, cfg, rng)
        elif mode == "saliency":
            if out is None:
                raise UsageError("reward-eval saliency needs --out DIR for its PNG heatmaps")
            if len(data) != 1:
                raise UsageError(f"reward-eval saliency needs one --trajectories; got {len(data)}")
            tmp = tempfile.TemporaryDirectory()
            result = dg.saliency(need_one_reward(), data[0], cfg, rng, Path(tmp.name))
        else:
            if not data:
                raise UsageError("reward-eval returns needs --trajectories (policies or trajectory sets)")
            result = dg.returns(need_one_reward(), data, cfg, rng)
        if out is not None:
            import shutil

            with write_artifact(out, "reward-eval", 1, config=cfg, inputs=inputs) as w:
                w.meta.update({"mode": mode, "rewards": rewards, "data": data,
                               "coverage": [str(c) for c in coverage or []],
                               "prefs": str(prefs) if prefs else None})
                w.metrics.update(result)
                if tmp is not None:
                    for f in Path(tmp.name).iterdir():
                        shutil.copy(f, w.file(f.name))
            result = {"out": str(out), **result}
        if tmp is not None:
            tmp.cleanup()
        emit(result, fmt, title=f"reward-eval {mode}")
