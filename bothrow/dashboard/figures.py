"""The dashboard's figures, drawn with matplotlib (already a bothrow dependency) as SVG.

Each function takes the page's plain data (:meth:`RunState.snapshot` and friends) and returns
SVG bytes; figures are drawn in the dashboard's process only, never in the learning loop's.
Text stays text in the SVG (``svg.fonttype: none``), so a figure is a few tens of kB.
"""

from __future__ import annotations

import io
from typing import Any

import numpy as np

__all__ = ["learning_svg", "map_svg", "split_svg"]

_COLOURS = {
    "decision": "#4c72b0",
    "robot": "#8c8c8c",
    "detect": "#55a868",
    "commit": "#c44e52",
    "refit": "#dd8452",
    "table": "#8172b3",
}


def _figure(width: float, height: float) -> Any:
    from matplotlib.figure import Figure

    return Figure(figsize=(width, height), dpi=100, layout="constrained")


def _svg(fig: Any) -> bytes:
    import matplotlib

    buf = io.BytesIO()
    with matplotlib.rc_context({"svg.fonttype": "none", "svg.hashsalt": "bothrow"}):
        fig.savefig(buf, format="svg", metadata={"Date": None})
    return buf.getvalue()


def _empty(ax: Any, text: str) -> None:
    ax.text(0.5, 0.5, text, ha="center", va="center", transform=ax.transAxes, color="#666")
    ax.set_xticks([])
    ax.set_yticks([])


def learning_svg(curve: dict[str, list[Any]], history: list[dict[str, Any]], window: int) -> bytes:
    """The learning curve.

    Success over the last ``window`` known outcomes against the throw, with the predicted
    probability of the same throws and the greedy policy's predicted ESR at each map.
    """
    fig = _figure(6.4, 3.0)
    ax = fig.add_subplot()
    if not curve["seq"]:
        _empty(ax, "no known outcome yet")
        return _svg(fig)
    ax.plot(curve["seq"], curve["rate"], color="#4c72b0", label=f"success, last {window} throws")
    pred = [np.nan if v is None else v for v in curve["predicted"]]
    if not np.all(np.isnan(pred)):
        ax.plot(
            curve["seq"],
            pred,
            color="#4c72b0",
            ls=":",
            label="predicted P(success) of those throws",
        )
    if history:
        seq = [h["seq"] for h in history]
        esr = [h["esr"] for h in history]
        ax.plot(seq, esr, color="#c44e52", marker=".", label="greedy policy's predicted ESR")
        if history[-1]["esr_lower"] is not None:
            lo = [np.nan if h["esr_lower"] is None else h["esr_lower"] for h in history]
            hi = [np.nan if h["esr_upper"] is None else h["esr_upper"] for h in history]
            ax.fill_between(seq, lo, hi, color="#c44e52", alpha=0.15, lw=0, label="5-95% band")
    ax.set_ylim(-0.02, 1.02)
    ax.set_xlabel("throw")
    ax.set_ylabel("success rate")
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right", fontsize=8)
    return _svg(fig)


def split_svg(records: list[dict[str, Any]]) -> bytes:
    """The time split of each of the last throws, ms, stacked (``records``: seq and phases)."""
    fig = _figure(6.4, 2.6)
    ax = fig.add_subplot()
    if not records:
        _empty(ax, "no throw yet")
        return _svg(fig)
    seq = np.array([r["seq"] for r in records])
    bottom = np.zeros(len(records))
    for name, colour in _COLOURS.items():
        v = np.array([1e3 * (r[name] or 0.0) for r in records])
        if np.any(v > 0):
            ax.bar(seq, v, bottom=bottom, width=1.0, color=colour, label=name, lw=0)
            bottom += v
    ax.set_xlabel("throw")
    ax.set_ylabel("ms")
    ax.grid(alpha=0.3, axis="y")
    ax.legend(loc="upper left", fontsize=7, ncols=6)
    return _svg(fig)


def map_svg(m: dict[str, Any] | None, last_context: float | None = None) -> bytes:
    """The uncertainty map.

    P(success) of the greedy throw along the conveyor width with its band, and the band's
    width, shaded where throws would teach the controller most
    (:meth:`bothrow.maps.UncertaintyMap.teaches_most`).
    """
    fig = _figure(6.4, 4.0)
    top, bottom = fig.subplots(2, 1, sharex=True, height_ratios=(3, 1.6))
    if m is None:
        _empty(top, "no model yet: waiting for the first known outcomes")
        bottom.set_visible(False)
        return _svg(fig)
    s = 100.0 * np.asarray(m["s"])  # cm across the belt
    p = np.asarray(m["probability"])
    top.plot(s, p, color="#4c72b0", label="P(success) of the greedy throw")
    if m["lower"] is not None:
        top.fill_between(s, m["lower"], m["upper"], color="#4c72b0", alpha=0.2, lw=0, label="5-95%")
    obs_s = 100.0 * np.asarray(m["observed_s"])
    obs_y = np.asarray(m["observed_outcomes"])
    top.plot(obs_s[obs_y == 1], np.full((obs_y == 1).sum(), 1.04), "|", color="#55a868", ms=6)
    top.plot(obs_s[obs_y == 0], np.full((obs_y == 0).sum(), -0.04), "|", color="#c44e52", ms=6)
    if last_context is not None:
        top.axvline(100.0 * last_context, color="#333", lw=0.8, ls="--", label="last throw")
    top.set_ylim(-0.08, 1.08)
    top.set_ylabel("P(success)")
    top.grid(alpha=0.3)
    top.legend(loc="lower left", fontsize=7)
    top.set_title(
        f"{m['controller']} refitted on {m['n_observations']} throws "
        "(ticks: successes above, misses below)",
        fontsize=9,
    )
    if m["band_width"] is not None:
        width = np.asarray(m["band_width"])
        bottom.plot(s, width, color="#dd8452")
        unsure = m["unsure_width"]
        bottom.axhline(unsure, color="#999", lw=0.8, ls=":", label=f"unsure above {unsure}")
        bottom.fill_between(
            s,
            0,
            width,
            where=np.asarray(m["teaches_most"], dtype=bool),
            color="#dd8452",
            alpha=0.3,
            lw=0,
            label="throws here would teach the controller most",
        )
        bottom.set_ylim(0, max(1.0, float(width.max()) * 1.05))
        bottom.legend(loc="upper left", fontsize=7)
        bottom.set_ylabel("band width")
    else:
        _empty(bottom, f"{m['model']} has no credible band")
    bottom.set_xlabel(f"{m['context_name']}: position across the belt, cm")
    bottom.grid(alpha=0.3)
    return _svg(fig)
