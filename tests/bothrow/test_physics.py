import dataclasses
import json
import math

import numpy as np
import pytest
import torch

from bothrow import InvalidInput
from bothrow.physics import CellDescription, PriorRange, landing, paper_cell

T64 = torch.float64


def _land(desc, s, t, y, z, delay, v=4.0, a=40.0):
    args = (torch.tensor(x, dtype=T64) for x in (s, t, y, z, delay, v, a))
    return float(landing(desc, *args))


def test_landing_hand_computed_cycloidal():
    # The simulator's hand-computed throw (tests/sims/test_projectile.py): s = 0, t = 60 ms,
    # y = 0.06 m, z = 0.08 m, release 85 ms after the open command -> 0.373227 m.
    assert _land(paper_cell(), 0.0, 0.060, 0.06, 0.08, 0.085) == pytest.approx(0.373227, abs=1e-5)


def test_landing_hand_computed_minimum_jerk():
    # Same throw, minimum-jerk law: T = max(15/8 D / v, sqrt(10/sqrt(3) D / a)) = 0.120141 s;
    # sigma = 0.070 / T = 0.582653, u = 0.652173, du/dtau = 14.76545;
    # x = 0.039130, h = 0.102174, vx = 0.885927, vh = 1.181236; flight 0.356455 s;
    # landing 0.039130 + 0.885927 * 0.356455 = 0.354920 m.
    desc = CellDescription(motion="minimum-jerk")
    assert _land(desc, 0.0, 0.060, 0.06, 0.08, 0.085) == pytest.approx(0.354920, abs=2e-5)


@pytest.mark.parametrize("profile", ["cycloidal", "minimum-jerk"])
def test_landing_matches_the_simulator(profile):
    from sims.motion import ThrowMove
    from sims.projectile import ProjectileCell, ProjectileConfig

    move = ThrowMove(max_speed=3.5, max_acceleration=45.0, latency=0.07, profile=profile)
    cell = ProjectileCell(config=ProjectileConfig(move=move))
    desc = CellDescription(motion=profile, move_latency=0.07)
    rng = np.random.default_rng(0)
    S = rng.uniform(-0.2, 0.2, 50)
    A = cell.space.action.sample(rng, 50)
    delay = rng.uniform(0.04, 0.12, 50)
    ref = cell.landing(S, A, delay)
    got = landing(
        desc,
        *(torch.as_tensor(v) for v in (S, A[:, 0], A[:, 1], A[:, 2], delay)),
        torch.tensor(3.5, dtype=T64),
        torch.tensor(45.0, dtype=T64),
    )
    np.testing.assert_allclose(got.numpy(), ref, atol=1e-9)


def test_landing_is_differentiable_in_the_action():
    t = torch.tensor(0.08, dtype=T64, requires_grad=True)
    x = landing(
        paper_cell(),
        *(torch.tensor(v, dtype=T64) for v in (0.0,)),
        t,
        *(torch.tensor(v, dtype=T64) for v in (0.07, 0.06, 0.085, 4.0, 40.0)),
    )
    x.backward()
    assert t.grad is not None and math.isfinite(float(t.grad)) and float(t.grad) != 0.0


def test_paper_cell_file():
    d = paper_cell()
    assert d.name == "paper"
    assert (d.bucket_near.low, d.bucket_near.high) == pytest.approx((0.20, 0.30))
    assert (d.release_latency.low, d.release_latency.high) == pytest.approx((0.040, 0.120))
    assert (d.release_spread.low, d.release_spread.high) == pytest.approx((0.0, 0.020))
    assert (d.max_speed.low, d.max_speed.high) == pytest.approx((3.2, 4.8))
    assert d.move_latency == pytest.approx(0.075)


def _file_dict():
    return {
        "cell": {
            "name": "x",
            "pick_height": 0.05,
            "rim_height": -0.1,
            "object_radius": 0.015,
            "move_latency_ms": 75,
            "motion": "cycloidal",
        },
        "bucket": {"near": 0.25, "far": 0.40, "tolerance": 0.05},
        "release": {"latency_ms": [40, 120], "spread_ms": [0, 20]},
        "limits": {"max_speed": 4.0, "max_acceleration": 40.0, "tolerance": 0.2},
    }


def test_json_and_toml_files_load_the_same(tmp_path):
    p = tmp_path / "cell.json"
    p.write_text(json.dumps(_file_dict()))
    from_json = CellDescription.load(p)
    toml = tmp_path / "cell.toml"
    toml.write_text(
        '[cell]\nname = "x"\npick_height = 0.05\nrim_height = -0.1\nobject_radius = 0.015\n'
        'move_latency_ms = 75\nmotion = "cycloidal"\n[bucket]\nnear = 0.25\nfar = 0.40\n'
        "tolerance = 0.05\n[release]\nlatency_ms = [40, 120]\nspread_ms = [0, 20]\n"
        "[limits]\nmax_speed = 4.0\nmax_acceleration = 40.0\ntolerance = 0.2\n"
    )
    assert CellDescription.load(toml) == from_json


@pytest.mark.parametrize(
    ("section", "key", "value", "message"),
    [
        ("bucket", "near", "far", "bucket.near='far'"),
        ("bucket", "tolerance", -0.01, "bucket.tolerance=-0.01"),
        ("release", "latency_ms", [120, 40], "high < low"),
        ("release", "spread_ms", 5, "spread_ms=5"),
        ("limits", "tolerance", 1.5, "limits.tolerance=1.5"),
        ("limits", "max_speed", 0, "limits.max_speed=0"),
        ("cell", "motion", "trapezoid", "cell.motion='trapezoid'"),
        ("cell", "colour", "red", "unknown key(s) colour"),
        ("cell", "rim_height", float("nan"), "cell.rim_height=nan"),
        ("bucket", "far", 0.27, "overlaps"),
    ],
)
def test_bad_files_name_the_bad_value(tmp_path, section, key, value, message):
    data = _file_dict()
    data[section][key] = value
    p = tmp_path / "cell.json"
    p.write_text(json.dumps(data))
    with pytest.raises(InvalidInput, match=message.replace("(", r"\(").replace(")", r"\)")):
        CellDescription.load(p)


def test_missing_section_and_file(tmp_path):
    data = _file_dict()
    del data["limits"]
    p = tmp_path / "cell.json"
    p.write_text(json.dumps(data))
    with pytest.raises(InvalidInput, match=r"\[limits\] is missing"):
        CellDescription.load(p)
    with pytest.raises(InvalidInput, match="does not exist"):
        CellDescription.load(tmp_path / "nope.toml")
    bad = tmp_path / "cell.toml"
    bad.write_text("[cell\n")
    with pytest.raises(InvalidInput, match="does not parse"):
        CellDescription.load(bad)


def test_prior_range_and_theta_mapping():
    with pytest.raises(InvalidInput):
        PriorRange(1.0, 0.0)
    d = paper_cell()
    theta = d.theta_from_unit(torch.tensor([[0.0] * 6, [1.0] * 6], dtype=T64))
    assert theta[0].tolist() == pytest.approx([p.low for p in d.priors])
    assert theta[1].tolist() == pytest.approx([p.high for p in d.priors])


def test_doubted_priors_widen_each_range_by_its_width():
    d = paper_cell()
    U = torch.tensor([[0.0] * 6, [1.0] * 6], dtype=T64)
    lo, hi = d.theta_from_unit(U, doubted=True)
    # Walls: +-10 cm more; latency 0 (floor) to 200 ms; spread 0 to 40 ms; limits from half
    # the stated low (the floor) to the high plus the width.
    assert lo.tolist() == pytest.approx([0.10, 0.25, 0.0, 0.0, 1.6, 16.0])
    assert hi.tolist() == pytest.approx([0.40, 0.55, 0.200, 0.040, 6.4, 64.0])
    # Uniform points are draws of the doubted prior: the stated range is twice as dense as
    # the widening, so it holds 1 / (1 + 0.5 + 0.5) of an uncut range's mass (the walls), and
    # 1 / 1.75 of the latency's (its lower widening cut to 40 ms) and 1 / 1.5 of the spread's.
    theta = d.theta_from_unit(
        torch.rand(200_000, 6, generator=torch.Generator().manual_seed(0), dtype=T64), True
    )
    low = torch.tensor([p.low for p in d.priors], dtype=T64)
    high = torch.tensor([p.high for p in d.priors], dtype=T64)
    inside = ((theta >= low) & (theta <= high)).double().mean(0)
    expected = [0.5, 0.5, 1 / 1.75, 1 / 1.5, 0.5, 0.5]
    assert inside.tolist() == pytest.approx(expected, abs=0.005)
    # Monotone in each coordinate, and a fixed value stays fixed.
    u = torch.linspace(0, 1, 101, dtype=T64).unsqueeze(-1).expand(-1, 6)
    assert bool((d.theta_from_unit(u, True).diff(dim=0) >= 0).all())
    fixed = dataclasses.replace(d, release_spread=PriorRange(0.01, 0.01))
    assert bool((fixed.theta_from_unit(u, True)[:, 3] == 0.01).all())


def test_range_doubt_is_validated_and_read_from_the_file(tmp_path):
    with pytest.raises(InvalidInput, match="range_doubt=1.0"):
        dataclasses.replace(paper_cell(), range_doubt=1.0)
    data = _file_dict()
    data["model"] = {"range_doubt": 0.0}
    p = tmp_path / "cell.json"
    p.write_text(json.dumps(data))
    assert CellDescription.load(p).range_doubt == 0.0
    assert paper_cell().range_doubt == 0.05
