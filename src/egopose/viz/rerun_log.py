"""A Rerun recording (``.rrd``) of an ``egopose infer`` result: the 3D view a person scrubs.

Optional: needs ``rerun-sdk`` >= 0.23 (``pip install 'egopose[viz]'``; tested with 0.41); nothing
else imports it. Open the file with ``rerun out/rec/recording.rrd``. Entities (world +y up,
metres: docs/conventions.md):

* ``world/camera``: the tracked camera (``Transform3D`` of ``T_world_cam``, its axes drawn);
* ``world/skeleton`` and ``world/keypoints``: the repositioned body (bones coloured left / right
  / centre), cleared on frames without a pose;
* ``world/head_f``: the facing vector from the head;
* ``world/path``: the whole camera path (static);
* ``overlay``: the overlay frame (JPEG-compressed) on the same timeline.

The timeline ``time`` is the trajectory clock in seconds (a duration), plus ``tick``.
"""

from __future__ import annotations

import os

import numpy as np

from egopose.skeleton.keypoints import BONES, HEAD, KEYPOINTS, keypoint_index

__all__ = ["RerunRecording"]


def _side(name: str) -> int:
    return 1 if "left" in name else 2 if "right" in name else 0


_COLOURS = np.array([[220, 220, 220], [70, 130, 255], [255, 170, 40]], np.uint8)


class RerunRecording:
    """Log an inference frame by frame into ``path`` (module docstring).

    Raises:
        RuntimeError: ``rerun-sdk`` is not installed (the message says how to install it).
    """

    def __init__(self, path: str | os.PathLike[str], *, application_id: str = "egopose") -> None:
        try:
            import rerun as rr
        except ImportError:
            raise RuntimeError(
                "--rerun needs the rerun-sdk package: pip install 'egopose[viz]'"
            ) from None
        self.rr = rr
        self.path = os.fspath(path)
        self.rec = rr.RecordingStream(application_id)
        self.rec.save(self.path)
        self.rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Y_UP, static=True)
        self.bones = [(keypoint_index(a), keypoint_index(b)) for a, b in BONES]
        self.bone_colours = np.stack(
            [_COLOURS[max(_side(KEYPOINTS[a]), _side(KEYPOINTS[b]))] for a, b in self.bones]
        )
        self._path: list[np.ndarray] = []
        self.frames = 0

    def log_frame(
        self,
        tick: int,
        timestamp_s: float,
        T_world_cam: np.ndarray,
        keypoints_world_m: np.ndarray,
        f_world: np.ndarray | None = None,
        overlay: np.ndarray | None = None,
    ) -> None:
        """One tick: camera pose, world skeleton (NaN: cleared), facing vector, overlay image."""
        rr, rec = self.rr, self.rec
        rec.set_time("tick", sequence=int(tick))
        rec.set_time("time", duration=float(timestamp_s))
        T = np.asarray(T_world_cam, np.float64)
        rec.log("world/camera", rr.Transform3D(translation=T[:3, 3], mat3x3=T[:3, :3]))
        self._path.append(T[:3, 3].copy())
        kp = np.asarray(keypoints_world_m, np.float64)
        if np.all(np.isfinite(kp)):
            strips = [[kp[a], kp[b]] for a, b in self.bones]
            rec.log("world/skeleton", rr.LineStrips3D(strips, colors=self.bone_colours))
            rec.log("world/keypoints", rr.Points3D(kp, radii=0.015))
            if f_world is not None and np.all(np.isfinite(f_world)):
                rec.log(
                    "world/head_f",
                    rr.Arrows3D(origins=[kp[HEAD]], vectors=[0.3 * np.asarray(f_world)]),
                )
        else:
            for entity in ("world/skeleton", "world/keypoints", "world/head_f"):
                rec.log(entity, rr.Clear(recursive=False))
        if overlay is not None:
            rec.log("overlay", rr.Image(np.asarray(overlay, np.uint8)).compress(jpeg_quality=85))
        self.frames += 1

    def close(self) -> str:
        """Log the whole camera path (static), flush, and return the file's path."""
        if self._path:
            self.rec.log("world/path", self.rr.LineStrips3D([np.stack(self._path)]), static=True)
        self.rec.flush()
        self.rec.disconnect()
        return self.path
