"""The maps as data files: CSV tables and a JSON summary (see :func:`save_map`)."""

from __future__ import annotations

import csv
import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from bothrow.maps.compute import DistanceMap, UncertaintyMap

__all__ = ["save_map"]


def _write_csv(path: Path, header: list[str], rows: Any) -> None:
    with path.open("w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(header)
        for row in rows:
            writer.writerow(["" if v is None else f"{v:.6g}" for v in row])


def save_map(
    m: UncertaintyMap, directory: str | os.PathLike[str], distance: DistanceMap | None = None
) -> dict[str, Path]:
    """Write a map as data (CSV and JSON).

    Files: ``map.csv`` (the greedy-action curves), ``heat.csv`` (long format),
    ``observed.csv``, ``distance.csv`` (when given) and ``summary.json``.

    Actions and contexts are written in SI units (seconds, metres).

    Args:
        m: The map.
        directory: Output folder (created).
        distance: The Fig. 5 map to save alongside.

    Returns:
        The written paths by name.
    """
    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    paths: dict[str, Path] = {}
    none = [None] * len(m.s)
    lower = none if m.lower is None else m.lower
    upper = none if m.upper is None else m.upper
    true_p = none if m.true_probability is None else m.true_probability
    cycle = none if m.cycle_time is None else m.cycle_time
    true_cycle = none if m.true_cycle_time is None else m.true_cycle_time
    paths["map"] = out / "map.csv"
    _write_csv(
        paths["map"],
        [
            *m.context_columns,
            *m.action_names,
            "probability",
            "lower",
            "upper",
            "latent_mean",
            "latent_std",
            "true_probability",
            "cycle_time_s",
            "true_cycle_time_s",
        ],
        (
            [*m.contexts[i], *m.best_actions[i], m.probability[i], lower[i], upper[i]]
            + [m.latent_mean[i], m.latent_std[i], true_p[i], cycle[i], true_cycle[i]]
            for i in range(len(m.s))
        ),
    )
    if m.heat:
        paths["heat"] = out / "heat.csv"
        rows = []
        for h in m.heat:
            k, n_c = h.probability.shape
            for i in range(k):
                for c in range(n_c):
                    rows.append(
                        [
                            h.action,
                            h.contexts[c],
                            h.values[i],
                            h.probability[i, c],
                            None if h.lower is None else h.lower[i, c],
                            None if h.upper is None else h.upper[i, c],
                            h.latent_std[i, c],
                            None if h.true_probability is None else h.true_probability[i, c],
                        ]
                    )
        with paths["heat"].open("w", newline="") as fh:
            writer = csv.writer(fh)
            writer.writerow(
                ["action", m.context_name, "value", "probability", "lower", "upper"]
                + ["latent_std", "true_probability"]
            )
            for r in rows:
                writer.writerow([r[0]] + ["" if v is None else f"{v:.6g}" for v in r[1:]])
    paths["observed"] = out / "observed.csv"
    _write_csv(
        paths["observed"],
        [*m.context_columns, *m.action_names, "outcome"],
        (
            [*m.observed_contexts[i], *m.observed_actions[i], m.observed_outcomes[i]]
            for i in range(len(m.observed_outcomes))
        ),
    )
    summary = m.summary()
    if distance is not None:
        paths["distance"] = out / "distance.csv"
        dn: list[float | None] = [None] * len(distance.distance)
        dlo = dn if distance.lower is None else list(distance.lower)
        dhi = dn if distance.upper is None else list(distance.upper)
        dtrue = dn
        if distance.true_probability is not None:
            dtrue = [float(v) if np.isfinite(v) else None for v in distance.true_probability]
        _write_csv(
            paths["distance"],
            ["distance", "s", "on_belt", "probability", "lower", "upper", "true_probability"],
            (
                [
                    distance.distance[i],
                    distance.contexts[i],
                    int(distance.inside[i]),
                    distance.probability[i],
                    dlo[i],
                    dhi[i],
                    dtrue[i],
                ]
                for i in range(len(distance.distance))
            ),
        )
        summary["distance"] = {
            "bucket_near": distance.bucket_near,
            "min_distance": float(distance.distance.min()),
            "max_distance": float(distance.distance.max()),
            "mean_probability_on_belt": float(np.mean(distance.probability[distance.inside])),
        }
    paths["summary"] = out / "summary.json"
    paths["summary"].write_text(json.dumps(summary, indent=2) + "\n")
    return paths
