import numpy as np
import pytest

from bothrow.cell.registry import open_cell
from bothrow.errors import InvalidInput
from sims.drift import Drift
from sims.projectile import ProjectileCell
from sims.rim import RimCell


def test_offsets_of_each_kind():
    step = Drift.parse("step-delay@10")
    assert step.offset(9) == 0.0 and step.offset(10) == pytest.approx(0.008)
    ramp = Drift.parse("ramp-delay@10")
    assert ramp.offset(10) == 0.0
    assert ramp.offset(1010) == pytest.approx(0.005)
    assert ramp.offset(5000) == pytest.approx(0.010)
    assert Drift.parse("bucket@3", size=-0.02).offset(3) == pytest.approx(-0.02)


@pytest.mark.parametrize("spec", ["step@1", "step-delay", "step-delay@0", "step-delay@x"], ids=str)
def test_bad_drift_specs_are_refused(spec):
    with pytest.raises(InvalidInput, match="drift"):
        Drift.parse(spec)


def _outcomes(cell, n, seed=5):
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        s = cell.next_object()
        a = cell.space.action.sample(rng)
        r = cell.throw(s, a)
        out.append((r.code, round(r.details.get("landing_x", r.details.get("rest_x") or 0.0), 9)))
    return out


@pytest.mark.parametrize("drift", ["step-delay@20", "ramp-delay@5", "bucket@20"], ids=str)
def test_projectile_drift_is_deterministic_by_seed_and_starts_at_its_throw(drift):
    a = _outcomes(ProjectileCell(seed=3, drift=drift, drift_throws=50), 60)
    b = _outcomes(ProjectileCell(seed=3, drift=drift, drift_throws=50), 60)
    plain = _outcomes(ProjectileCell(seed=3), 60)
    assert a == b
    at = Drift.parse(drift).at
    assert a[: at - 1] == plain[: at - 1]
    assert a[at - 1 :] != plain[at - 1 :]


def test_delay_step_moves_the_delay_and_bucket_drift_moves_the_bucket():
    cell = ProjectileCell(seed=0, drift="step-delay@2")
    assert cell.config.move.delay_low == pytest.approx(0.080)
    cell.throw(cell.next_object(), [0.08, 0.07, 0.06])
    assert cell.config.move.delay_low == pytest.approx(0.088)
    assert cell.config.move.delay_high == pytest.approx(0.098)
    moved = ProjectileCell(seed=0, drift="bucket@1")
    assert moved.config.bucket_near == pytest.approx(0.28)
    assert moved.base_config.bucket_near == pytest.approx(0.25)


def test_rim_drift_is_deterministic_and_moves_the_bucket_walls():
    a = _outcomes(RimCell(seed=1, drift="bucket@3", drift_size=0.05), 6)
    b = _outcomes(RimCell(seed=1, drift="bucket@3", drift_size=0.05), 6)
    assert a == b
    cell = RimCell(seed=1, drift="bucket@2", drift_size=0.05)
    cell.throw(cell.next_object(), [0.08, 0.07, 0.06])
    assert cell.config.bucket_near == pytest.approx(0.30)


def test_cell_spec_options_reach_the_simulator():
    cell = open_cell("sim:projectile:drift=step-delay@100,drift_size=0.004", seed=0)
    assert cell.drift == Drift("step-delay", 100, 0.004)
    with pytest.raises(InvalidInput, match="unexpected keyword"):
        open_cell("sim:projectile:drfit=step-delay@100", seed=0)
    with pytest.raises(InvalidInput, match="drift_size"):
        open_cell("sim:projectile:drift_size=0.1", seed=0)
