"""Benchmark: fuzz every reader of user files (BVH, ASF, AMC, the four trajectory formats, camera
JSON, run configs, the dataset manifest) with seeded mutations of a valid file.

The machinery is :mod:`fuzzlib` (beside this file; ``tests/fuzz/`` runs a bounded number of the
same cases). Prints a table per reader (cases, clear errors, accepted, implausible, tracebacks,
hangs) and writes JSON with every failure (enough to replay it: reader, case index, seed, the
mutations) and the notes on accepted-but-odd results. The target is 0 tracebacks, 0 hangs and 0
implausible results; the exit status is 1 otherwise.

    .venv/bin/python benchmarks/fuzz.py [--cases N] [--seed S] [--out benchmarks/results/fuzz.json]
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from dataclasses import asdict
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import fuzzlib  # noqa: E402
from egopose.atomic import write_json_atomic  # noqa: E402

REPO_ROOT = Path(__file__).resolve().parents[1]
_COLUMNS = ("clear", "accepted", "implausible", "traceback", "hang")


def run(cases: int, seed: int) -> dict:
    """Fuzz every reader with ``cases`` cases in all (split evenly) under ``seed``."""
    per_reader = -(-cases // len(fuzzlib.READERS))
    out: dict = {"seed": seed, "case_timeout_s": fuzzlib.CASE_TIMEOUT_S, "readers": {}}
    start = time.perf_counter()
    for name, reader in fuzzlib.READERS.items():
        seed_outcome = fuzzlib.check_seed(reader)
        t0 = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # numpy overflow warnings on 1e308 inputs
            summary = fuzzlib.fuzz_reader(reader, per_reader, seed)
        out["readers"][name] = {
            "seed_file": seed_outcome[0],
            "cases": summary.cases,
            **summary.counts,
            "seconds": time.perf_counter() - t0,
            "max_case_s": summary.max_case_s,
            "notes": summary.notes,
            "failures": [asdict(f) for f in summary.failures],
        }
        print(f"  {name}: {summary.cases} cases in {time.perf_counter() - t0:.1f} s", flush=True)
    out["total"] = {k: sum(r[k] for r in out["readers"].values()) for k in ("cases", *_COLUMNS)}
    out["total"]["max_case_s"] = max(r["max_case_s"] for r in out["readers"].values())
    out["seconds"] = time.perf_counter() - start
    return out


def table(results: dict) -> str:
    head = f"{'reader':<12} {'cases':>6} {'clear':>6} {'accepted':>8} {'implaus.':>8} "
    head += f"{'tracebk':>7} {'hangs':>5} {'max s':>6}"
    rows = [head, "-" * len(head)]
    for name, r in [*results["readers"].items(), ("total", results["total"])]:
        rows.append(
            f"{name:<12} {r['cases']:>6} {r['clear']:>6} {r['accepted']:>8} {r['implausible']:>8} "
            f"{r['traceback']:>7} {r['hang']:>5} {r.get('max_case_s', 0.0):>6.2f}"
        )
    return "\n".join(rows)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--cases", type=int, default=6000, help="cases in all (default 6000)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=REPO_ROOT / "benchmarks/results/fuzz.json")
    args = ap.parse_args()
    if args.cases < 1:
        ap.error("--cases must be >= 1")
    results = run(args.cases, args.seed)
    print(table(results))
    for name, r in results["readers"].items():
        for note, count in r["notes"].items():
            print(f"  note {name}: {count} accepted with {note}")
        for f in r["failures"][:5]:
            print(f"  FAIL {name} case {f['index']} {f['mutations']}: {f['outcome']} {f['detail']}")
    print(f"{results['seconds']:.1f} s wall")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    write_json_atomic(args.out, results)
    print(f"wrote {args.out}")
    bad = results["total"]
    sys.exit(1 if bad["traceback"] or bad["hang"] or bad["implausible"] else 0)


if __name__ == "__main__":
    main()
