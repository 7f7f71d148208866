"""``--run``: a shipped model's name or a run folder, one rule for every command.

``--run pretrained`` (the default of ``egopose infer``) and the other names of
:func:`egopose.runs.pretrained.pretrained_names` are the models inside the package, checked file
by file against their registry before use, and ``NAME:VARIANT`` the ablations a model ships
(``pretrained:motion_only``); anything else is a run folder (``./pretrained`` for a folder of
that name). docs/cli.md ("--run").
"""

from __future__ import annotations

from pathlib import Path

from egopose.commands.errors import BadArgument, BadData

__all__ = ["RUN_HELP", "run_folder"]

RUN_HELP = (
    "a shipped model's name (pretrained, pretrained-permissive), a shipped ablation "
    "(pretrained:motion_only, pretrained:shape_only) or a run folder"
)


def run_folder(value: str | Path, *, option: str = "--run") -> Path:
    """The run folder ``value`` names: a shipped model (verified) or an existing folder.

    Raises:
        BadData: a shipped model whose files are missing or damaged (the file is named).
        BadArgument: neither a shipped model nor a folder.
    """
    from egopose.runs.pretrained import PretrainedError, pretrained_names, resolve_run

    try:
        path = resolve_run(value)
    except PretrainedError as exc:
        raise BadData(str(exc)) from exc
    if not path.is_dir():
        names = ", ".join(pretrained_names()) or "none shipped"
        raise BadArgument(
            f"{option} {value}: not a run folder nor a shipped model (shipped: {names})"
        )
    return path
