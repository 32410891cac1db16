"""What the dashboard shows of one run, read from the throw log as throws arrive.

:class:`RunState` is fed each stored throw once (:meth:`RunState.add`, in sequence order) and
keeps what the page needs: counts, compact per-throw arrays for the learning curve (13 bytes a
throw, so a run of a million throws stays small) and the last throws in full. Everything it
reports is a function of the stored throws up to :attr:`RunState.last_seq`, so a test can
recompute each figure from the log and compare.
"""

from __future__ import annotations

import math
import time
from array import array
from collections import deque
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np

from bothrow.commands.runs import SPLIT as PHASES
from bothrow.store import RunInfo, ThrowRecord

__all__ = ["PHASES", "RECENT_THROWS", "RunState"]

#: Throws kept in full (the table of last throws, the time-split figure).
RECENT_THROWS = 200

_NAMES = {1: "SUCCESS", 0: "FAILURE", -1: "UNKNOWN"}


def _iso(t: float | None) -> str | None:
    if t is None:
        return None
    return datetime.fromtimestamp(t, tz=timezone.utc).isoformat(timespec="seconds")


def _rolling_sum(x: np.ndarray, window: int) -> np.ndarray:
    c = np.concatenate([[0.0], np.cumsum(x)])
    i = np.arange(1, len(x) + 1)
    return c[i] - c[np.maximum(i - window, 0)]


def _rolling_mean(x: np.ndarray, window: int) -> np.ndarray:
    """Mean of the last ``window`` values (fewer at the start) after each value."""
    i = np.arange(1, len(x) + 1)
    return _rolling_sum(x, window) / np.minimum(i, window)


def _mean(values: list[float]) -> float | None:
    return sum(values) / len(values) if values else None


class RunState:
    """Aggregates of one run, updated one stored throw at a time.

    Args:
        info: The run (its id, configuration and start).
        window: Throws in the "recent" figures: the success rate over the last ``window`` known
            outcomes (as the console's progress line counts it), the throw rate and the time
            split over the last ``window`` throws.
        evidence_root: Folder that relative evidence paths are read against (the store's).
    """

    def __init__(self, info: RunInfo, window: int = 50, evidence_root: Path | None = None) -> None:
        self.info = info
        self.window = int(window)
        self.evidence_root = evidence_root
        self.throws = 0
        self.successes = 0
        self.misses = 0
        self.unknown = 0
        self.last_seq = 0
        #: Per throw: sequence number, outcome code, predicted probability (NaN: none), time.
        self.seq = array("i")
        self.outcome = array("b")
        self.p_success = array("f")
        self.finished_at = array("d")
        self.recent: deque[ThrowRecord] = deque(maxlen=max(RECENT_THROWS, self.window))
        self._known_recent: deque[int] = deque(maxlen=self.window)
        self._evidence: dict[int, str] = {}
        #: Over the throws whose cell reported a cycle time: how many, their total, successes.
        self.cycle_known = 0
        self.cycle_total_s = 0.0
        self.cycle_successes = 0

    def add(self, rec: ThrowRecord) -> None:
        """Take in the run's next stored throw, or the last one again.

        A throw's commit time is written with the next throw's transaction, so the watcher reads
        the last throw once more with the next ones; that second reading replaces the first.
        """
        if rec.seq == self.last_seq and self.recent:
            self._count_cycle(self.recent[-1], -1)
            self._count_cycle(rec, 1)
            self.recent[-1] = rec
            return
        self._count_cycle(rec, 1)
        self.throws += 1
        self.last_seq = rec.seq
        if rec.outcome == 1:
            self.successes += 1
        elif rec.outcome == 0:
            self.misses += 1
        else:
            self.unknown += 1
        if rec.outcome != -1:
            self._known_recent.append(rec.outcome)
        self.seq.append(rec.seq)
        self.outcome.append(rec.outcome)
        self.p_success.append(math.nan if rec.p_success is None else rec.p_success)
        self.finished_at.append(rec.finished_at)
        self.recent.append(rec)
        path = rec.details.get("evidence") if rec.details else None
        if isinstance(path, str) and path:
            self._evidence[rec.seq] = path
            while len(self._evidence) > self.recent.maxlen:  # type: ignore[operator]
                del self._evidence[next(iter(self._evidence))]

    def _count_cycle(self, rec: ThrowRecord, sign: int) -> None:
        if rec.cycle_s is not None:
            self.cycle_known += sign
            self.cycle_total_s += sign * rec.cycle_s
            self.cycle_successes += sign * (rec.outcome == 1)

    def cycle(self) -> dict[str, Any]:
        """Mean cycle time and objects sorted per minute, as ``bothrow runs`` counts them.

        Over the throws whose cell reported a cycle time (trigger to ready for the next pick):
        the run's mean (``mean_ms``, as :attr:`bothrow.store.RunInfo.cycle_s`), successes per
        minute of cycle time, misses counted as lost time (``sorted_per_min``, as
        :attr:`~bothrow.store.RunInfo.sorted_per_minute`), and the same over the last
        ``window`` throws. None where no throw has one (a log written before cycle times).
        """
        recent = [r for r in list(self.recent)[-self.window :] if r.cycle_s is not None]
        total = sum(r.cycle_s for r in recent if r.cycle_s is not None)
        known = self.cycle_known
        return {
            "known": known,
            "window": self.window,
            "mean_ms": 1e3 * self.cycle_total_s / known if known else None,
            "sorted_per_min": 60.0 * self.cycle_successes / self.cycle_total_s if known else None,
            "sorted_per_min_recent": 60.0 * sum(r.outcome == 1 for r in recent) / total
            if recent
            else None,
        }

    def evidence_path(self, seq: int) -> Path | None:
        """The evidence image the log names for throw ``seq`` (a recent one), if it exists.

        Only a path the log itself records is ever served, and only a PNG file.
        """
        text = self._evidence.get(int(seq))
        if text is None:
            return None
        path = Path(text)
        if not path.is_absolute() and self.evidence_root is not None:
            path = self.evidence_root / path
        if path.suffix.lower() != ".png" or not path.is_file():
            return None
        return path

    def success_recent(self) -> dict[str, Any]:
        """Successes over the last ``window`` known outcomes."""
        known = list(self._known_recent)
        return {
            "window": self.window,
            "n": len(known),
            "successes": sum(known),
            "rate": sum(known) / len(known) if known else None,
        }

    def throw_rate(self) -> float | None:
        """Throws per minute over the last ``window`` throws (None before two throws)."""
        n = min(self.window, len(self.finished_at))
        if n < 2:
            return None
        span = self.finished_at[-1] - self.finished_at[-n]
        return 60.0 * (n - 1) / span if span > 0 else None

    def time_split(self) -> dict[str, float | None]:
        """Mean ms per throw of each phase over the last ``window`` throws that logged it."""
        recs = list(self.recent)[-self.window :]
        out: dict[str, float | None] = {}
        for name, attr in PHASES:
            values = [getattr(r, attr) for r in recs if getattr(r, attr) is not None]
            mean = _mean(values)
            out[name] = None if mean is None else 1e3 * mean
        return out

    def refit_state(self) -> dict[str, Any]:
        """The deciding model of the last throw, and the refit waits of the recent throws."""
        if not self.recent:
            return {"model_n": None, "refit_s": None, "backlog": None, "waits": 0, "window": 0}
        last = self.recent[-1]
        recs = list(self.recent)[-self.window :]
        return {
            "model": last.model,
            "acquisition": last.acquisition,
            "model_n": last.model_n,
            "refit_s": last.refit_s,
            "backlog": last.backlog,
            "waits": sum(1 for r in recs if (r.loop_refit_s or 0.0) > 0.0),
            "window": len(recs),
        }

    def last_throws(self, n: int = 12) -> list[dict[str, Any]]:
        """The last ``n`` throws, newest first."""
        out = []
        for r in list(self.recent)[-n:][::-1]:
            out.append(
                {
                    "seq": r.seq,
                    "finished_at": _iso(r.finished_at),
                    "context": list(r.context),
                    "action": list(r.action),
                    "outcome": _NAMES.get(r.outcome, str(r.outcome)),
                    "reason": r.reason,
                    "p_success": r.p_success,
                    "p_lower": r.p_lower,
                    "p_upper": r.p_upper,
                    "decision_ms": None if r.decision_s is None else 1e3 * r.decision_s,
                    "evidence": self.evidence_path(r.seq) is not None,
                }
            )
        return out

    def curve(self, max_points: int = 2000) -> dict[str, list[Any]]:
        """The learning curve, a point after each known throw.

        At each point: the success rate over the last ``window`` known outcomes and the mean
        predicted probability of the same throws (thinned to at most ``max_points`` points,
        always keeping the last).
        """
        code = np.frombuffer(self.outcome, dtype=np.int8).astype(np.float64)
        known = code != -1
        seq = np.frombuffer(self.seq, dtype=np.int32)[known]
        y = code[known]
        p = np.frombuffer(self.p_success, dtype=np.float32).astype(np.float64)[known]
        if not len(y):
            return {"seq": [], "rate": [], "predicted": []}
        rate = _rolling_mean(y, self.window)
        has_p = ~np.isnan(p)
        n_p = _rolling_sum(has_p.astype(np.float64), self.window)
        sum_p = _rolling_sum(np.where(has_p, p, 0.0), self.window)
        predicted = np.where(n_p > 0, sum_p / np.maximum(n_p, 1.0), np.nan)
        keep = np.unique(np.linspace(0, len(y) - 1, min(len(y), max_points)).round().astype(int))
        return {
            "seq": seq[keep].tolist(),
            "rate": rate[keep].tolist(),
            "predicted": [None if np.isnan(v) else float(v) for v in predicted[keep]],
        }

    def snapshot(self, now: float | None = None) -> dict[str, Any]:
        """Every figure the page shows, as plain data."""
        now = time.time() if now is None else now
        info = self.info
        last_at = self.finished_at[-1] if self.finished_at else None
        known = self.successes + self.misses
        return {
            "run": {
                "id": info.id,
                "cell": info.config.get("cell", info.config.get("imported_from", "")),
                "preset": info.config.get("preset", ""),
                "seed": info.config.get("seed"),
                "planned": info.config.get("throws"),
                "started": _iso(info.started_at),
                "code_version": info.code_version,
                "context_names": list(info.space.context.names),
                "context_units": list(info.space.context.units),
                "action_names": list(info.space.action.names),
                "action_units": list(info.space.action.units),
            },
            "throws": self.throws,
            "last_seq": self.last_seq,
            "successes": self.successes,
            "misses": self.misses,
            "unknown": self.unknown,
            "success_all": self.successes / known if known else None,
            "success_recent": self.success_recent(),
            "throw_rate_per_min": self.throw_rate(),
            "last_throw_at": _iso(last_at),
            "last_throw_age_s": None if last_at is None else max(now - last_at, 0.0),
            "refit": self.refit_state(),
            "time_split_ms": self.time_split(),
            "cycle": self.cycle(),
            "last_throws": self.last_throws(),
        }
