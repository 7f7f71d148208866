"""Per-source frame strides: keep every ``k``-th frame of a source's sequences as a sample.

Design. ``--source-stride NAME=K`` thins out a source of extra training data (a big studio pool
whose consecutive frames at 30 fps are nearly the same pose) so that it costs ``1/K`` of the
rendering, the shape-net mask passes and the memory. The stride is applied when a sequence is
loaded, after the motion is resampled to the dataset's fps and before anything is rendered
(:mod:`egopose.synthesis.sequence`): the loaded sequence has ``L`` frames at the fps, the stored
one keeps frames ``0, K, 2K, ...``, ``ceil(L / K)`` of them (:func:`stride_frames`), each with its
``frame_index`` in the loaded sequence (so ``time_s = frame_index / fps`` stays true).

What stays at the full rate: the motion history image. Its columns are frame-to-frame motion at
the dataset fps (:mod:`egopose.features.motion_history`), so a strided sequence stores all ``L``
columns of the loaded sequence (``mhi`` has ``L`` rows, not ``N``) and a stored frame's motion
window is cut from them ending at its ``frame_index``: the window of stored frame ``j`` is, value
for value, the window of frame ``j·K`` of the unstrided sequence, one second of motion at the
dataset fps. The networks therefore see the same kind of input from every source; a stride only
drops samples. What cannot stay at the full rate are inputs that span several *stored* frames
(the ``stage1_rnn`` clips, pd-egopose's clips of windows, HeadOnly's window of camera poses):
consecutive stored frames of a strided sequence are ``K`` frames apart, so those tasks train on
the unstrided sequences only (``open_training_data(full_rate_only=True)``).

Only train-only sources may be strided (the builder refuses others): test and validation frames
are then always full-rate sequences, which every predictor, the streaming estimator included,
can run over in order.

The stride is a property of each sequence (``SequenceSource.stride``), recorded in its manifest
record and ``meta_json`` (``stride``, ``loaded_frames``) and part of its ``config_hash`` when it is
not 1 (so an unstrided sequence keeps the hash it had before strides existed, and changing a
stride rebuilds exactly that source). The sequence ids do not change.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence

import numpy as np

from egopose.synthesis.sources import SequenceSource, SourceSpec, ids_of_sources

__all__ = [
    "apply_strides",
    "parse_source_strides",
    "stored_frames",
    "stride_frames",
    "stride_indices",
]


def parse_source_strides(texts: Sequence[str]) -> dict[str, int]:
    """``["bandai_namco_2=4", "hdm05=2"]`` → ``{"bandai_namco_2": 4, "hdm05": 2}``.

    Raises:
        ValueError: naming the bad value (no ``=``, an empty name, a stride that is not an integer
            >= 1, a name given twice).
    """
    out: dict[str, int] = {}
    for text in texts:
        name, sep, value = text.partition("=")
        name = name.strip()
        if not sep or not name:
            raise ValueError(f"--source-stride {text!r}: want NAME=K, e.g. bandai_namco_2=4")
        try:
            stride = int(value)
        except ValueError:
            raise ValueError(f"--source-stride {text!r}: K must be an integer") from None
        if stride < 1:
            raise ValueError(f"--source-stride {text!r}: K must be >= 1, got {stride}")
        if name in out:
            raise ValueError(f"--source-stride {text!r}: {name} is given twice")
        out[name] = stride
    return out


def stride_frames(loaded: int, stride: int) -> int:
    """Frames kept of a ``loaded``-frame sequence at ``stride``: ``ceil(loaded / stride)``.

    Example:
        >>> stride_frames(10, 1), stride_frames(10, 2), stride_frames(11, 2), stride_frames(3, 4)
        (10, 5, 6, 1)
    """
    if stride < 1 or loaded < 0:
        raise ValueError(f"want loaded >= 0 and stride >= 1, got {loaded}, {stride}")
    return -(-int(loaded) // int(stride))


def stride_indices(loaded: int, stride: int) -> np.ndarray:
    """The frames of the loaded sequence that are kept: ``0, stride, 2·stride, ...`` (int64)."""
    if stride < 1 or loaded < 0:
        raise ValueError(f"want loaded >= 0 and stride >= 1, got {loaded}, {stride}")
    return np.arange(0, int(loaded), int(stride), dtype=np.int64)


def stored_frames(src: SequenceSource, max_frames: int | None) -> int:
    """A sequence's stored frames as discovery estimates them: its ``estimated_frames`` capped at
    ``max_frames`` (``--max-frames-per-sequence`` caps the loaded sequence), then strided."""
    loaded = src.estimated_frames if max_frames is None else min(src.estimated_frames, max_frames)
    return stride_frames(loaded, src.stride)


def apply_strides(
    sequences: Sequence[SequenceSource],
    strides: Mapping[str, int],
    specs: Sequence[SourceSpec],
    train_only: Sequence[str],
) -> list[SequenceSource]:
    """``sequences`` with ``stride`` set from ``strides`` (source name → stride, names as
    ``--train-only`` takes them), variants included.

    Raises:
        ValueError: an unknown source name, or a stride other than 1 on a source that is not in
            ``train_only`` (test and validation frames must be full-rate sequences).
    """
    if not strides:
        return list(sequences)
    records = [dataclasses.asdict(s) for s in sequences]
    of_id: dict[str, int] = {}
    pinned = set(ids_of_sources(list(train_only), specs, records)) if train_only else set()
    for name, stride in strides.items():
        ids = ids_of_sources([name], specs, records)
        if stride != 1 and not set(ids) <= pinned:
            raise ValueError(
                f"--source-stride {name}={stride}: {name} is not a --train-only source (only "
                "extra training data may be strided: test and validation frames stay full-rate)"
            )
        of_id.update({i: int(stride) for i in ids})
    return [dataclasses.replace(s, stride=of_id.get(s.id, 1)) for s in sequences]
