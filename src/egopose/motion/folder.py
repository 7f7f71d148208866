"""Writing generated motion as a BVH folder that reads like the shared mocap folders.

Each folder gets a ``MANIFEST.tsv`` with the columns of ``../shared/data/*/MANIFEST.tsv`` (file,
subject, trial, frames, fps, duration_s, joints, description, sha256), so ``egopose synth
--source bvh:DIR`` knows which subject each file belongs to (one per procedural seed).
"""

from __future__ import annotations

import csv
import hashlib
import io
from collections.abc import Sequence
from pathlib import Path

from egopose.atomic import atomic_open
from egopose.skeleton.bvh_writer import write_bvh
from egopose.skeleton.types import Motion

__all__ = ["MANIFEST_COLUMNS", "write_motion_folder"]

MANIFEST_COLUMNS = (
    "file",
    "subject",
    "trial",
    "frames",
    "fps",
    "duration_s",
    "joints",
    "description",
    "sha256",
)


def write_motion_folder(
    motions: Sequence[Motion], folder: str | Path, names: Sequence[str], subjects: Sequence[str]
) -> list[Path]:
    """Write ``motions`` as ``folder/<name>`` BVH files plus ``folder/MANIFEST.tsv``.

    Args:
        motions: the motions.
        folder: created if missing.
        names: a file name per motion (``procedural_0000.bvh``).
        subjects: a subject id per motion (``procedural:<seed>``).

    Returns:
        The BVH paths, in order.
    """
    if not len(motions) == len(names) == len(subjects):
        raise ValueError(
            f"motions, names and subjects differ in length: "
            f"{len(motions)}, {len(names)}, {len(subjects)}"
        )
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    paths, rows = [], []
    for k, (motion, name, subject) in enumerate(zip(motions, names, subjects, strict=True)):
        path = folder / name
        write_bvh(motion, path)
        paths.append(path)
        rows.append(
            {
                "file": name,
                "subject": subject,
                "trial": f"{k:04d}",
                "frames": motion.num_frames,
                "fps": f"{motion.fps:.3f}",
                "duration_s": f"{motion.duration_s:.3f}",
                "joints": motion.skeleton.num_joints,
                "description": ", ".join(
                    dict.fromkeys(s["action"] for s in motion.meta.get("segments", ()))
                ),
                "sha256": hashlib.sha256(path.read_bytes()).hexdigest(),
            }
        )
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=MANIFEST_COLUMNS, delimiter="\t", lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    with atomic_open(folder / "MANIFEST.tsv", "w") as fh:
        fh.write(buf.getvalue())
    return paths
