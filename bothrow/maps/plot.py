"""The maps as figures (matplotlib's object-oriented API, imported only when drawing)."""

from __future__ import annotations

import os
from typing import Any

import numpy as np

from bothrow.errors import InvalidInput
from bothrow.maps.compute import UNSURE_WIDTH, DistanceMap, UncertaintyMap, band_name

__all__ = ["plot_distance", "plot_heat", "plot_map"]


def _display(unit: str) -> tuple[float, str]:
    """Scale and unit for people: seconds are shown in milliseconds."""
    return (1000.0, "ms") if unit == "s" else (1.0, unit)


def _figure(width: float, height: float) -> Any:
    # The object-oriented API without pyplot: no global backend or figure registry is touched.
    from matplotlib.figure import Figure

    return Figure(figsize=(width, height), dpi=110, layout="constrained")


def _spans(
    ax: Any, x: np.ndarray, mask: np.ndarray, label: str | None = None, **style: Any
) -> None:
    """Span the runs of ``x`` where ``mask`` holds, behind the curves (one legend entry)."""
    edges = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(int), [0]])))
    for start, stop in zip(edges[::2], edges[1::2], strict=True):
        ax.axvspan(x[start], x[stop - 1], lw=0, zorder=0, label=label, **style)
        label = None


def _shade(ax: Any, x: np.ndarray, mask: np.ndarray, label: str | None = None) -> None:
    """Shade where throws would teach the controller most."""
    _spans(ax, x, mask, label, color="C1", alpha=0.2)


def _no_band_note(ax: Any, model: str) -> None:
    # An empty handle puts the note in the legend, where it cannot cover the curves.
    ax.plot([], [], " ", label=f"no credible band: {model!r} has no posterior uncertainty")


def plot_map(
    m: UncertaintyMap, path: str | os.PathLike[str] | None = None, title: str | None = None
) -> Any:
    """Draw the greedy-action curves against the context.

    Panels: the probability with its band (and the truth); how sure the controller is, as the
    band's width beside the latent posterior standard deviation, with the contexts where throws
    would teach the controller most (:meth:`UncertaintyMap.teaches_most`) shaded in both; the
    learnt cycle time at the greedy action on the first panel's right axis, where the model
    carries one; and the greedy action per dimension.

    Args:
        m: The map.
        path: Where to save a PNG (None: only return the figure).
        title: Figure title (default: the controller's name and training set size).

    Returns:
        The matplotlib :class:`~matplotlib.figure.Figure`.
    """
    d_a = len(m.action_names)
    fig = _figure(3.2 * max(d_a, 3), 6.2)
    grid = fig.add_gridspec(2, max(d_a, 3))
    cols = max(d_a, 3)
    cs, cu = _display(m.context_unit)
    s = m.s * cs
    ax = fig.add_subplot(grid[0, : cols - 1])
    if m.has_uncertainty and m.lower is not None and m.upper is not None:
        ax.fill_between(
            s, m.lower, m.upper, color="C0", alpha=0.25, lw=0, label=f"{band_name(m.level)} band"
        )
    ax.plot(s, m.probability, color="C0", lw=2, label="model P(success)")
    if m.true_probability is not None:
        ax.plot(s, m.true_probability, color="k", lw=1.2, ls="--", label="true P(success)")
    if not m.has_uncertainty:
        _no_band_note(ax, m.model)
    ax.set_ylim(-0.02, 1.02)
    ax.set_xlabel(f"{m.context_name} [{cu}]")
    ax.set_ylabel("P(success) at the greedy action")
    ax.legend(loc="lower left", fontsize=8, ncol=2)
    ax.grid(alpha=0.3)

    teach = m.teaches_most()
    if teach is not None:
        _shade(ax, s, teach)

    if m.cycle_time is not None:
        twin = ax.twinx()
        twin.plot(s, 1e3 * m.cycle_time, color="C4", lw=1.5, label="learnt cycle time")
        if m.true_cycle_time is not None:
            twin.plot(s, 1e3 * m.true_cycle_time, color="C4", ls="--", lw=1, label="true")
        twin.set_ylabel("cycle time at the greedy action [ms]", color="C4")
        twin.legend(fontsize=7, loc="upper right")
    ax = fig.add_subplot(grid[0, cols - 1])
    width = m.band_width
    if m.has_uncertainty and width is not None and teach is not None:
        ax.plot(s, width, color="C0", lw=2, label=f"width of the {band_name(m.level)} band")
        _shade(ax, s, teach, label="throws here would teach\nthe controller most")
        ax.axhline(UNSURE_WIDTH, color="0.5", lw=0.8, ls=":", label=f"unsure above {UNSURE_WIDTH}")
        ax.set_ylabel("band width of P(success)")
        ax.set_ylim(0.0, 1.02)
        latent = ax.twinx()
        latent.plot(s, m.latent_std, color="C3", lw=1, ls="--")
        latent.set_ylabel("latent posterior std (dashed)", color="C3")
        latent.tick_params(axis="y", colors="C3")
        ax.legend(loc="upper left", fontsize=7)
    else:
        ax.plot(s, m.latent_std, color="C3", lw=1.5)
        ax.set_ylabel("latent posterior std")
        ax.text(0.5, 0.75, "no uncertainty", transform=ax.transAxes, ha="center", color="0.3")
    ax.set_xlabel(f"{m.context_name} [{cu}]")
    ax.grid(alpha=0.3)

    ok = m.observed_outcomes > 0.5
    so = m.observed_contexts[:, m.context_axis] * cs
    for j, (name, unit) in enumerate(zip(m.action_names, m.action_units, strict=True)):
        scale, shown = _display(unit)
        ax = fig.add_subplot(grid[1, j])
        ax.scatter(
            so[ok],
            m.observed_actions[ok, j] * scale,
            s=6,
            color="C2",
            alpha=0.4,
            label="observed successes",
        )
        ax.plot(s, m.best_actions[:, j] * scale, color="k", lw=1.5, label="greedy action")
        ax.set_xlabel(f"{m.context_name} [{cu}]")
        ax.set_ylabel(f"{name} [{shown}]")
        ax.grid(alpha=0.3)
        if j == 0:
            ax.legend(fontsize=7, loc="best")
    fig.suptitle(title or f"{m.controller or m.model} after {m.n_observations} throws")
    if path is not None:
        fig.savefig(path)
    return fig


def plot_heat(
    m: UncertaintyMap, path: str | os.PathLike[str] | None = None, title: str | None = None
) -> Any:
    """Draw the heat maps over the context and each action dimension.

    Per action dimension: the probability, the band's width and the truth (when known), with
    the observed throws overlaid.

    Observed throws are drawn at their own context and action value (circles: successes,
    crosses: failures); their other action dimensions are not those of the slice.

    Args:
        m: The map (with heat maps).
        path: Where to save a PNG (None: only return the figure).
        title: Figure title.

    Returns:
        The matplotlib :class:`~matplotlib.figure.Figure`.

    Raises:
        InvalidInput: If the map has no heat maps.
    """
    if not m.heat:
        raise InvalidInput("this map has no heat maps (n_heat_contexts=0)")
    truth = all(h.true_probability is not None for h in m.heat)
    n_cols = 3 if truth else 2
    fig = _figure(4.0 * n_cols, 3.0 * len(m.heat))
    cs, cu = _display(m.context_unit)
    so = m.observed_contexts[:, m.context_axis] * cs
    ok = m.observed_outcomes > 0.5
    width_max = max(
        (float(np.max(h.band_width)) for h in m.heat if h.band_width is not None), default=1.0
    )
    for r, h in enumerate(m.heat):
        scale, shown = _display(h.unit)
        j = m.action_names.index(h.action)
        extent = (
            h.contexts[0] * cs,
            h.contexts[-1] * cs,
            h.values[0] * scale,
            h.values[-1] * scale,
        )
        panels: list[tuple[str, np.ndarray | None, str, float]] = [
            ("model P(success)", h.probability, "viridis", 1.0),
            (f"{band_name(m.level)} band width", h.band_width, "magma", width_max),
        ]
        if truth:
            panels.append(("true P(success)", h.true_probability, "viridis", 1.0))
        for c, (label, data, cmap, vmax) in enumerate(panels):
            ax = fig.add_subplot(len(m.heat), n_cols, r * n_cols + c + 1)
            if data is None:
                ax.text(
                    0.5,
                    0.5,
                    f"no band:\n{m.model!r} has no uncertainty",
                    transform=ax.transAxes,
                    ha="center",
                    va="center",
                    color="0.3",
                )
            else:
                im = ax.imshow(
                    data,
                    origin="lower",
                    aspect="auto",
                    extent=extent,
                    cmap=cmap,
                    vmin=0.0,
                    vmax=vmax,
                    interpolation="nearest",
                )
                fig.colorbar(im, ax=ax, shrink=0.85)
            greedy = np.interp(h.contexts, m.s, m.best_actions[:, j])
            ax.plot(h.contexts * cs, greedy * scale, color="w", lw=1, ls=":")
            ax.scatter(
                so[ok],
                m.observed_actions[ok, j] * scale,
                s=7,
                facecolor="none",
                edgecolor="w",
                lw=0.6,
            )
            ax.scatter(
                so[~ok], m.observed_actions[~ok, j] * scale, s=7, marker="x", color="r", lw=0.6
            )
            ax.set_xlim(extent[0], extent[1])
            ax.set_ylim(extent[2], extent[3])
            ax.set_title(f"{label}  ({h.action} slice)", fontsize=9)
            ax.set_xlabel(f"{m.context_name} [{cu}]")
            ax.set_ylabel(f"{h.action} [{shown}]")
    fig.suptitle(
        title
        or f"{m.controller or m.model} after {m.n_observations} throws: other action dims at "
        "their greedy values"
        " (dotted: greedy action; o success, x failure)",
        fontsize=10,
    )
    if path is not None:
        fig.savefig(path)
    return fig


def plot_distance(
    d: DistanceMap, path: str | os.PathLike[str] | None = None, title: str | None = None
) -> Any:
    """Draw the paper's Fig. 5: probability at the greedy action against the bucket distance.

    The distance axis runs as the context plots' ``s`` axis does, the bucket on the right
    (``distance = bucket_near - s``). Where the map extrapolates beyond the belt the background
    is hatched, so the band stays as visible there as on the belt.

    Args:
        d: The distance map.
        path: Where to save a PNG (None: only return the figure).
        title: Figure title.

    Returns:
        The matplotlib :class:`~matplotlib.figure.Figure`.
    """
    fig = _figure(6.4, 3.8)
    ax = fig.add_subplot(1, 1, 1)
    order = np.argsort(d.distance)
    x = d.distance[order]
    if d.lower is not None and d.upper is not None:
        ax.fill_between(
            x,
            d.lower[order],
            d.upper[order],
            color="C0",
            alpha=0.25,
            lw=0,
            label=f"{band_name(d.level)} band",
        )
    else:
        _no_band_note(ax, d.model)
    ax.plot(x, d.probability[order], color="C0", lw=2, label="model P(success)")
    if d.true_probability is not None:
        ax.plot(x, d.true_probability[order], color="k", ls="--", lw=1.2, label="true P(success)")
    off = ~d.inside[order]
    if off.any() and not off.all():
        label = "beyond the belt (extrapolated)"
        _spans(ax, x, off, label, facecolor="none", edgecolor="0.75", hatch="//")
    ax.set_xlim(x[-1], x[0])  # as the s axis runs: far from the bucket left, near it right
    ax.set_xlabel("distance from the bucket's near wall [m] (the bucket on the right)")
    ax.set_ylabel("P(success) at the greedy action")
    ax.set_ylim(-0.02, 1.02)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="lower left")
    name = d.controller or d.model
    ax.set_title(title or f"{name} after {d.n_observations} throws", fontsize=10)
    if path is not None:
        fig.savefig(path)
    return fig
