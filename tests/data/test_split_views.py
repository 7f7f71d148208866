"""Train-only sources and read-time split views (paper protocol: a second studio as extra
training data only, the by-subject split of the same pool, a one-source training view)."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "synthesis"))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "skeleton"))

from acclaim_files import write_actor  # noqa: E402
from synth_fake_backend import fake_backend  # noqa: E402

from egopose.data import DatasetError, SyntheticDataset  # noqa: E402
from egopose.motion import generate_sequence  # noqa: E402
from egopose.motion.folder import write_motion_folder  # noqa: E402
from egopose.synthesis.config import SynthConfig  # noqa: E402
from egopose.synthesis.dataset import SynthError, build_dataset  # noqa: E402
from egopose.synthesis.sources import ids_of_sources, source_name  # noqa: E402
from egopose.synthesis.splits import make_split  # noqa: E402
from egopose.training.data import holdout_subjects  # noqa: E402

CONFIG = SynthConfig(image_size=32, max_frames_per_sequence=6, batch_frames=6, seed=3)


@pytest.fixture(scope="module")
def pools(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("views")
    studio = root / "studio"
    seeds = [100, 101, 102]
    write_motion_folder(
        [generate_sequence(s, 3.0, 30.0) for s in seeds],
        studio,
        [f"take_{s}.bvh" for s in seeds],
        ["actor_a", "actor_a", "actor_b"],
    )
    # Two more studios, as the paper protocol adds Bandai Namco 2 (BVH) and HDM05 (ASF/AMC).
    studio2 = root / "studio2"
    write_motion_folder([generate_sequence(103, 2.0, 30.0)], studio2, ["take.bvh"], ["unknown"])
    acclaim = root / "acclaim"
    write_actor(acclaim, "bd", {"walk_001": 40, "walk_002": 30})
    sources = ["procedural:8", f"bvh:{studio}"]
    extras = [f"bvh:{studio}", f"bvh:{studio2}", f"amc:{acclaim}"]
    out = {"studio": studio}
    for name, kw in {
        "mixed": {},
        "pinned": {"train_only": ["studio"]},
        "alone": {},
        "extra": {"train_only": ["studio"]},
        "many": {
            "train_only": ["studio", "studio2", "acclaim"],
            "source_strides": {"studio2": 2, "acclaim": 3},
        },
        "named": {"split": "by-subject", "test_subjects": ["procedural:1", "acclaim:bd"]},
    }.items():
        build_dataset(
            {
                "alone": ["procedural:8"],
                "extra": [f"bvh:{studio}"],
                "many": ["procedural:8", *extras],
                "named": ["procedural:4", f"amc:{acclaim}"],
            }.get(name, sources),
            root / name,
            CONFIG,
            backend=fake_backend(),
            progress=False,
            **kw,
        )
        out[name] = root / name
    return out


def _ids(ds: SyntheticDataset) -> set[str]:
    return {r["id"] for r in ds.records}


def test_make_split_pins_train_only_ids_and_splits_the_rest_as_without_them() -> None:
    ids = [f"s{i}" for i in range(12)]
    extra = [f"x{i}" for i in range(5)]
    alone = make_split("paper", ids, subjects={}, frames={}, seed=4)
    mixed = make_split("paper", ids + extra, subjects={}, frames={}, seed=4, train_only=extra)
    assert mixed.test == alone.test
    assert set(mixed.train) == set(alone.train) | set(extra)
    assert mixed.train_only == tuple(extra)
    assert type(mixed).from_dict(mixed.to_dict()) == mixed
    for method in ("paper", "by-subject"):  # all extra data: every id on the train side
        only = make_split(method, extra, subjects={}, frames={}, seed=0, train_only=extra)
        assert only.train == tuple(extra) and only.test == () and only.train_only == tuple(extra)


def test_source_names_and_ids() -> None:
    assert source_name("bvh:/data/bandai_namco_1") == "bandai_namco_1"
    assert source_name("procedural:3") == "procedural"
    recs = [
        {"id": "a", "kind": "bvh", "source": "/d/cmu/01/x.bvh"},
        {"id": "b", "kind": "bvh", "source": "/d/bandai/y.bvh"},
        {"id": "c", "kind": "procedural", "source": "procedural:0"},
    ]
    specs = ["bvh:/d/cmu", "bvh:/d/bandai", "procedural:1"]
    assert ids_of_sources(["bandai"], specs, recs) == ["b"]
    assert ids_of_sources(["cmu", "procedural"], specs, recs) == ["a", "c"]
    with pytest.raises(ValueError, match="unknown source 'nope'.*bandai, cmu, procedural"):
        ids_of_sources(["nope"], specs, recs)


def test_train_only_source_at_build_time(pools: dict[str, Path]) -> None:
    pinned = SyntheticDataset(pools["pinned"], "train", fields=())
    test = SyntheticDataset(pools["pinned"], "test", fields=())
    alone = SyntheticDataset(pools["alone"], "test", fields=())
    studio = {i for i in _ids(pinned) if i.startswith("studio-")}
    assert len(studio) == 3 and set(pinned.split.train_only) == studio
    assert not any(i.startswith("studio-") for i in _ids(test))
    # The test side is exactly the test side of the pool without the extra source.
    assert _ids(test) == _ids(alone) and len(test) == len(alone) > 0
    # Several train-only sources, two of them strided (BVH and ASF/AMC): the test side is still
    # exactly the one-source pool's, under the stored split and a by-subject remake alike.
    many = {side: SyntheticDataset(pools["many"], side, fields=()) for side in ("train", "test")}
    extra_ids = {i for i in _ids(many["train"]) if not i.startswith("procedural-")}
    assert {i.split("-")[0] for i in extra_ids} == {"studio", "studio2", "acclaim"}
    assert len(extra_ids) == 3 + 1 + 2 and set(many["train"].split.train_only) == extra_ids
    assert _ids(many["test"]) == _ids(alone) and len(many["test"]) == len(alone)
    assert many["test"].split.frames["test"] == alone.split.frames["test"]
    strides = {r["id"].split("-")[0]: r["stride"] for r in many["train"].records}
    assert strides == {"procedural": 1, "studio": 1, "studio2": 2, "acclaim": 3}
    for method in ("by-subject", "paper"):
        te = SyntheticDataset(pools["many"], "test", fields=(), split_method=method)
        assert _ids(te) == _ids(
            SyntheticDataset(pools["alone"], "test", fields=(), split_method=method)
        )
    with pytest.raises(SynthError, match="--train-only: unknown source 'nope'"):
        build_dataset(
            ["procedural:2"], pools["alone"].parent / "bad", CONFIG,
            backend=fake_backend(), progress=False, train_only=["nope"],
        )  # fmt: skip


def test_read_time_views(pools: dict[str, Path]) -> None:
    # Pinning at read time gives the same split as pinning at build time.
    view = SyntheticDataset(pools["mixed"], "test", fields=(), train_only=["studio"])
    built = SyntheticDataset(pools["pinned"], "test", fields=())
    assert view.split.test == built.split.test and view.split.train == built.split.train
    # A source filter keeps each sequence's side.
    train = SyntheticDataset(pools["pinned"], "train", fields=())
    proc = SyntheticDataset(pools["pinned"], "train", fields=(), sources=["procedural"])
    assert _ids(proc) == {i for i in _ids(train) if i.startswith("procedural-")}
    assert len(proc) == sum(int(r["frames"]) for r in proc.records)
    # by-subject at read time: disjoint subjects, train-only studio still on the train side.
    tr = SyntheticDataset(pools["pinned"], "train", fields=(), split_method="by-subject")
    te = SyntheticDataset(pools["pinned"], "test", fields=(), split_method="by-subject")
    subj_tr = {r["subject"] for r in tr.records}
    subj_te = {r["subject"] for r in te.records}
    assert subj_te and not subj_tr & subj_te
    assert {i for i in _ids(tr) if i.startswith("studio-")} == set(built.split.train_only)
    assert _ids(tr) | _ids(te) == _ids(SyntheticDataset(pools["pinned"], "all", fields=()))
    with pytest.raises(DatasetError, match="--sources: unknown source 'cmu'"):
        SyntheticDataset(pools["pinned"], "train", fields=(), sources=["cmu"])
    with pytest.raises(ValueError, match="split method 'random'"):
        SyntheticDataset(pools["pinned"], "train", fields=(), split_method="random")


def test_validation_never_holds_out_train_only_sequences(pools: dict[str, Path]) -> None:
    ds = SyntheticDataset(pools["pinned"], "train", fields=())
    for seed in range(6):
        train_ids, val_ids, chosen = holdout_subjects(ds, None, seed)
        assert val_ids and not set(val_ids) & set(ds.split.train_only)
        assert set(ds.split.train_only) <= set(train_ids)
        assert not any(c.endswith(("actor_a", "actor_b")) for c in chosen)
    with pytest.raises(ValueError, match="not in the train split"):
        subject = next(r["subject"] for r in ds.records if r["id"].startswith("studio-"))
        holdout_subjects(ds, [subject], 0)


def test_an_extra_data_build_read_beside_a_pool(pools: dict[str, Path]) -> None:
    """``--data POOL --data EXTRA``: each build keeps its sides; the extra build (all
    train-only) adds to the train side only."""
    alone = {side: SyntheticDataset(pools["alone"], side, fields=()) for side in ("train", "test")}
    extra = SyntheticDataset(pools["extra"], "all", fields=())
    assert extra.split.test == () and len(extra.split.train_only) == 3
    both = [pools["alone"], pools["extra"]]
    train = SyntheticDataset(both, "train", fields=())
    test = SyntheticDataset(both, "test", fields=())
    assert _ids(test) == _ids(alone["test"])
    assert _ids(train) == _ids(alone["train"]) | _ids(extra)
    assert set(train.split.train_only) == _ids(extra)
    assert len(train) == len(alone["train"]) + len(extra)
    assert train.split.frames["test"] == alone["test"].split.frames["test"]
    for ds in (train, test):  # the sources of both builds, for --sources views
        assert len(ds.manifest["sources"]) == 2
    cmu_like = SyntheticDataset(both, "train", fields=(), sources=["procedural"])
    assert _ids(cmu_like) == _ids(alone["train"])
    # Builds that share sequences under other splits cannot be read together.
    with pytest.raises(DatasetError, match="also in"):
        SyntheticDataset([pools["alone"], pools["mixed"]], "train", fields=())


def test_named_test_subjects() -> None:
    ids = [f"s{i}" for i in range(8)]
    subjects = {i: f"p:{int(i[1:]) % 4}" for i in ids}  # 4 subjects, 2 sequences each
    frames = dict.fromkeys(ids, 10)
    split = make_split(
        "by-subject", [*ids, "x0"], subjects={**subjects, "x0": "extra:0"}, frames=frames,
        seed=0, train_only=["x0"], test_subjects=["p:3", "p:1"],
    )  # fmt: skip
    assert split.test == ("s1", "s3", "s5", "s7") and split.train == ("s0", "s2", "s4", "s6", "x0")
    assert split.test_subjects == ("p:1", "p:3") and split.frames == {"train": 40, "test": 40}
    assert type(split).from_dict(split.to_dict()) == split
    bad = {"subjects": subjects, "frames": frames, "seed": 0}
    with pytest.raises(ValueError, match="'p:9' is not a subject of the split.*p:0, p:1, p:2, p:3"):
        make_split("by-subject", ids, test_subjects=["p:9"], **bad)
    with pytest.raises(ValueError, match="leaves no training subject"):
        make_split("by-subject", ids, test_subjects=["p:0", "p:1", "p:2", "p:3"], **bad)
    with pytest.raises(ValueError, match="needs the by-subject split method"):
        make_split("paper", ids, test_subjects=["p:1"], **bad)
    with pytest.raises(ValueError, match="'extra:0' is not a subject"):  # train-only: not testable
        make_split("by-subject", [*ids, "x0"], subjects={**subjects, "x0": "extra:0"},
                   frames=frames, seed=0, train_only=["x0"], test_subjects=["extra:0"])  # fmt: skip


def test_named_test_subjects_at_build_and_read_time(pools: dict[str, Path]) -> None:
    test = SyntheticDataset(pools["named"], "test", fields=())
    train = SyntheticDataset(pools["named"], "train", fields=())
    assert {r["subject"] for r in test.records} == {"procedural:1", "acclaim:bd"}
    assert {r["subject"] for r in train.records} == {"procedural:0", "procedural:2", "procedural:3"}
    assert test.split.test_subjects == ("acclaim:bd", "procedural:1")
    # Remade by-subject at read time (extra train-only sources pinned) the named subjects stay.
    remade = SyntheticDataset(pools["named"], "test", fields=(), split_method="by-subject")
    assert _ids(remade) == _ids(test)
    only_proc = SyntheticDataset(pools["named"], "test", fields=(), sources=["procedural"])
    assert {r["subject"] for r in only_proc.records} == {"procedural:1"}
