"""The dashboard's own model of a run: refitted from the log, mapped along the conveyor width.

The dashboard never touches the learning loop's controller. :class:`MapWorker` (a thread of the
dashboard's process) builds a fresh controller of the run's preset and space, feeds it the
run's stored throws through its own read-only handle on the log, refits it when new known
outcomes have arrived (at most once per ``interval`` seconds) and maps it
(:func:`bothrow.maps.uncertainty_map`, greedy curves only). The model is the one the loop would
fit on the same throws, up to the fit's random restarts.

From the map it reports the greedy policy's predicted ESR over the belt (the mean of
``P(success)`` at the greedy action over an even grid of contexts, i.e. objects spread evenly
across the belt) with the mean of the pointwise 5-95% band, and where throws would teach the
controller most: the contexts :meth:`bothrow.maps.UncertaintyMap.teaches_most` marks (the
widest tenth of the belt among those whose band is wider than
:data:`bothrow.maps.UNSURE_WIDTH`), the same as the maps drawn by ``bothrow map``.
"""

from __future__ import annotations

import logging
import threading
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from bothrow.store import RunInfo

__all__ = ["MapWorker", "map_figures", "unsure_regions"]

log = logging.getLogger(__name__)


def unsure_regions(s: np.ndarray, mask: np.ndarray) -> list[list[float]]:
    """The intervals ``[s_start, s_end]`` of the grid where ``mask`` holds.

    Example:
        >>> import numpy as np
        >>> unsure_regions(np.array([0.0, 0.1, 0.2, 0.3]), np.array([True, False, True, True]))
        [[0.0, 0.0], [0.2, 0.3]]
    """
    edges = np.flatnonzero(np.diff(np.concatenate([[0], np.asarray(mask, dtype=int), [0]])))
    return [[float(s[a]), float(s[b - 1])] for a, b in zip(edges[::2], edges[1::2], strict=True)]


def map_figures(m: Any, seq: int) -> dict[str, Any]:
    """Plain data of an :class:`~bothrow.maps.UncertaintyMap` for the page.

    Args:
        m: The map.
        seq: Sequence number of the last throw the model was fitted on.
    """
    from bothrow.maps import UNSURE_WIDTH

    s = m.s
    out: dict[str, Any] = {
        "seq": int(seq),
        "model": m.model,
        "controller": m.controller,
        "n_observations": int(m.n_observations),
        "has_uncertainty": bool(m.has_uncertainty),
        "context_name": m.context_name,
        "context_unit": m.context_unit,
        "s": s.tolist(),
        "probability": m.probability.tolist(),
        "best_actions": m.best_actions.tolist(),
        "action_names": list(m.action_names),
        "esr": float(np.mean(m.probability)),
        "lower": None,
        "upper": None,
        "esr_lower": None,
        "esr_upper": None,
        "band_width": None,
        "unsure": [],
        "teaches_most": None,
        "most_unsure": None,
        "unsure_width": UNSURE_WIDTH,
        "observed_s": m.observed_contexts[:, m.context_axis].tolist(),
        "observed_outcomes": m.observed_outcomes.tolist(),
    }
    width, teach = m.band_width, m.teaches_most()
    if m.has_uncertainty and width is not None and teach is not None:
        out.update(
            lower=m.lower.tolist(),
            upper=m.upper.tolist(),
            esr_lower=float(np.mean(m.lower)),
            esr_upper=float(np.mean(m.upper)),
            band_width=width.tolist(),
            unsure=unsure_regions(s, teach),
            teaches_most=teach.tolist(),
            most_unsure={"s": float(s[int(np.argmax(width))]), "width": float(np.max(width))},
        )
    return out


class MapWorker:
    """Refits the run's preset from the log and maps it, in a thread of its own.

    Args:
        store_path: The throw log (opened read-only, by this thread alone).
        info: The run.
        interval: Least seconds between two maps (None: no map at all).
        n_contexts: Points of the context grid.
        seed: Seed of the controller and of the map's optimiser restarts.
    """

    def __init__(
        self,
        store_path: str | Path,
        info: RunInfo,
        interval: float | None = 2.0,
        n_contexts: int = 41,
        seed: int = 0,
    ) -> None:
        self.store_path = str(store_path)
        self.info = info
        self.enabled = interval is not None
        self.interval = float(interval or 0.0)
        self.n_contexts = int(n_contexts)
        self.seed = int(seed)
        self.preset = str(info.config.get("preset") or "gp-ucb")
        self._lock = threading.Lock()
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._latest: dict[str, Any] | None = None
        self._history: list[dict[str, Any]] = []
        self.error: str | None = None
        self.maps = 0
        self._thread = threading.Thread(
            target=self._loop, name="bothrow-dashboard-map", daemon=True
        )

    def start(self) -> None:
        """Start the thread."""
        if not self.enabled:
            self.error = "the uncertainty map is off"
            return
        self._thread.start()

    def poke(self) -> None:
        """Say that new throws were stored (the thread maps again once ``interval`` has passed)."""
        self._wake.set()

    def close(self, timeout: float = 30.0) -> None:
        """Stop the thread (a map in progress finishes first)."""
        self._stop.set()
        self._wake.set()
        if self._thread.is_alive():
            self._thread.join(timeout)

    def latest(self) -> dict[str, Any] | None:
        """The newest map's figures (None before the first)."""
        with self._lock:
            return self._latest

    def history(self) -> list[dict[str, Any]]:
        """The predicted ESR of every map so far: ``seq``, ``esr``, ``esr_lower``, ``esr_upper``."""
        with self._lock:
            return list(self._history)

    def status(self) -> dict[str, Any]:
        """The worker's state for the page."""
        with self._lock:
            latest = self._latest
        return {
            "preset": self.preset,
            "maps": self.maps,
            "error": self.error,
            "seq": None if latest is None else latest["seq"],
            "fit_s": None if latest is None else latest.get("fit_s"),
            "map_s": None if latest is None else latest.get("map_s"),
        }

    def _loop(self) -> None:
        from bothrow._threads import one_thread

        try:
            with one_thread():
                self._work()
        except Exception as exc:  # noqa: BLE001 - the page shows it; serving goes on
            log.exception("the dashboard's map failed")
            self.error = f"{type(exc).__name__}: {exc}"

    def _work(self) -> None:
        from bothrow.controller import Controller
        from bothrow.maps import uncertainty_map
        from bothrow.store import Store

        ctrl = Controller.preset(self.preset, seed=self.seed, space=self.info.space, refit_every=0)
        fed, fitted_n = 0, 0
        with Store(self.store_path, read_only=True) as store:
            while not self._stop.is_set():
                for rec in store.iter_throws(self.info.id, after=fed):
                    ctrl.observe(rec.context, rec.action, rec.result, refit=False)
                    fed = rec.seq
                if ctrl.n_observations > fitted_n:
                    fitted_n = ctrl.n_observations
                    start = time.perf_counter()
                    with warnings.catch_warnings():
                        warnings.simplefilter("ignore")  # a failed fit keeps the last model
                        ctrl.refit()
                    fit_s = time.perf_counter() - start
                    if ctrl.model.is_fitted:
                        start = time.perf_counter()
                        m = uncertainty_map(
                            ctrl, n_contexts=self.n_contexts, n_heat_contexts=0, seed=self.seed
                        )
                        figures = map_figures(m, fed)
                        figures.update(fit_s=fit_s, map_s=time.perf_counter() - start)
                        with self._lock:
                            self._latest = figures
                            self._history.append(
                                {k: figures[k] for k in ("seq", "esr", "esr_lower", "esr_upper")}
                            )
                            self.maps += 1
                        self.error = None
                    elif ctrl.failed_refits:
                        self.error = f"the fit on {fitted_n} throws failed"
                    self._stop.wait(self.interval)
                self._wake.wait(self.interval)
                self._wake.clear()
