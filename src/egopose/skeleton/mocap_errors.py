"""The error class shared by the mocap file readers (BVH, ASF/AMC): ``path:line: message``.

:class:`MocapFileError` is the base; each format has its own subclass
(:class:`~egopose.skeleton.bvh_header.BVHError`, :class:`~egopose.skeleton.asf_reader.AsfAmcError`),
so a caller that reads any mocap file catches the base, one that reads one format its class.
"""

from __future__ import annotations

__all__ = ["MocapFileError"]


class MocapFileError(ValueError):
    """A malformed or unsupported mocap file; the message reads ``path:line: message``
    (``path: message`` when no single line is at fault).

    Attributes:
        source: the file (or the ``source`` name given to a ``parse_*`` function).
        line: the 1-based line at fault, or ``None``.
        message: what is wrong, without the location.
    """

    def __init__(self, source: str, line: int | None, message: str) -> None:
        self.source = source
        self.line = line
        self.message = message
        where = f"{source}:{line}" if line is not None else source
        super().__init__(f"{where}: {message}")
