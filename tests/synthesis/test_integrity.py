"""Sequence files verified, not trusted: hashes at build time, damage found and rebuilt on
resume, and write failures (disk full) that leave the previous outputs intact.

Uses the analytic fake backend at 48x48 and a few frames per sequence (seconds in all).
"""

from __future__ import annotations

import errno
import json
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))

from synth_fake_backend import fake_backend  # noqa: E402

from egopose.synthesis import dataset as dataset_module  # noqa: E402
from egopose.synthesis import storage  # noqa: E402
from egopose.synthesis.config import SynthConfig  # noqa: E402
from egopose.synthesis.dataset import SynthError, build_dataset  # noqa: E402
from egopose.synthesis.integrity import check_sequence_file, file_digest  # noqa: E402

CONFIG = SynthConfig(image_size=48, max_frames_per_sequence=6, batch_frames=3, seed=5)


def build(out: Path, n: int = 3):
    return build_dataset([f"procedural:{n}"], out, CONFIG, backend=fake_backend(), progress=False)


def files_of(root: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted((root / "sequences").iterdir())}


def flip_compressed_byte(path: Path, member: str = "labels.npy") -> None:
    """Flip one bit in the middle of ``member``'s compressed data (same size)."""
    with zipfile.ZipFile(path) as zf:
        info = zf.getinfo(member)
    data = bytearray(path.read_bytes())
    name_len = int.from_bytes(data[info.header_offset + 26 : info.header_offset + 28], "little")
    extra_len = int.from_bytes(data[info.header_offset + 28 : info.header_offset + 30], "little")
    start = info.header_offset + 30 + name_len + extra_len
    data[start + info.compress_size // 2] ^= 0x04
    path.write_bytes(bytes(data))


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("ref") / "ds"
    build(out)
    return out


def test_manifest_records_each_files_sha256_and_size(reference: Path) -> None:
    manifest = json.loads((reference / "manifest.json").read_text())
    assert len(manifest["sequences"]) == 3
    for rec in manifest["sequences"]:
        digest, nbytes = file_digest(reference / rec["file"])
        assert (rec["file_sha256"], rec["file_bytes"]) == (digest, nbytes)
        assert len(rec["file_sha256"]) == 64 and rec["file_bytes"] > 1000
        assert check_sequence_file(reference / rec["file"], sha256=digest, frames=6).ok


@pytest.mark.parametrize("with_hash", [True, False], ids=["hash", "no-hash(old dataset)"])
def test_flipped_byte_is_found_and_rebuilt_on_resume(
    tmp_path: Path, reference: Path, with_hash: bool
) -> None:
    out = tmp_path / "ds"
    build(out)
    good = files_of(out)
    assert good == files_of(reference)
    if not with_hash:  # a dataset written before hashes: only the CRC can tell
        manifest = json.loads((out / "manifest.json").read_text())
        for rec in manifest["sequences"]:
            del rec["file_sha256"], rec["file_bytes"]
        (out / "manifest.json").write_text(json.dumps(manifest))
    victim = out / "sequences" / "procedural-00001.npz"
    size = victim.stat().st_size
    flip_compressed_byte(victim)
    assert victim.stat().st_size == size and victim.read_bytes() != good[victim.name]
    again = build(out)
    assert (again.built, again.reused) == (1, 2)
    assert [d["id"] for d in again.damaged] == ["procedural-00001"]
    problem = again.damaged[0]["problem"]
    assert ("sha256" in problem) if with_hash else ("array 'labels' is corrupt" in problem), problem
    assert files_of(out) == good  # rebuilt byte for byte
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest == json.loads((reference / "manifest.json").read_text())


def test_resume_without_a_manifest_checks_the_files_by_crc(tmp_path: Path) -> None:
    """An interrupted run leaves files but no manifest: they are reused only if intact."""
    out = tmp_path / "ds"
    build(out)
    good = files_of(out)
    (out / "manifest.json").unlink()
    flip_compressed_byte(out / "sequences" / "procedural-00002.npz", "rgb_jpeg.npy")
    again = build(out)
    assert (again.built, again.reused) == (1, 2)
    assert files_of(out) == good


@pytest.mark.parametrize(
    "damage, expected",
    [
        ("zero", "empty file (0 bytes)"),
        ("truncate", "bytes, the manifest says"),
        ("flip", "differs from the manifest's"),
        ("delete", "missing"),
        ("garbage", "not a readable .npz"),
    ],
)
def test_check_names_each_kind_of_damage(
    tmp_path: Path, reference: Path, damage: str, expected: str
) -> None:
    path = tmp_path / "seq.npz"
    src = reference / "sequences" / "procedural-00000.npz"
    data = src.read_bytes()
    digest, nbytes = file_digest(src)
    if damage == "zero":
        path.write_bytes(b"")
    elif damage == "truncate":
        path.write_bytes(data[: len(data) // 2])
    elif damage == "flip":
        path.write_bytes(data)
        flip_compressed_byte(path)
    elif damage == "garbage":
        path.write_bytes(b"x" * nbytes)
    check = check_sequence_file(
        path, sha256=None if damage == "garbage" else digest, nbytes=nbytes, frames=6
    )
    assert not check.ok and len(check.problems) == 1
    assert expected in check.problems[0], check.problems


def test_check_finds_wrong_shapes_dtypes_and_frame_counts(tmp_path: Path) -> None:
    path = tmp_path / "seq.npz"
    arrays = {
        name: np.zeros(2, dtype=dtype)
        for name, (dtype, _) in storage.SEQUENCE_ARRAYS.items()
        if name != "meta_json"
    }
    storage.write_sequence(path, arrays, {"num_frames": 2, "image_size": [4, 4]})
    check = check_sequence_file(path, frames=3)
    text = "; ".join(check.problems)
    assert "holds 2 frames, the manifest says 3" in text
    assert "array 'keypoints_body_m' has shape (2,), want (3, 17, 3)" in text
    assert "array 'rgb_offsets' has shape (2,), want (4,)" in text
    assert "no hash recorded" in check.notes


def _no_space(*_args, **_kwargs):
    raise OSError(errno.ENOSPC, "No space left on device")


def test_disk_full_while_writing_a_sequence_names_it_and_keeps_the_rest(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    out = tmp_path / "ds"
    build(out, 2)
    before = files_of(out)
    manifest_before = (out / "manifest.json").read_bytes()

    def half_then_full(fh, _arrays):
        fh.write(b"PK\x03\x04 partial")
        _no_space()

    monkeypatch.setattr(storage, "_write_npz", half_then_full)
    with pytest.raises(SynthError) as info:
        build(out, 3)
    message = str(info.value)
    assert message.startswith(f"{out / 'sequences' / 'procedural-00002.npz'}: could not write: ")
    assert "No space left on device" in message and "previous files are intact" in message
    assert files_of(out) == before  # no temporary left, the old files untouched
    assert (out / "manifest.json").read_bytes() == manifest_before


def test_disk_full_while_writing_the_manifest_keeps_the_old_one(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from egopose.atomic import atomic_open

    out = tmp_path / "ds"
    build(out, 2)
    manifest_before = (out / "manifest.json").read_bytes()

    def full_json(path, data, **_kw):
        with atomic_open(path, "w") as fh:
            fh.write('{"partial": ')
            _no_space()

    monkeypatch.setattr(dataset_module, "write_json_atomic", full_json)
    with pytest.raises(SynthError, match=r"splits\.json: could not write: No space left"):
        build(out, 3)
    assert (out / "manifest.json").read_bytes() == manifest_before
    assert sorted(p.name for p in out.iterdir()) == ["manifest.json", "sequences", "splits.json"]
