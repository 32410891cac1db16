"""Benchmark: decision latency of ``bothrow learn`` with and without the dashboard attached.

Prints figures and writes them as JSON; asserts nothing. Run::

    python studies/bench_dashboard.py              # gp-ucb, 300 throws, one every 0.1 s, 3 pairs
    python studies/bench_dashboard.py --throws 120 --pace 0.2 --repeats 2 --warmup 30

Each repeat runs the same ``bothrow learn`` twice, in alternating order (so a change in the
machine's load hits both alike): once alone, once with ``--dashboard 127.0.0.1:0`` and a client
that loads what the page loads once a second (``/api/state`` and the three figures), as a
browser showing the page does. The decision times are the loop's own (``decision_s`` in the
throw log: context to action). Figures: p50, p99 and max decision time in ms over all throws
and over the throws after the first ``--warmup`` (once the decision table serves), per run and
pooled per mode, and the dashboard's own work (maps made, last refit and map time).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import sqlite3
import subprocess
import sys
import tempfile
import threading
import time
import urllib.request
from pathlib import Path
from typing import Any

import numpy as np


def _client(url_box: dict[str, str], stop: threading.Event, seen: dict[str, Any]) -> None:
    """Fetch what the page fetches, once a second, until ``stop``."""
    while not stop.is_set() and "url" not in url_box:
        time.sleep(0.05)
    while not stop.wait(1.0):
        base = url_box["url"]
        try:
            with urllib.request.urlopen(base + "api/state", timeout=10) as r:
                seen["state"] = json.load(r)
            for name in ("learning", "map", "split"):
                with urllib.request.urlopen(base + f"fig/{name}.svg", timeout=10) as r:
                    r.read()
            seen["polls"] = seen.get("polls", 0) + 1
        except Exception as exc:  # noqa: BLE001 - the run ended and took its dashboard along
            seen["last_error"] = str(exc)


def one_run(args: argparse.Namespace, dashboard: bool, store: Path) -> dict[str, Any]:
    cmd = [sys.executable, "-m", "bothrow.cli", "learn", "--cell", args.cell]
    cmd += ["--preset", args.preset, "--throws", str(args.throws), "--pace", str(args.pace)]
    cmd += ["--seed", str(args.seed), "--refit-every", str(args.refit_every)]
    cmd += ["--store", str(store), "--quiet"]
    if dashboard:
        cmd += ["--dashboard", "127.0.0.1:0"]
    url_box: dict[str, str] = {}
    seen: dict[str, Any] = {}
    stop = threading.Event()
    client = threading.Thread(target=_client, args=(url_box, stop, seen), daemon=True)
    if dashboard:
        client.start()
    t = time.perf_counter()
    proc = subprocess.Popen(cmd, stderr=subprocess.PIPE, text=True)
    assert proc.stderr is not None
    lines = []
    for line in proc.stderr:
        lines.append(line)
        m = re.search(r"dashboard (http://\S+)", line)
        if m:
            url_box["url"] = m.group(1)
    rc = proc.wait()
    wall = time.perf_counter() - t
    stop.set()
    if rc != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed ({rc}):\n{''.join(lines)[-2000:]}")
    db = sqlite3.connect(store)
    dec = np.array([r[0] for r in db.execute("SELECT decision_s FROM throws ORDER BY seq")])
    db.close()
    out: dict[str, Any] = {
        "dashboard": dashboard,
        "wall_s": wall,
        "throws": len(dec),
        "all": _pct(dec),
        "steady": _pct(dec[args.warmup :]),
    }
    if dashboard:
        state = seen.get("state") or {}
        out["dashboard_url_seen"] = "url" in url_box
        out["client_polls"] = seen.get("polls", 0)
        out["dashboard_maps"] = (state.get("mapper") or {}).get("maps")
        out["dashboard_last_fit_s"] = (state.get("mapper") or {}).get("fit_s")
        out["dashboard_last_map_s"] = (state.get("mapper") or {}).get("map_s")
        out["dashboard_last_seq_seen"] = state.get("last_seq")
    return out


def _pct(seconds: np.ndarray) -> dict[str, float]:
    ms = 1e3 * np.asarray(seconds, dtype=np.float64)
    return {
        "n": int(ms.size),
        "p50_ms": float(np.percentile(ms, 50)),
        "p99_ms": float(np.percentile(ms, 99)),
        "max_ms": float(ms.max()),
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--cell", default="sim:projectile", help="cell spec")
    p.add_argument("--preset", default="gp-ucb", help="controller preset")
    p.add_argument("--throws", type=int, default=300, help="throws per run")
    p.add_argument("--pace", type=float, default=0.1, help="seconds between objects")
    p.add_argument("--refit-every", type=int, default=10, help="refit after K known outcomes")
    p.add_argument("--repeats", type=int, default=3, help="pairs of runs (alone, with)")
    p.add_argument("--warmup", type=int, default=50, help="throws left out of the steady figures")
    p.add_argument("--seed", type=int, default=0, help="seed of every run")
    p.add_argument("--out", default="runs/bench_dashboard", help="folder for results.json")
    args = p.parse_args(argv)
    results: dict[str, Any] = {
        "command": "python studies/bench_dashboard.py " + " ".join(argv or sys.argv[1:]),
        "cpus": os.cpu_count(),
        "load_average_start": os.getloadavg(),
        "runs": [],
    }
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.repeats):
            order = (False, True) if r % 2 == 0 else (True, False)
            for with_dash in order:
                res = one_run(args, with_dash, Path(tmp) / f"run{r}-{int(with_dash)}.db")
                res["repeat"] = r
                results["runs"].append(res)
                extra = ""
                if with_dash:
                    extra = (
                        f"; dashboard: {res['client_polls']} polls, {res['dashboard_maps']} "
                        f"maps (last fit {res['dashboard_last_fit_s']} s)"
                    )
                print(
                    f"repeat {r} dashboard={'on ' if with_dash else 'off'}: decision p50 "
                    f"{res['all']['p50_ms']:.3f} ms, p99 {res['all']['p99_ms']:.2f} ms, max "
                    f"{res['all']['max_ms']:.1f} ms; after throw {args.warmup}: p50 "
                    f"{res['steady']['p50_ms']:.3f} ms, p99 {res['steady']['p99_ms']:.3f} ms"
                    f"{extra}",
                    flush=True,
                )
    pooled: dict[str, Any] = {}
    for mode in (False, True):
        runs = [x for x in results["runs"] if x["dashboard"] == mode]
        name = "with" if mode else "without"
        pooled[name] = {
            part: {
                "p99_ms_median_of_runs": float(np.median([x[part]["p99_ms"] for x in runs])),
                "p50_ms_median_of_runs": float(np.median([x[part]["p50_ms"] for x in runs])),
            }
            for part in ("all", "steady")
        }
    results["summary"] = pooled
    results["load_average_end"] = os.getloadavg()
    for part in ("all", "steady"):
        a, b = pooled["without"][part], pooled["with"][part]
        print(
            f"{part:6s} decision p99 (median of {args.repeats} runs): without the dashboard "
            f"{a['p99_ms_median_of_runs']:.3f} ms, with it {b['p99_ms_median_of_runs']:.3f} ms; "
            f"p50 {a['p50_ms_median_of_runs']:.4f} / {b['p50_ms_median_of_runs']:.4f} ms"
        )
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "results.json").write_text(json.dumps(results, indent=2) + "\n")
    print(f"wrote {out / 'results.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
