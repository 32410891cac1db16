"""The throughput study's summary: runs of several files merged, labelled and tabulated."""

from __future__ import annotations

import json

import pytest

from studies.throughput import merged_runs, summarise, table


def _learnt(objective: str, seed: int, codes: list[int]) -> dict:
    c = sum(codes) / len(codes)
    part = {"success": c, "sorted_per_min": 100.0 * c}
    return {
        "sim": "projectile",
        "objective": objective,
        "seed": seed,
        "codes": codes,
        "cycles": [0.3] * len(codes),
        "early": part,
        "late": part,
        "greedy": {**part, "cycle_s": 0.3},
    }


def _scripted(seed: int) -> dict:
    part = {"success": 1.0, "sorted_per_min": 98.0, "cycle_s": 0.61}
    return {"sim": "projectile", "objective": "pick-and-place", "seed": seed, "greedy": part}


def test_files_merge_once_per_world_policy_and_seed(tmp_path):
    a = [_learnt("fastest-above", 0, [1, 0]), _learnt("fastest-above", 1, [1, 1]), _scripted(0)]
    b = [_learnt("fastest-above q=0.1", 0, [1, 1]), _scripted(0), _scripted(1)]
    b.append(_learnt("success", 0, [1, 1]))
    again = [_learnt("fastest-above", 0, [0, 0])]  # the same run again: the first is kept
    paths = []
    for name, runs in (("a", a), ("b", b), ("c", again)):
        paths.append(tmp_path / f"{name}.json")
        paths[-1].write_text(json.dumps(runs))
    runs = merged_runs([str(p) for p in paths])
    assert [(r["objective"], r["seed"]) for r in runs] == [
        ("fastest-above", 0),
        ("fastest-above", 1),
        ("fastest-above q=0.1", 0),
        ("success", 0),
        ("pick-and-place", 0),
        ("pick-and-place", 1),
    ]
    summary = summarise(runs)
    assert list(summary) == [  # in the objectives' order, whatever the files' order
        "projectile/success",
        "projectile/fastest-above",
        "projectile/fastest-above q=0.1",
        "projectile/pick-and-place",
    ]
    assert summary["projectile/fastest-above"]["seeds"] == 2
    assert summary["projectile/fastest-above"]["greedy_success"] == pytest.approx(0.75)
    text = table(summary, early=2, dense=None, late=1)
    assert "success, first 2" in text and "success, last 1" in text
    assert "| projectile/fastest-above q=0.1 | 1 |" in text
