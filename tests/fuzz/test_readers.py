"""Fuzzing the readers of user files: a bounded number of seeded mutations per reader
(``benchmarks/fuzz.py`` runs thousands). Every case must end in the reader's own error naming the
file, or in a finite, plausible result; never in another exception or a hang."""

from __future__ import annotations

import sys
import warnings
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))

import fuzzlib  # noqa: E402

CASES_PER_READER = 60


@pytest.mark.parametrize("name", list(fuzzlib.READERS))
def test_seed_file_is_accepted(name: str) -> None:
    assert fuzzlib.check_seed(fuzzlib.READERS[name]) == ("accepted", "")


@pytest.mark.parametrize("name", list(fuzzlib.READERS))
def test_mutations_end_in_clear_errors_or_plausible_data(name: str) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # numpy overflow on 1e308 inputs
        summary = fuzzlib.fuzz_reader(fuzzlib.READERS[name], CASES_PER_READER, seed=7)
    report = "\n".join(
        f"case {f.index} {f.mutations}: {f.outcome}: {f.detail}" for f in summary.failures
    )
    assert not summary.failures, report
    assert summary.counts["clear"] > 0  # the mutations do break the file


def test_mutations_are_deterministic() -> None:
    import random

    seed = fuzzlib.READERS["camera_json"].seed().encode()
    a = fuzzlib.mutate(random.Random("1:x:2"), seed, True)
    b = fuzzlib.mutate(random.Random("1:x:2"), seed, True)
    assert a == b


def test_a_hang_is_reported_not_waited_for(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import time

    monkeypatch.setattr(fuzzlib, "CASE_TIMEOUT_S", 0.2)
    reader = fuzzlib.READERS["tum"]
    path = tmp_path / reader.filename
    assert fuzzlib.classify(reader, path, lambda: time.sleep(5))[0] == "hang"


def test_an_unexpected_exception_is_a_traceback(tmp_path: Path) -> None:
    reader = fuzzlib.READERS["tum"]

    def boom() -> None:
        raise KeyError("x")

    assert fuzzlib.classify(reader, tmp_path / reader.filename, boom)[0] == "traceback"
