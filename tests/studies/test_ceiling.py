"""The ceiling of a world: the best true success probability a dense search finds."""

from __future__ import annotations

import json

import numpy as np
import pytest

from studies import common, physics
from studies import sample_efficiency as se


@pytest.mark.parametrize(
    ("world", "seed", "context"),
    [("prior", 3, -0.10432722794843552), ("mismatch", 1, -0.05612929363010097)],
)
def test_a_projectile_ceiling_bounds_every_action_of_a_small_grid(world, seed, context):
    cell = physics.make_world(world, seed)
    lo, hi = cell.space.action.lower_array, cell.space.action.upper_array
    axes = [np.linspace(lo[i], hi[i], 4) for i in range(3)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    A = np.vstack([grid, cell.space.action.sample(np.random.default_rng(0), 100)])
    p = cell.success_probability(np.full(len(A), context), A)
    (best,) = common.ceiling(cell, np.array([context]), seed, repeats=1)
    # Both below 1 here, so the bound is not met trivially; 1e-4 is the quadrature's error.
    assert p.max() < best < 1.0
    assert best >= p.max() - 1e-4


# Computed with the physics study's own ceiling() before it moved to studies.common.
BEFORE = [
    ("prior", 3, 8, [0.0728919630433329, 0.040055127345739905, -0.10432722794843552],
     [1.0, 1.0, 0.3728846995545307]),
    ("mismatch", 1, 8, [-0.05612929363010097, 0.04661854631415935, -0.06260924192967093],
     [0.9585247026500667, 1.0, 0.9616523728125594]),
    ("rim", 2, 2, [-0.15178071617508648, -0.19945569043192224], [1.0, 0.5]),
]  # fmt: skip


@pytest.mark.parametrize(("world", "seed", "repeats", "contexts", "expected"), BEFORE)
def test_the_shared_ceiling_gives_the_physics_study_its_former_figures(
    world, seed, repeats, contexts, expected
):
    assert physics.ceiling is common.ceiling
    cell = physics.make_world(world, seed)
    got = common.ceiling(cell, np.asarray(contexts), seed, repeats)
    if world != "rim":
        assert got.tolist() == expected
        return
    # A rim rollout is a contact simulation: its last bits differ between CPUs, and a stone
    # that grazes the rim may land on either side of it (this context gave 0.5 on the machine
    # that recorded it and 1.0 on another, with the code before and after the move). So the
    # rim ceiling is an estimate from `repeats` rollouts, each within one rollout of before.
    # The first context is far from the rim's edge: every rollout lands, on any machine.
    assert got[0] == expected[0] == 1.0
    assert np.all(np.abs(got * repeats - np.round(got * repeats)) < 1e-12)
    np.testing.assert_allclose(got, expected, atol=1.0 / repeats + 1e-12)


def test_a_sample_efficiency_run_saved_without_a_ceiling_still_summarises(tmp_path):
    argv = ["--presets", "gp-ucb", "--protocols", "sequential", "--seeds", "1", "--throws", "4",
            "--eval-every", "2", "--eval-contexts", "3", "--workers", "1",
            "--out", str(tmp_path)]  # fmt: skip
    assert se.main(argv) == 0
    folder = tmp_path / "sample-efficiency-projectile"
    (run,) = json.loads((folder / "runs.json").read_text())
    assert [[0, run["ceiling"]]] == json.loads((folder / "ceilings.json").read_text())["projectile"]
    assert 0.0 < run["ceiling"] <= 1.0
    table = (folder / "table.md").read_text()
    # An old run: no ceiling. Summarised alone, its ceiling columns read "-".
    del run["ceiling"]
    row = se.table({"sequential/gp-ucb": se.summarise([run])}).splitlines()[-1]
    cells = [c.strip() for c in row.split("|")[1:-1]]
    assert cells[3] == "-" and cells[5] == "-" and cells[11] == "-"
    # Through the study, the ceiling is computed again from the cell and the seed: same table.
    old = tmp_path / "old.json"
    old.write_text(json.dumps([run]))
    again = tmp_path / "again"
    argv = ["--presets", "gp-ucb", "--protocols", "sequential", "--eval-contexts", "3",
            "--from-runs", str(old), "--out", str(again)]  # fmt: skip
    assert se.main(argv) == 0
    assert (again / "sample-efficiency-projectile" / "table.md").read_text() == table


def test_a_physics_run_saved_without_a_ceiling_gets_the_same_one_back(tmp_path):
    run = physics.run_world("prior", "gp", 3, 2, 2, 10, 4, 1, (0.105, 0.135))
    old = dict(run)
    del old["ceiling"]
    path = tmp_path / "old.json"
    path.write_text(json.dumps(old))
    argv = ["--eval-contexts", "4", "--from-runs", str(path), "--out", str(tmp_path)]
    assert physics.main(argv) == 0
    summary = json.loads((tmp_path / "physics" / "summary.json").read_text())
    assert summary["prior/gp"]["ceiling"] == run["ceiling"] < 1.0


def test_ceiling_only_prints_each_world_without_running_a_controller(tmp_path, capsys):
    argv = ["--ceiling-only", "--worlds", "prior", "mismatch", "--seeds", "2", "--first-seed", "2",
            "--eval-contexts", "2", "--workers", "1", "--out", str(tmp_path)]  # fmt: skip
    assert physics.main(argv) == 0
    out = capsys.readouterr().out
    assert "| prior | 2-3 |" in out and "| mismatch | 2-3 |" in out
    saved = json.loads((tmp_path / "physics" / "ceilings.json").read_text())
    assert [s for s, _ in saved["prior"]] == [2, 3]
    assert saved["prior"][0][1] == physics.world_ceiling("prior", 2, 2, 8, (0.105, 0.135))
    assert not (tmp_path / "physics" / "runs").exists()
