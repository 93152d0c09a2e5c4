"""`hrirobust palm-train`, `palm-adapt`, `palm-eval`, `palm-table` and `palm-plot`: PALM robots
and their baselines on a population of synthetic humans (thesis ch. 5)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Optional

import typer

from hrirobust.cli.options import ConfigFile, Format, Out, OutFile, Seed, Sets
from hrirobust.cli.output import check_format, console, emit, emit_rows, install_progress

ORDER = 45

Opt = typer.Option
ModelDir = Annotated[Path, Opt("--model", help="PALM model artifact (palm-train or palm-adapt --out).", show_default=False)]


def _suffix(out: Path, allowed: tuple[str, ...]) -> str:
    from hrirobust.core.errors import UsageError

    s = out.suffix.lower()
    if s not in allowed:
        raise UsageError(f"--out {out}: give a file name ending in {' or '.join(allowed)}")
    return s


def register(app: typer.Typer) -> None:
    @app.command("palm-train", rich_help_panel="PALM", short_help="Train a robot on a population's training humans.")
    def palm_train(
        out: Out,
        population: Annotated[Optional[Path], Opt("--population", help="Population artifact (human-cooptimize --out); training humans come from its --split.")] = None,
        method: Annotated[Optional[str], Opt("--method", help="palm, mlp, rnn, rma-param, rma-onehot, lili or rili.")] = None,
        ablation: Annotated[Optional[str], Opt("--ablation", help="PALM ablation: none, no-pred, no-kl or frozen.")] = None,
        steps: Annotated[Optional[int], Opt("--steps", help="PPO environment steps (default 300000).")] = None,
        num_envs: Annotated[Optional[int], Opt("--num-envs", help="Envs in the one vector env of all training humans (default 32).")] = None,
        split: Annotated[Optional[str], Opt("--split", help="Population split(s) of the training humans, comma-separated (default train).")] = None,
        seed: Seed = None,
        seeds: Annotated[Optional[str], Opt("--seeds", help="Train one robot per seed (comma-separated, e.g. 0,1,2) in one process, batched where the method has a stacked step (palm and its ablations, rnn): each the robot --seed trains alone. --out then holds {seed}, e.g. runs/palm/palm-s{seed}.", show_default=False)] = None,
        batch_members: Annotated[Optional[int], Opt("--batch-members", help="With --seeds: robots trained together at a time (default: all).")] = None,
        config: ConfigFile = None,
        sets: Sets = None,
        fmt: Format = "human",
    ) -> None:
        """Train a robot on a population's training humans, one drawn per episode and row of one
        vector env (thesis Alg. 3): PPO plus behaviour cloning towards each human's co-optimised
        expert robot plus, for PALM, the prediction loss of the human's next action (eq. 5.2).
        Writes a "palm-model" artifact (policy with its encoder and decoder, config, curves);
        with --seeds one per seed, trained together by population-batched PPO.

        Example: hrirobust palm-train --population runs/reacher-pop --method palm --steps 300000
        --seed 0 --out runs/palm/palm-s0

        Example: hrirobust palm-train --population runs/reacher-pop --method palm --seeds 0,1,2
        --out 'runs/palm/palm-s{seed}'
        """
        from hrirobust.core.config import resolve_config
        from hrirobust.core.errors import UsageError
        from hrirobust.palm.train import PalmConfig, train_palm

        fmt = check_format(fmt)
        install_progress(fmt)
        cfg = resolve_config(PalmConfig, config, sets or [], population=None if population is None else str(population),
                             method=method, ablation=ablation, split=split, seed=seed,
                             **{"ppo.total_steps": steps, "ppo.num_envs": num_envs})
        if not cfg.population:
            raise UsageError("--population is required: give a population artifact (human-cooptimize --out)")
        if seeds is None:
            if batch_members is not None:
                raise UsageError("--batch-members applies to --seeds; give the seeds, e.g. --seeds 0,1,2")
            res = train_palm(cfg, out)
            res.pop("policy", None)
            emit(res, fmt, title="palm-train")
            return
        if seed is not None:
            raise UsageError("give --seed or --seeds, not both")
        from hrirobust.cli._preflight import parse_seeds, seed_outputs
        from hrirobust.palm.train import train_palm_seeds

        seed_list = parse_seeds(seeds)
        rows = train_palm_seeds(cfg, seed_list, seed_outputs(out, seed_list), batch_members)
        for r in rows:
            r.pop("policy", None)
        emit_rows(rows, fmt, title="palm-train")

    @app.command("palm-adapt", rich_help_panel="PALM", short_help="Adapt a PALM robot to a new human at test time.")
    def palm_adapt(
        out: Out,
        model: ModelDir,
        human: Annotated[str, Opt("--human", help="The new human, POPULATION_DIR#member.", show_default=False)],
        episodes: Annotated[int, Opt("--episodes", help="Episodes with the new human (N_adapt).")] = 25,
        steps: Annotated[int, Opt("--steps", help="Gradient steps on L_pred tried (1-5); the lowest held-out loss is kept.")] = 5,
        lr: Annotated[float, Opt("--lr", help="Learning rate of the adaptation steps.")] = 1e-4,
        anchor: Annotated[float, Opt("--anchor", help="Weight of |mu - mu_before|^2 added to L_pred (0: Alg. 4 as the thesis gives it).")] = 0.0,
        seed: Seed = None,
        fmt: Format = "human",
    ) -> None:
        """Adapt a PALM robot to a new human at test time (thesis Alg. 4): roll out with the human,
        then take gradient steps on the prediction loss of the encoder and decoder only, keeping
        the step with the lowest loss on held-out episodes. Writes the adapted "palm-model".
        Not available for LILI and RILI (they need rewards at test time).

        Example: hrirobust palm-adapt --model runs/palm/palm-s0 --human runs/reacher-pop#test0
        --episodes 25 --steps 5 --out runs/palm/palm-s0-test0
        """
        from hrirobust.palm.evaluate import AdaptConfig, adapt_model

        fmt = check_format(fmt)
        cfg = AdaptConfig(episodes=episodes, steps=steps, lr=lr, anchor=anchor, seed=seed or 0)
        report = adapt_model(model, human, cfg, out)
        emit({"out": str(out), **{k: v for k, v in report.items() if k != "heldout_loss"},
              "heldout_loss": min(report["heldout_loss"])}, fmt, title="palm-adapt")

    @app.command("palm-eval", rich_help_panel="PALM", short_help="Evaluate a robot's normalised reward per human.")
    def palm_eval(
        out: OutFile,
        model: ModelDir,
        population: Annotated[Path, Opt("--population", help="Population artifact whose --split humans the robot is evaluated with.", show_default=False)],
        split: Annotated[str, Opt("--split", help="test (out of distribution) or train (in distribution).")] = "test",
        adapt: Annotated[bool, Opt("--adapt/--no-adapt", help="Adapt to each human first (palm-adapt's algorithm).")] = False,
        episodes: Annotated[int, Opt("--episodes", help="Evaluation episodes per human.")] = 20,
        adapt_episodes: Annotated[int, Opt("--adapt-episodes", help="Adaptation episodes per human (with --adapt).")] = 25,
        adapt_steps: Annotated[int, Opt("--adapt-steps", help="Adaptation gradient steps tried (with --adapt).")] = 5,
        adapt_lr: Annotated[float, Opt("--adapt-lr", help="Adaptation learning rate (with --adapt).")] = 1e-4,
        adapt_anchor: Annotated[float, Opt("--adapt-anchor", help="Adaptation anchor weight (with --adapt; palm-adapt --anchor); labels the rows palm+adapt+anchor.")] = 0.0,
        deterministic: Annotated[bool, Opt("--deterministic/--sample", help="Mean actions of robots and humans, or sampled ones (itch's co-optimised pairs scratch with sampled actions).")] = True,
        label: Annotated[Optional[str], Opt("--label", help="The rows' name in palm-table (default: the model's palm-train label, else method[/ablation]); +adapt is appended when adapted.")] = None,
        seed: Seed = None,
        fmt: Format = "human",
    ) -> None:
        """Evaluate a PALM robot (or a baseline) with each human of a population split: return,
        success and the normalised reward (R - R_random) / (R_expert - R_random), the human's
        co-optimised expert being 1 and a uniformly random robot 0, on the same episodes; the
        per-episode latents go into the JSON for palm-plot. Writes FILE.json or FILE.csv.

        Example: hrirobust palm-eval --model runs/palm/palm-s0 --population runs/reacher-pop
        --split test --adapt --out runs/palm/palm-s0-ood.json
        """
        from hrirobust.core.errors import UsageError
        from hrirobust.palm.evaluate import AdaptConfig, evaluate_model
        from hrirobust.palm.report import check_label, write_eval

        fmt = check_format(fmt)
        install_progress(fmt)
        if label is not None:
            check_label(label)
        if episodes < 1:
            raise UsageError(f"--episodes {episodes} must be at least 1")
        _suffix(out, (".json", ".csv"))
        acfg = (AdaptConfig(episodes=adapt_episodes, steps=adapt_steps, lr=adapt_lr, anchor=adapt_anchor, seed=seed or 0)
                if adapt else None)
        doc = evaluate_model(model, population, split, episodes, seed or 0, acfg, deterministic, label)
        write_eval(out, doc)
        weak = doc["summary"]["experts_below_gate"]
        if weak:
            from hrirobust.palm.evaluate import EXPERT_GATE

            console(stderr=True).print(
                f"palm-eval: {weak} of {doc['summary']['members']} members' experts succeed in fewer than "
                f"{EXPERT_GATE:.0%} of their episodes (rows with expert_gate false): their normalised reward "
                "measures against a weak expert; co-optimise them longer (human-cooptimize --min-success 0.95)",
                markup=False, highlight=False)
        emit({"out": str(out), "label": doc["label"], "split": split, **doc["summary"]}, fmt, title="palm-eval")

    @app.command("palm-table", rich_help_panel="PALM", short_help="Tabulate palm-eval results as thesis Table 5.1.")
    def palm_table(
        out: OutFile,
        evals: Annotated[Optional[list[Path]], Opt("--eval", help="palm-eval JSON files or folders of them (repeat; train and test splits, every seed).", show_default=False)] = None,
        title: Annotated[str, Opt("--title", help="Column title of the table (the task).")] = "normalised reward",
        ordering: Annotated[Optional[list[str]], Opt("--ordering", help="BETTER>WORSE (repeat, quoted): an ordering of two row labels to test over seeds beside the thesis' (e.g. 'palm-thesis>mlp').")] = None,
        column: Annotated[Optional[list[str]], Opt("--column", help="NAME=PATH (repeat, instead of --eval): one task per column, Table 5.1's layout over tasks (OOD per method and column, the orderings per column, the thesis' table below).", show_default=False)] = None,
        fmt: Format = "human",
    ) -> None:
        """Tabulate palm-eval results in the shape of thesis Table 5.1: per method, the normalised
        reward in and out of distribution as mean +- std over seeds (each seed's value being its
        mean over humans), with success beside it, then the thesis' orderings (PALM above each
        other method, adaptation above PALM) tested over seeds: paired t-test and sign-flip test.
        Writes FILE.md or FILE.json ({"rows": [...], "orderings": [...]}). With --column NAME=PATH
        (repeated) instead of --eval: Table 5.1's own layout, one column per task (the OOD value
        per method, the orderings per task, thesis Table 5.1 below).

        Example: hrirobust palm-table --eval runs/palm/palm-s0-id.json
        --eval runs/palm/palm-s0-ood.json --out runs/palm/table.md;
        hrirobust palm-table --column reacher=runs/palm-reacher/eval --column 'itch D1=runs/palm-itch/eval'
        --out table51.md
        """
        from hrirobust.core.artifacts import atomic_file
        from hrirobust.core.errors import UsageError
        from hrirobust.palm.report import (
            columns_markdown,
            columns_table,
            ordering_rows,
            orderings_markdown,
            parse_columns,
            parse_orderings,
            read_evals,
            table_markdown,
            table_rows,
        )

        fmt = check_format(fmt)
        if bool(column) == bool(evals):
            raise UsageError("palm-table: give --eval (one task) or --column NAME=PATH (one per task), not both "
                             "or neither")
        if column:
            if ordering:
                raise UsageError("--ordering is for one task (--eval); --column tests the thesis' orderings per task")
            cols = [(name, read_evals(paths)) for name, paths in parse_columns(column)]
            suffix = _suffix(out, (".md", ".json"))
            table = columns_table(cols)
            with atomic_file(out) as f:
                f.write(columns_markdown(table) if suffix == ".md" else json.dumps(table, indent=1) + "\n")
            emit_rows([{"method": r["method"], **{n: "-" if r[n] is None else f"{r[n]['mean']:.2f} ± {r[n]['std']:.2f}"
                                                   for n in table["columns"]}} for r in table["rows"]],
                      fmt, title="palm-table")
            return
        extra = parse_orderings(ordering)
        docs = read_evals(evals)
        suffix = _suffix(out, (".md", ".json"))
        rows, orderings = table_rows(docs), ordering_rows(docs, extra)
        weak = {(d["split"], m["member"]) for d in docs for m in d["members"] if m.get("expert_gate") is False}
        note = (f"\n{len(weak)} humans' experts succeed in fewer than 95% of their episodes (palm-eval's expert_gate): "
                "their normalised reward measures against a weak expert.\n" if weak else "")
        with atomic_file(out) as f:
            if suffix == ".md":
                f.write(table_markdown(rows, title) + ("\n" + orderings_markdown(orderings) if orderings else "") + note)
            else:
                f.write(json.dumps({"rows": rows, "orderings": orderings}, indent=1) + "\n")
        emit_rows(rows, fmt, title="palm-table")

    @app.command("palm-plot", rich_help_panel="PALM", short_help="Draw a model's latent space (a 2-D PCA).")
    def palm_plot(
        out: OutFile,
        evals: Annotated[list[Path], Opt("--eval", help="palm-eval JSON files of one model (its train and test splits).", show_default=False)],
        title: Annotated[str, Opt("--title", help="Plot title.")] = "",
        fmt: Format = "human",
    ) -> None:
        """Draw a model's latent space: a 2-D PCA of each episode's mean encoding, coloured by the
        human's hidden parameter (alpha_H on the reacher, the itch position on itch), held-out
        humans as crosses (thesis Figs. 5.6-5.8). Writes a PNG.

        Example: hrirobust palm-plot --eval runs/palm/palm-s0-id.json
        --eval runs/palm/palm-s0-ood.json --out runs/palm/palm-latent.png
        """
        from hrirobust.palm.plots import plot_latents
        from hrirobust.palm.report import read_evals

        fmt = check_format(fmt)
        docs = read_evals(evals)
        _suffix(out, (".png",))
        rows = [r for d in docs for r in d["members"]]
        plot_latents(rows, out, title or docs[0].get("label", ""))
        emit({"out": str(out), "episodes": sum(len(r.get("latents", [])) for r in rows)}, fmt, title="palm-plot")
