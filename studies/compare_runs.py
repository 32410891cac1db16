"""Compare two study folders' stored results number for number, timings left out.

A study is reproducible bit for bit: the same command on the same code gives the same stored
results, and a change that must not move the results (a refactoring) must leave them equal.
This reads every JSON file the two folders share (``runs.json``, ``runs/*.json``,
``summary.json``, ``ceilings.json``, ...), drops the wall-clock fields (keys that name
``seconds`` or end in ``_ms``) and the configuration's output folder, and compares the rest
exactly: floats by their shortest round-trip text (so equal bits, NaN where NaN was), not within
a tolerance. It prints one line per file and exits 1 on any difference.

Example::

    python -m studies.compare_runs before/paper-projectile after/paper-projectile
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

#: Keys whose values are not results: timings, and where the results were written.
_SKIPPED = ("out",)


def _timing(key: str) -> bool:
    """Whether ``key`` names a wall-clock time (``seconds``, ``fit_seconds``, ``decide_ms``)."""
    return "seconds" in key or key.endswith("_ms")


def _results(value: Any) -> Any:
    """``value`` without timings and output folders."""
    if isinstance(value, dict):
        return {k: _results(v) for k, v in value.items() if not (_timing(str(k)) or k in _SKIPPED)}
    if isinstance(value, list):
        return [_results(v) for v in value]
    return value


def _numbers(value: Any) -> int:
    """How many numbers ``value`` holds."""
    if isinstance(value, dict):
        return sum(_numbers(v) for v in value.values())
    if isinstance(value, list):
        return sum(_numbers(v) for v in value)
    return int(isinstance(value, (int, float)) and not isinstance(value, bool))


def compare(before: Path, after: Path) -> list[tuple[str, bool, int]]:
    """``(relative path, equal, numbers compared)`` for every JSON file both folders hold.

    Raises:
        FileNotFoundError: If the folders share no JSON file.
    """
    names = sorted(
        str(p.relative_to(before))
        for p in before.rglob("*.json")
        if (after / p.relative_to(before)).is_file()
    )
    if not names:
        raise FileNotFoundError(f"{before} and {after} share no JSON file")
    out = []
    for name in names:
        a = _results(json.loads((before / name).read_text()))
        b = _results(json.loads((after / name).read_text()))
        same = json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)
        out.append((name, same, _numbers(a)))
    return out


def main(argv: Sequence[str] | None = None) -> int:
    """Print the comparison; 0 when every shared file's results are equal."""
    parser = argparse.ArgumentParser(prog="python -m studies.compare_runs", description=__doc__)
    parser.add_argument("before", type=Path, help="a study folder")
    parser.add_argument("after", type=Path, help="the same study's folder from another run")
    args = parser.parse_args(argv)
    rows = compare(args.before, args.after)
    for name, equal, n in rows:
        print(f"{'equal' if equal else 'DIFFERENT':>9}  {n:>6} numbers  {name}")
    different = sum(1 for _, equal, _ in rows if not equal)
    print(f"{len(rows) - different} of {len(rows)} files equal")
    return 1 if different else 0


if __name__ == "__main__":
    raise SystemExit(main())
