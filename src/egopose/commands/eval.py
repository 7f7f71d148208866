"""``egopose eval``: score trained runs and the constant baselines (docs/evaluation.md).

Every method is scored on the same frames by the same code (:mod:`egopose.evaluation`); the
command prints the paper's Table 1 and writes ``results.json`` (stable schema), ``results.md`` and
the figures into ``--out``.
"""

from __future__ import annotations

from pathlib import Path

import typer

from egopose.commands.options import Sources, SplitMethod, TrainOnly, dataset_view

__all__ = ["BASELINES", "eval_command", "register"]

BASELINES = ("AllStand", "AllSit")


def register(app: typer.Typer) -> None:
    app.command(
        "eval",
        context_settings={"allow_extra_args": True, "ignore_unknown_options": False},
    )(eval_command)


def _parse_run(text: str) -> tuple[str | None, Path]:
    """``RUN_DIR`` or ``NAME=RUN_DIR``."""
    if "=" in text and not Path(text).exists():
        name, path = text.split("=", 1)
        if not name:
            raise typer.BadParameter(f"{text!r}: empty method name", param_hint="--runs")
        return name, Path(path)
    return None, Path(text)


def eval_command(
    ctx: typer.Context,
    data: list[Path] = typer.Option(
        ..., "--data", help="Synthetic dataset folder (repeat for shard folders)."
    ),
    runs: list[str] = typer.Option(
        [],
        "--runs",
        help="Trained stage1/stage2 or baseline (xr_egopose, pd_egopose, head_only) run folders, "
        "as RUN_DIR or NAME=RUN_DIR (several may follow one --runs).",
    ),
    out: Path = typer.Option(..., "--out", help="Output folder (results.json, results.md, PNGs)."),
    split: str = typer.Option("test", "--split", help="test, or all (every sequence)."),
    split_method: SplitMethod = None,
    train_only: TrainOnly = None,
    sources: Sources = None,
    max_frames: int | None = typer.Option(
        None, "--max-frames", help="Score at most N frames, evenly spaced over the split."
    ),
    baselines: str = typer.Option(
        ",".join(BASELINES), "--baselines", help="Constant baselines (comma list; '' for none)."
    ),
    batch_size: int = typer.Option(64, "--batch-size", help="Frames per forward pass."),
    figure_frames: int = typer.Option(
        6, "--figure-frames", help="Frames in the qualitative strip (0: none)."
    ),
    seed: int = typer.Option(0, "--seed", help="Seeds the choice of the qualitative frames."),
    progress: bool = typer.Option(True, "--progress/--no-progress", help="Show progress bars."),
) -> None:
    """Score runs and baselines on a dataset; print the paper's table, write results and figures."""
    from egopose.baselines import BASELINE_STAGES, load_baseline
    from egopose.data import SyntheticDataset
    from egopose.data.reader import DatasetError
    from egopose.evaluation.figures import write_figures
    from egopose.evaluation.predictors import RunPredictor, all_sit, all_stand, evenly_spaced
    from egopose.evaluation.table import evaluate, format_table, paper_order, write_results
    from egopose.training.checkpoint import CheckpointError, read_run_config

    run_args = [*runs, *ctx.args]
    bad_opts = [a for a in ctx.args if a.startswith("-")]
    if bad_opts:
        raise typer.BadParameter(f"unknown options {bad_opts}")
    if split not in ("test", "all"):
        raise typer.BadParameter(f"{split!r}: want test or all", param_hint="--split")
    if max_frames is not None and max_frames < 1:
        raise typer.BadParameter(f"{max_frames}: want >= 1", param_hint="--max-frames")
    if batch_size < 1:
        raise typer.BadParameter(f"{batch_size}: want >= 1", param_hint="--batch-size")
    wanted = [b.strip() for b in baselines.split(",") if b.strip()]
    unknown = sorted(set(wanted) - set(BASELINES))
    if unknown:
        raise typer.BadParameter(
            f"{unknown}: known baselines are {', '.join(BASELINES)}", param_hint="--baselines"
        )
    for root in data:
        if not root.is_dir():
            raise typer.BadParameter(f"{root} is not a folder", param_hint="--data")
    parsed = [_parse_run(r) for r in run_args]
    for _, path in parsed:
        if not path.is_dir():
            raise typer.BadParameter(f"{path} is not a run folder", param_hint="--runs")
    if not parsed and not wanted:
        raise typer.BadParameter("nothing to score: give --runs and/or --baselines")
    try:
        view = dataset_view(split_method, train_only, sources)
        dataset = SyntheticDataset([str(r) for r in data], split, fields=(), **view)
        if len(dataset) == 0:
            raise ValueError(f"the {split} side of {', '.join(map(str, data))} has no frames")
        masks: dict = {}  # shape-net masks, shared by runs on the same shape run
        predictors: list = [
            load_baseline(path, name=name)
            if read_run_config(path).get("stage") in BASELINE_STAGES
            else RunPredictor(
                path, name=name, batch_size=batch_size, progress=progress, mask_cache=masks
            )
            for name, path in parsed
        ]
        if wanted:
            train = SyntheticDataset([str(r) for r in data], "train", fields=(), **view)
            makers = {"AllStand": all_stand, "AllSit": all_sit}
            predictors += [makers[b](train) for b in wanted]
        scored = {rec["id"] for rec in dataset.records}
        for _, path in parsed:
            seen = scored & set(read_run_config(path).get("dataset", {}).get("train_sequences", []))
            if seen:
                typer.echo(
                    f"warning: {path} was trained on {len(seen)} of the {len(scored)} scored "
                    f"sequences (e.g. {sorted(seen)[0]}): its numbers are not held-out numbers",
                    err=True,
                )
        predictors = [predictors[k] for k in paper_order([p.name for p in predictors])]
        indices = evenly_spaced(len(dataset), max_frames)
        results, gt, predictions = evaluate(dataset, indices, predictors, progress=progress)
        figures = write_figures(
            out, results, dataset, indices, gt, predictions, qualitative_frames=figure_frames,
            seed=seed,
        )  # fmt: skip
        json_path, md_path = write_results(out, results, figures)
    except (CheckpointError, DatasetError, ValueError) as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(1) from None
    typer.echo(
        f"{results['n_frames']} frames of the {split} split of {', '.join(map(str, data))} "
        "(keypoints in cm, head angles in degrees; mean (std)):"
    )
    typer.echo(format_table(results))
    typer.echo(f"wrote {json_path}, {md_path}")
    for f in figures:
        typer.echo(f"figure {f}")
