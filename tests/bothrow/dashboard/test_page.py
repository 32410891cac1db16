"""The dashboard in a real browser: headless Chromium driven by Playwright."""

from __future__ import annotations

import json
import math
import os
import time
import urllib.request
from pathlib import Path
from typing import Any

import pytest

from bothrow.cell import open_cell
from bothrow.cell.emulator import Emulator
from bothrow.dashboard import Dashboard
from bothrow.store import Store
from sims import ProjectileCell

from .conftest import raw_throws, static_log

#: Screenshots go here when set (the docs' figures are made so), else into the test's folder.
SHOTS = os.environ.get("BOTHROW_SCREENSHOTS")

#: Reads, in one go, every figure the page shows (text and the raw value beside it).
READ_PAGE = """() => {
  const loaded = (i) => i.complete && i.naturalWidth > 0;
  const v = (id) => document.getElementById(id).dataset.value;
  const t = (id) => document.getElementById(id).textContent;
  const split = {};
  for (const td of document.querySelectorAll('#split td[data-phase]')) {
    split[td.dataset.phase] = td.dataset.value;
  }
  const rows = Array.from(document.querySelectorAll('#last-throws tbody tr')).map(tr => ({
    seq: Number(tr.dataset.seq), outcome: tr.children[4].className,
    evidence: Array.from(tr.querySelectorAll('img.evidence')).map(loaded),
  }));
  const figs = Array.from(document.querySelectorAll('figure img')).map(loaded);
  return {
    lastSeq: Number(document.body.dataset.lastSeq), throws: v('throws'), misses: v('misses'),
    successRecent: v('success-recent'), successRecentText: t('success-recent'),
    rate: v('rate'), refitN: v('refit-n'), esr: v('esr'), esrText: t('esr'), esrBand: t('esr-band'),
    split, rows, figs, drift: t('drift'), unsure: t('unsure'),
    cycle: v('cycle'), cycleText: t('cycle'), sortedPerMin: v('cycle-sub'),
    sortedRecent: document.getElementById('cycle-sub').dataset.recent, cycleSub: t('cycle-sub'),
  };
}"""


def _shot(page: Any, tmp_path: Path, name: str) -> Path:
    folder = Path(SHOTS) if SHOTS else tmp_path
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / name
    page.screenshot(path=str(path), full_page=True)
    return path


def _open(browser: Any, url: str) -> tuple[Any, list[str]]:
    page = browser.new_page(viewport={"width": 1400, "height": 1000})
    errors: list[str] = []
    page.on("pageerror", lambda exc: errors.append(f"pageerror: {exc}"))
    page.on("console", lambda m: errors.append(f"console: {m.text}") if m.type == "error" else None)
    page.goto(url)
    return page, errors


def _wait(page: Any, predicate: str, timeout: float = 60.0) -> None:
    """Poll ``predicate`` (a JavaScript expression) until it holds. Playwright's own
    ``wait_for_function`` evaluates strings, which the page's CSP (no 'unsafe-eval') forbids."""
    deadline = time.monotonic() + timeout
    while not page.evaluate(f"() => Boolean({predicate})"):
        assert time.monotonic() < deadline, f"timed out waiting for {predicate}"
        page.wait_for_timeout(100)


#: The figures drawn for the state the page shows, and loaded.
FIGURES_LOADED = (
    "document.body.dataset.figuresVersion === document.body.dataset.version && "
    "Array.from(document.querySelectorAll('figure img'))"
    ".every(i => i.complete && i.naturalWidth > 0)"
)


def _assert_matches_store(
    seen: dict[str, Any], store: Path, run_id: int, window: int, live: bool = False
) -> None:
    """Every figure on the page, recomputed from the log's rows up to the page's last throw.

    ``live``: the run goes on, and the next throw's transaction writes the commit time of the
    page's last throw, which the page may not have read yet: the commit times are compared
    once the run has ended.
    """
    rows = raw_throws(store, run_id, seen["lastSeq"])
    assert rows and rows[-1]["seq"] == seen["lastSeq"]
    assert int(seen["throws"]) == len(rows)
    assert int(seen["misses"]) == sum(r["outcome"] == 0 for r in rows)
    known = [r["outcome"] for r in rows if r["outcome"] != -1][-window:]
    assert float(seen["successRecent"]) == pytest.approx(sum(known) / len(known), abs=1e-12)
    assert seen["successRecentText"] == f"{100 * sum(known) / len(known):.1f}%"
    n = min(window, len(rows))
    span = rows[-1]["finished_at"] - rows[-n]["finished_at"]
    assert float(seen["rate"]) == pytest.approx(60.0 * (n - 1) / span, rel=1e-9)
    assert int(seen["refitN"]) == rows[-1]["model_n"]
    recent = rows[-window:]
    phases = [("decision", "decision_s"), ("robot", "robot_s"), ("commit", "commit_s")]
    for phase, col in phases[:2] if live else phases:
        values = [r[col] for r in recent if r[col] is not None]
        if not values:
            assert seen["split"][phase] == ""
            continue
        assert float(seen["split"][phase]) == pytest.approx(1e3 * sum(values) / len(values))
    assert seen["split"]["detect"] == "" or all(r["detect_s"] is not None for r in recent[:1])
    timed = [r for r in rows if r["cycle_s"] is not None]
    if timed:
        total = sum(r["cycle_s"] for r in timed)
        assert float(seen["cycle"]) == pytest.approx(1e3 * total / len(timed), rel=1e-9)
        assert seen["cycleText"] == f"{1e3 * total / len(timed):.0f} ms"
        sorted_per_min = 60.0 * sum(r["outcome"] == 1 for r in timed) / total
        assert float(seen["sortedPerMin"]) == pytest.approx(sorted_per_min, rel=1e-9)
        assert seen["cycleSub"].startswith(f"{sorted_per_min:.1f} sorted/min (misses as lost")
        last = [r for r in rows[-window:] if r["cycle_s"] is not None]
        recent = 60.0 * sum(r["outcome"] == 1 for r in last) / sum(r["cycle_s"] for r in last)
        assert float(seen["sortedRecent"]) == pytest.approx(recent, rel=1e-9)
    else:
        assert (seen["cycle"], seen["cycleText"], seen["sortedPerMin"]) == ("", "–", "")
        assert seen["cycleSub"] == "– sorted/min: the log has no cycle times"
    shown = seen["rows"]
    assert [r["seq"] for r in shown] == [r["seq"] for r in rows[-12:]][::-1]
    names = {1: "SUCCESS", 0: "FAILURE", -1: "UNKNOWN"}
    by_seq = {r["seq"]: r for r in rows}
    assert [r["outcome"] for r in shown] == [names[by_seq[r["seq"]]["outcome"]] for r in shown]


def test_the_page_follows_a_simulated_run(browser: Any, loop_thread: Any, tmp_path: Path) -> None:
    store = tmp_path / "live.db"
    # Long enough (at least 6 s of pacing) that the page sees it throw on a fast, idle machine.
    n = 60
    lt = loop_thread(store, ProjectileCell(seed=0), "gp-ucb", n, 0.1, {"cell": "sim:projectile"})
    with Dashboard(store, lt.run_id, port=0, poll=0.2, map_interval=0.5) as dash:
        page, errors = _open(browser, dash.url)
        seen_seqs = []
        deadline = time.monotonic() + 60
        while len(set(seen_seqs)) < 3 and time.monotonic() < deadline:
            page.wait_for_timeout(300)
            seq = page.evaluate("Number(document.body.dataset.lastSeq || 0)")
            if seq:
                seen_seqs.append(seq)
        assert len(set(seen_seqs)) >= 3, f"the page did not update while the run threw: {seen_seqs}"
        assert seen_seqs == sorted(seen_seqs)
        # Mid-run, the page shows the log up to its last throw.
        _assert_matches_store(page.evaluate(READ_PAGE), store, lt.run_id, 50, live=True)
        lt.join()
        _wait(page, f"Number(document.body.dataset.lastSeq) >= {n}")
        # The mapper refits after the last throw; on a slow machine that map lands seconds later.
        _wait(page, f"document.getElementById('esr-band').textContent.includes('(to #{n})')")
        page.wait_for_timeout(1500)  # one more poll: the figures of the final state
        _wait(page, FIGURES_LOADED)
        seen = page.evaluate(READ_PAGE)
        _assert_matches_store(seen, store, lt.run_id, 50)
        # The cycle figures are those of bothrow's own reading of the log (and of `bothrow runs`).
        with Store(store, read_only=True) as st:
            info = st.run(lt.run_id)
        assert info.cycle_known == n and info.cycle_s is not None
        assert float(seen["cycle"]) == pytest.approx(1e3 * info.cycle_s, rel=1e-9)
        assert float(seen["sortedPerMin"]) == pytest.approx(info.sorted_per_minute, rel=1e-9)
        with urllib.request.urlopen(dash.url + "api/state") as r:
            state = json.load(r)
        m = state["map"]
        assert float(seen["esr"]) == pytest.approx(sum(m["probability"]) / len(m["s"]))
        lo, hi = sum(m["lower"]) / len(m["s"]), sum(m["upper"]) / len(m["s"])
        assert lo <= float(seen["esr"]) <= hi
        assert seen["esrBand"].startswith(f"5-95% band {100 * lo:.1f}% – {100 * hi:.1f}%")
        width = [u - v for u, v in zip(m["upper"], m["lower"], strict=True)]
        assert (m["unsure"] != []) == (max(width) > m["unsure_width"])
        assert seen["drift"] == "none recorded"
        _shot(page, tmp_path, "dashboard-sim.png")
        page.close()
    assert errors == []


def test_the_page_shows_the_emulated_cell_with_camera_evidence(
    browser: Any, loop_thread: Any, tmp_path: Path
) -> None:
    evidence = tmp_path / "evidence"
    with Emulator("projectile", seed=0, move_time=0.0, fps=20.0, object_period=0.01) as emu:
        cell = open_cell(emu.spec, settle=0.05, evidence_dir=evidence)
        try:
            lt = loop_thread(
                tmp_path / "emu.db", cell, "gp-ucb", 10, 0.0, {"cell": emu.spec}, refit_every=5
            )
            with Dashboard(tmp_path / "emu.db", lt.run_id, port=0, poll=0.2) as dash:
                page, errors = _open(browser, dash.url)
                lt.join()
                _wait(page, "Number(document.body.dataset.lastSeq) >= 10")
                _wait(
                    page,
                    "Array.from(document.querySelectorAll('img.evidence'))"
                    ".every(i => i.complete && i.naturalWidth > 0)",
                )
                page.wait_for_timeout(1000)
                _wait(page, FIGURES_LOADED)
                seen = page.evaluate(READ_PAGE)
                _assert_matches_store(seen, tmp_path / "emu.db", lt.run_id, 50)
                rows = raw_throws(tmp_path / "emu.db", lt.run_id, 10)
                with_evidence = {r["seq"] for r in rows if json.loads(r["details"]).get("evidence")}
                shown = {r["seq"] for r in seen["rows"] if r["evidence"]}
                assert shown and shown == with_evidence & {r["seq"] for r in seen["rows"]}
                assert all(all(r["evidence"]) for r in seen["rows"])
                _shot(page, tmp_path, "dashboard-emulator.png")
                page.close()
        finally:
            cell.close()
    assert errors == []
    assert not math.isnan(float(seen["successRecent"]))


def test_a_log_without_cycle_times_shows_dashes_not_figures(browser: Any, tmp_path: Path) -> None:
    db = tmp_path / "old.db"
    run = static_log(db)
    with Dashboard(db, run, port=0, poll=0.2, map_interval=None) as dash:
        page, errors = _open(browser, dash.url)
        _wait(page, "Number(document.body.dataset.lastSeq) >= 6")
        seen = page.evaluate(READ_PAGE)
        _assert_matches_store(seen, db, run, 50)
        assert seen["cycleText"] == "–"
        page.close()
    assert errors == []
