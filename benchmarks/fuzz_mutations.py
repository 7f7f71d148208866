"""Seeded mutations of a reader's seed file (benchmarks/fuzzlib.py): byte flips, deletions,
insertions, truncation, line duplication/deletion/swaps, number tokens replaced by
nan/inf/huge/negative/empty values, and for JSON seeds structure-aware ones (a key dropped, a
value of the wrong type, nested garbage, deep nesting, huge integers)."""

from __future__ import annotations

import json
import random
import re
from typing import Any

__all__ = ["mutate"]


_NUMBER = re.compile(rb"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?")
_TOKENS = (
    b"nan NaN inf -inf 1e308 -1e308 1e999 0 -0 -1 99999999999999999999999 1e-320 0x1f 1_0 + - . e5"
)
_TOKENS += b" 2147483648 -9223372036854775809 1e12 00000000000000000000000001"
_NUMBER_TOKENS = [b"", *_TOKENS.split()]
_INSERTS = [b"\x00", b"\xff\xfe", b"\r", b"\n", b"\t", b",", b"{", b"}", b"[", b"]", b'"', b"#"]
_INSERTS += [b"\xef\xbb\xbf", b"MOTION", b"End Site", b"JOINT X", b"\xe2\x80\xa8", b" ", b"\\"]
_JSON_VALUES: list[Any] = [None, True, False, "", "x", [], {}, 0, -1, 1.5, 10**12, -(10**12),
                           2**64, 1e308, float("nan"), float("inf"), [1, "a", None], {"a": {}},
                           "../../etc/passwd", "/abs/path", "a" * 300]  # fmt: skip


def _text_mutation(rng: random.Random, data: bytes) -> tuple[bytes, str]:
    n = len(data)
    kind = rng.choice(
        [
            "flip",
            "delete",
            "insert",
            "truncate",
            "dup_line",
            "drop_line",
            "swap_lines",
            "number",
            "number",
            "number",
            "repeat_line_many",
        ]  # fmt: skip
    )
    if n == 0:
        kind = "insert"
    if kind == "flip":
        i = rng.randrange(n)
        return data[:i] + bytes([data[i] ^ (1 << rng.randrange(8))]) + data[i + 1 :], f"flip@{i}"
    if kind == "delete":
        i = rng.randrange(n)
        k = rng.choice([1, 1, 2, 5, 20, 200])
        return data[:i] + data[i + k :], f"delete@{i}+{k}"
    if kind == "insert":
        i = rng.randrange(n + 1)
        ins = rng.choice(_INSERTS) if rng.random() < 0.7 else rng.randbytes(rng.randint(1, 8))
        return data[:i] + ins + data[i:], f"insert@{i}:{ins[:8]!r}"
    if kind == "truncate":
        i = rng.randrange(n)
        return data[:i], f"truncate@{i}"
    lines = data.split(b"\n")
    if kind in ("dup_line", "drop_line", "repeat_line_many"):
        i = rng.randrange(len(lines))
        if kind == "drop_line":
            return b"\n".join(lines[:i] + lines[i + 1 :]), f"drop_line{i}"
        times = 1 if kind == "dup_line" else rng.choice([10, 100, 1000])
        return b"\n".join(
            lines[: i + 1] + [lines[i]] * times + lines[i + 1 :]
        ), f"dup_line{i}x{times}"
    if kind == "swap_lines":
        i, j = rng.randrange(len(lines)), rng.randrange(len(lines))
        lines[i], lines[j] = lines[j], lines[i]
        return b"\n".join(lines), f"swap_lines{i},{j}"
    spans = [m.span() for m in _NUMBER.finditer(data)]
    if not spans:
        return data, "number:none"
    a, b = rng.choice(spans)
    tok = rng.choice(_NUMBER_TOKENS)
    return data[:a] + tok + data[b:], f"number@{a}:{tok.decode()}"


def _json_paths(obj: Any, prefix: tuple = ()) -> list[tuple]:
    out = [prefix]
    if isinstance(obj, dict):
        for k, v in obj.items():
            out += _json_paths(v, (*prefix, k))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            out += _json_paths(v, (*prefix, i))
    return out


def _json_mutation(rng: random.Random, data: bytes) -> tuple[bytes, str]:
    try:
        doc = json.loads(data)
    except (ValueError, RecursionError):
        return _text_mutation(rng, data)
    kind = rng.choice(["drop", "retype", "retype", "garbage", "deep", "dup_item", "rename"])
    if kind == "deep":
        depth = rng.choice([100, 1000, 100_000])
        text = json.dumps(doc)
        i = rng.randrange(len(text) + 1)
        return (text[:i] + "[" * depth + "]" * depth + text[i:]).encode(), f"deep{depth}@{i}"
    paths = [p for p in _json_paths(doc) if p]
    if not paths:
        return json.dumps(rng.choice(_JSON_VALUES)).encode(), "json:replace_root"
    path = rng.choice(paths)
    parent = doc
    for key in path[:-1]:
        parent = parent[key]
    last = path[-1]
    where = "/".join(map(str, path))
    if kind == "drop":
        del parent[last]
    elif kind == "retype":
        parent[last] = rng.choice(_JSON_VALUES)
    elif kind == "garbage":
        parent[last] = {"x": [rng.choice(_JSON_VALUES) for _ in range(3)], "y": parent[last]}
    elif kind == "dup_item" and isinstance(parent, list):
        parent.insert(last, parent[last])
    elif kind == "rename" and isinstance(parent, dict):
        parent[f"{last}_"] = parent.pop(last)
    else:
        parent[last] = rng.choice(_JSON_VALUES)
    return json.dumps(doc, indent=1).encode(), f"json:{kind}:{where}"


def mutate(rng: random.Random, seed: bytes, is_json: bool) -> tuple[bytes, list[str]]:
    """``seed`` after one to three mutations, and their descriptions."""
    data, names = seed, []
    for _ in range(rng.choice([1, 1, 1, 2, 3])):
        step = _json_mutation if is_json and rng.random() < 0.6 else _text_mutation
        data, name = step(rng, data)
        names.append(name)
    return data, names
