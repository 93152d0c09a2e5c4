"""`hrirobust reward-fit`, `reward-eval` and `reward-table`: Bradley–Terry rewards and their
diagnostics."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer

from hrirobust.cli.options import ConfigFile, Device, Format, Out, Seed, Sets
from hrirobust.cli.output import check_format, emit, install_progress

ORDER = 21

Opt = typer.Option


def register(app: typer.Typer) -> None:
    @app.command("reward-fit", rich_help_panel="Preference learning", short_help="Fit a Bradley-Terry reward to preferences.")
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
        schedule: Annotated[Optional[str], Opt("--schedule", help="batched (default, fast), thesis (one Adam step per pair, the papers' loop) or accumulate.")] = None,
        inputs: Annotated[Optional[str], Opt("--inputs", help="raw, standardised, or auto (default: raw for --schedule thesis, else standardised).")] = None,
        init: Annotated[Optional[Path], Opt("--init", help="Warm start from this reward artifact (same env, view and --hidden).")] = None,
        env: Annotated[Optional[str], Opt("--env", help="Fail unless the preferences are of this env.")] = None,
        seed: Seed = None,
        device: Device = None,
        config: ConfigFile = None,
        sets: Sets = None,
        fmt: Format = "human",
    ) -> None:
        """Fit a Bradley-Terry reward MLP (LeakyReLU, last layer without bias) to the training
        pairs with Adam and weight decay, early-stopping on the validation loss. --schedule
        batched (default) takes 16 large-batch steps per epoch on standardised inputs, running
        the net once per unique trajectory in a batch; --schedule thesis is the papers' loop: one
        Adam step per pair, pairs shuffled every epoch, raw inputs unless --inputs standardised.

        Example: hrirobust reward-fit --prefs runs/prefs-L --features full --schedule thesis
        --lr 1e-2 --weight-decay 1e-4 --out runs/reward-full-thesis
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
                             batch_pairs=batch_pairs, schedule=schedule, inputs=inputs, seed=seed, device=dev)
        ds = load_dataset(prefs, env_id=env)
        t = ds.trajectories
        cols = feature_columns(t.feature_names, t.feature_tags, cfg.features)
        start = None
        if init is not None:
            from hrirobust.core.errors import UsageError
            from hrirobust.reward.model import LoadedReward

            start = LoadedReward(init, what="--init")
            start.check_env(ds.env_id, what="--init")
            start.check_features(t.feature_names, what="--init")
            if list(start.columns) != [int(c) for c in cols]:
                raise UsageError(f"--init {init} reads the features {', '.join(start.view_names)}, not "
                                 f"--features {cfg.features}; pass its view")
        res = fit_bradley_terry(ds, cols, cfg, init=None if start is None else start.net)
        save_reward(out, res.net, res.columns, cfg.hidden, t, config=cfg,
                    inputs=[prefs] + ([init] if init is not None else []),
                    metrics=res.metrics, history=res.history, meta=res.meta)
        emit({"out": str(out), "env": ds.env_id, "features": ",".join(t.feature_names[c] for c in cols),
              "schedule": res.meta["schedule"], "inputs": res.meta["inputs"],
              **{k: (round(v, 4) if isinstance(v, float) else v) for k, v in res.metrics.items()}}, fmt)

    @app.command("reward-eval", rich_help_panel="Preference learning", short_help="Score learned rewards: accuracy, EPIC, KL, saliency.")
    def reward_eval(
        mode: Annotated[str, typer.Argument(help="accuracy, epic, kl, saliency or returns.", show_default=False)],
        reward: Annotated[Optional[list[str]], Opt("--reward", help="Reward artifact (epic: two; 'true' is the env's true reward).")] = None,
        prefs: Annotated[Optional[Path], Opt("--prefs", help="accuracy: the preference set.")] = None,
        coverage: Annotated[Optional[list[Path]], Opt("--coverage", help="epic: coverage data (prefs, trajectories or policy artifact; repeatable).")] = None,
        trajectories: Annotated[Optional[list[Path]], Opt("--trajectories", help="kl (two), saliency (one), returns (any): trajectories, prefs or policy artifacts.")] = None,
        episodes: Annotated[Optional[int], Opt("--episodes", help="Episodes to roll out of a policy artifact (default 50).")] = None,
        split: Annotated[Optional[str], Opt("--split", help="accuracy: train, val, test (default) or all.")] = None,
        episode: Annotated[Optional[int], Opt("--episode", help="saliency: which episode (default 0).")] = None,
        out: Annotated[Optional[Path], Opt("--out", "-o", help="Write a reward-eval artifact here (saliency: required, for the PNGs).")] = None,
        seed: Seed = None,
        config: ConfigFile = None,
        sets: Sets = None,
        fmt: Format = "human",
    ) -> None:
        """Evaluate learned rewards: accuracy on a preference set; EPIC distance between two
        rewards on coverage data; symmetric KL between two state-action distributions via a
        discriminator; gradient saliency and feature spread heatmaps along an episode; learned
        and true returns of rollouts (does the reward prefer PREF over GT?). EPIC and KL
        settings are the `epic` and `kl` sections: --set kl.hidden=64,64. `reward-table`
        reports the artifacts as a table.

        Example: hrirobust reward-eval returns --reward runs/reward --trajectories runs/pref-policy
        --trajectories runs/gt-policy --episodes 100 --out runs/eval/returns
        """
        from hrirobust.core.config import resolve_config
        from hrirobust.reward.eval import EvalConfig, run_eval

        fmt = check_format(fmt)
        install_progress(fmt)
        cfg = resolve_config(EvalConfig, config, sets or [], episodes=episodes, split=split,
                             episode=episode, seed=seed)
        result = run_eval(mode, cfg, rewards=reward or [], prefs=prefs, coverage=coverage or [],
                          trajectories=trajectories or [], out=out)
        emit(result, fmt, title=f"reward-eval {mode}")

    @app.command("reward-table", rich_help_panel="Preference learning", short_help="Tabulate reward-eval artifacts as thesis Table 3.1.")
    def reward_table(
        eval_dirs: Annotated[list[Path], Opt("--eval", help="reward-eval artifacts, or folders of them (repeatable).")],
        out: Annotated[Optional[Path], Opt("--out", "-o", help="Also write the markdown to this file.")] = None,
        per_seed: Annotated[bool, Opt("--per-seed", help="One row per reward (NAME-s0, NAME-s1, ...) instead of "
                                                         "mean ± std over the seeds.")] = False,
        plot: Annotated[Optional[Path], Opt("--plot", help="Also draw the rows as thesis Fig. 3.12 (test accuracy, "
                                                           "PREF's true return and success) to this .png.")] = None,
        fmt: Format = "human",
    ) -> None:
        """A Table 3.1-shaped markdown report of reward-eval artifacts: per learned reward, its
        accuracy, feature view and teacher, the learned and true returns and success of PREF and
        GT, EPIC distances to the true reward and the symmetric KL; thesis Table 3.1 below. Then
        each reward's preference set (training pairs, the share the teacher labelled against the
        oracle: thesis Table 3.5) and EPIC between learned rewards where reward-eval epic compared
        two (Table 3.7).

        Example: hrirobust reward-table --eval runs/causal-confusion/eval --out runs/causal-confusion/table.md
        """
        from hrirobust.core.errors import UsageError
        from hrirobust.reward.report import write_table

        fmt = check_format(fmt)
        if plot is not None and plot.suffix.lower() != ".png":
            raise UsageError(f"--plot {plot}: give a .png path")
        text = write_table(eval_dirs, out, per_seed, plot)
        if fmt == "json":
            emit({"out": str(out) if out else None, "plot": str(plot) if plot else None, "table": text}, fmt)
        else:
            typer.echo(text, nl=False)

    @app.command("reward-iterate", rich_help_panel="Preference learning", short_help="Iterate preferences, reward and policy (thesis §3.6).")
    def reward_iterate(
        out: Out,
        prefs: Annotated[Path, Opt("--prefs", help="The offline preference set (prefs-generate).")],
        reward: Annotated[Path, Opt("--reward", help="Reward fitted to it (reward-fit), the starting point.")],
        policy: Annotated[Path, Opt("--policy", help="Policy optimised for that reward (policy-train --reward).")],
        rounds: Annotated[Optional[int], Opt("--rounds", help="Rounds (thesis: 50).")] = None,
        new: Annotated[Optional[int], Opt("--new", help="Trajectories sampled from the latest policy per round (thesis: 10).")] = None,
        reward_epochs: Annotated[Optional[int], Opt("--reward-epochs", help="Reward fine-tuning epochs per round (thesis: 10).")] = None,
        policy_iterations: Annotated[Optional[int], Opt("--policy-iterations", help="Learner iterations per round (thesis: 100).")] = None,
        algo: Annotated[Optional[str], Opt("--algo", help="The policy's learner, ppo or sac (default: that of --policy, which it must match).")] = None,
        acquisition: Annotated[Optional[str], Opt("--acquisition", help="all (every new pair, thesis) or disagreement (ensemble).")] = None,
        schedule: Annotated[Optional[str], Opt("--schedule", help="Reward fine-tuning schedule: batched (default) or thesis.")] = None,
        seed: Seed = None,
        fmt: Format = "human",
    ) -> None:
        """Iterative preference learning (thesis §3.6, Fig. 3.15): each round samples trajectories
        from the latest policy, labels all their pairs with the training trajectories and among
        themselves, fine-tunes the reward (warm start) and the policy (warm start), and records
        test error, true return and success. Writes OUT/round-K/{reward,policy} and the summary
        artifact OUT/summary (rounds.csv, rounds.png), rewritten after every round, so a stopped
        run keeps the rounds it finished (metric rounds_done).
        OUT/round-K/state holds what the next round needs (the round's new trajectories and
        labelled pairs, the generator's state): rerunning the same command after a kill resumes
        from the last finished round and gives the same result as an uninterrupted run; a larger
        --rounds continues a finished run. Other flags or inputs than the run's are refused.

        Example: hrirobust reward-iterate --prefs runs/cc/prefs-oracle --reward runs/cc/reward-full-s0
        --policy runs/cc/pref-full-s0 --rounds 50 --out runs/cc/iterate
        """
        from hrirobust.reward.iterate import IterateConfig, last_round, run_iterate

        fmt = check_format(fmt)
        install_progress(fmt)
        given = {"rounds": rounds, "new": new, "reward_epochs": reward_epochs,
                 "policy_iterations": policy_iterations, "algo": algo, "acquisition": acquisition, "seed": seed}
        cfg = IterateConfig(**{k: v for k, v in given.items() if v is not None})
        resumed = last_round(out)
        records = run_iterate(prefs, reward, policy, cfg, out, schedule)
        emit({"out": str(out), **({} if resumed is None else {"resumed_from_round": resumed}), **{f"round {r['round']}": f"test err {r['test_error']:.3f}, true {r['true_return']:.2f}, "
                                  f"success {r['success']:.2f}" for r in records}}, fmt)
