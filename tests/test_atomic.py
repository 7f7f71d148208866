"""egopose.atomic.staged_dir: a folder is published whole or not at all."""

from __future__ import annotations

from pathlib import Path

import pytest

from egopose.atomic import staged_dir


def test_staged_dir_publishes_whole_or_keeps_the_old_folder(tmp_path: Path) -> None:
    final = tmp_path / "deep" / "model"
    with staged_dir(final) as tmp:
        (tmp / "a.txt").write_text("one")
        assert not final.exists()  # nothing visible until the block ends
    assert (final / "a.txt").read_text() == "one" and final.stat().st_mode & 0o777 == 0o755
    with pytest.raises(RuntimeError, match="interrupted"), staged_dir(final) as tmp:
        (tmp / "b.txt").write_text("two")
        raise RuntimeError("interrupted")
    assert sorted(p.name for p in final.iterdir()) == ["a.txt"]  # the old one, untouched
    assert sorted(p.name for p in final.parent.iterdir()) == ["model"]  # no leftover
    with staged_dir(final) as tmp:
        (tmp / "c.txt").write_text("three")
    assert sorted(p.name for p in final.iterdir()) == ["c.txt"]  # replaced
