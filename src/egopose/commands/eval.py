"""``egopose eval``: score trained runs and the constant baselines (docs/evaluation.md).

Every method is scored on the same frames by the same code (:mod:`egopose.evaluation`); the
command prints the paper's Table 1, then the temporal table (acceleration error, jitter), and writes
``results.json`` (stable schema), ``results.md`` and the figures into ``--out``. Table 1 scores
the networks' raw per-frame estimates; ``--smooth`` adds every run once more, as
``NAME+smooth``, through the smoother ``egopose infer`` uses
(:mod:`egopose.runtime.smoothed_predictor`).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Literal

import typer
from typer import _click as click

from egopose.commands.errors import BadArgument, BadData
from egopose.commands.options import Data, Sources, SplitMethod, TrainOnly, dataset_view
from egopose.commands.outputs import check_output_dir, write_failures
from egopose.commands.run_arg import run_folder

if TYPE_CHECKING:
    from egopose.evaluation.prediction import Predictor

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
            raise BadArgument(f"--runs {text!r}: empty method name")
        return name, Path(path)
    return None, Path(text)


def eval_command(
    # typer passes its (vendored) click Context; ``typer.Context`` only marks the parameter and
    # is not the class of the object passed, which the test suite's type-check hook refuses.
    ctx: click.Context,
    data: Data,
    runs: list[str] = typer.Option(
        [],
        "--runs",
        help="Trained stage1/stage2 or baseline (xr_egopose, pd_egopose, head_only) run folders "
        "or shipped models (pretrained), as RUN or NAME=RUN (several may follow one --runs).",
    ),
    out: Path = typer.Option(..., "--out", help="Output folder (results.json, results.md, PNGs)."),
    subset: Literal["test", "all"] = typer.Option(
        "test", "--subset", help="The part scored: the test side of the split, or every sequence."
    ),
    split_method: SplitMethod = None,
    train_only: TrainOnly = None,
    sources: Sources = None,
    max_frames: int | None = typer.Option(
        None, "--max-frames", help="Score at most N frames, evenly spaced over the subset."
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
    smooth: bool = typer.Option(
        False,
        "--smooth/--no-smooth",
        help="Also score every run through egopose infer's smoother (NAME+smooth).",
    ),
) -> None:
    """Score runs and baselines on a dataset; print the paper's table, write results and figures."""
    check_output_dir(out)
    from egopose.baselines import BASELINE_STAGES, load_baseline
    from egopose.data import SyntheticDataset
    from egopose.data.manifest import DatasetError
    from egopose.evaluation.constant import all_sit, all_stand
    from egopose.evaluation.figures import write_figures
    from egopose.evaluation.prediction import evenly_spaced
    from egopose.evaluation.run_predictor import RunPredictor
    from egopose.evaluation.table import (
        evaluate,
        format_table,
        format_temporal_table,
        paper_order,
        temporal_note,
        write_results,
    )
    from egopose.runs import CheckpointError, read_run_config

    run_args = [*runs, *ctx.args]
    bad_opts = [a for a in ctx.args if a.startswith("-")]
    if bad_opts:
        raise BadArgument(f"unknown options {bad_opts}")
    if max_frames is not None and max_frames < 1:
        raise BadArgument(f"--max-frames must be >= 1, got {max_frames}")
    if batch_size < 1:
        raise BadArgument(f"--batch-size must be >= 1, got {batch_size}")
    wanted = [b.strip() for b in baselines.split(",") if b.strip()]
    unknown = sorted(set(wanted) - set(BASELINES))
    if unknown:
        raise BadArgument(f"--baselines {unknown}: known baselines are {', '.join(BASELINES)}")
    for root in data:
        if not root.is_dir():
            raise BadArgument(f"--data {root}: not a folder")
    parsed = [(name, run_folder(path, option="--runs")) for name, path in map(_parse_run, run_args)]
    if not parsed and not wanted:
        raise BadArgument("nothing to score: give --runs and/or --baselines")
    try:
        view = dataset_view(split_method, train_only, sources)
        dataset = SyntheticDataset([str(r) for r in data], subset, fields=(), **view)
        if len(dataset) == 0:
            raise ValueError(f"the {subset} side of {', '.join(map(str, data))} has no frames")
        masks: dict = {}  # shape-net masks, shared by runs on the same shape run
        predictors: list[Predictor] = [
            load_baseline(path, name=name)
            if read_run_config(path).stage in BASELINE_STAGES
            else RunPredictor(
                path, name=name, batch_size=batch_size, progress=progress, mask_cache=masks
            )
            for name, path in parsed
        ]
        if smooth:
            predictors = _with_smoothed(predictors)
        if wanted:
            train = SyntheticDataset([str(r) for r in data], "train", fields=(), **view)
            makers: dict[str, Callable[[SyntheticDataset], Predictor]] = {
                "AllStand": all_stand,
                "AllSit": all_sit,
            }
            predictors += [makers[b](train) for b in wanted]
        scored = {rec["id"] for rec in dataset.records}
        for _, path in parsed:
            run_config = read_run_config(path)
            if not run_config.finished:
                assert run_config.train is not None
                typer.echo(
                    f"warning: {path} stopped at step {run_config.step} of "
                    f"{run_config.train.max_steps} (an interrupted training; rerun its "
                    "'egopose train' command to finish it)",
                    err=True,
                )
            record = run_config.dataset
            seen = scored & set(record.train_sequences if record is not None else ())
            if seen:
                typer.echo(
                    f"warning: {path} was trained on {len(seen)} of the {len(scored)} scored "
                    f"sequences (e.g. {sorted(seen)[0]}): its numbers are not held-out numbers",
                    err=True,
                )
        predictors = [predictors[k] for k in paper_order([p.name for p in predictors])]
        indices = evenly_spaced(len(dataset), max_frames)
        results, gt, predictions = evaluate(dataset, indices, predictors, progress=progress)
        with write_failures("the previous results in --out are intact; free space and rerun"):
            figures = write_figures(
                out, results, dataset, indices, gt, predictions, qualitative_frames=figure_frames,
                seed=seed,
            )  # fmt: skip
            json_path, md_path = write_results(out, results, figures)
    except (CheckpointError, DatasetError, ValueError) as exc:
        raise BadData(str(exc)) from exc
    typer.echo(
        f"{results['n_frames']} frames of the {subset} subset of {', '.join(map(str, data))} "
        "(keypoints in cm, head angles in degrees; mean (std)):"
    )
    typer.echo(format_table(results))
    temporal = format_temporal_table(results)
    if temporal:
        typer.echo(temporal_note(results))
        typer.echo(temporal)
    typer.echo(f"wrote {json_path}, {md_path}")
    for f in figures:
        typer.echo(f"figure {f}")


def _with_smoothed(predictors: list[Predictor]) -> list[Predictor]:
    """Every predictor followed by its ``+smooth`` twin (one network pass for both)."""
    from egopose.runtime.smoothed_predictor import MemoPredictor, SmoothedPredictor
    from egopose.runtime.smoothing import SmoothingConfig

    out: list[Predictor] = []
    for p in predictors:
        memo = MemoPredictor(p)
        out += [memo, SmoothedPredictor(memo, SmoothingConfig())]
    return out
