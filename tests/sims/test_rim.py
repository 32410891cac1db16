from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from bothrow.errors import InvalidInput
from bothrow.types import Cell, Outcome
from sims.projectile import ProjectileCell, ProjectileConfig
from sims.rim import REASONS, RimCell, RimConfig

# Everything that could touch the stone in flight moved away: the bucket 3 m off, a narrow belt
# to the left of every release, no release disturbance, no palm.
FREE = RimConfig(
    bucket_near=3.0,
    bucket_far=3.15,
    belt_half_width=0.04,
    velocity_error=0.0,
    release_spin=0.0,
    gripper_contact=False,
    settle=False,
)


def _actions(rng: np.random.Generator, n: int, cell: RimCell) -> np.ndarray:
    return cell.space.action.sample(rng, n)


def test_is_a_cell_like_projectile():
    cell = RimCell(seed=0)
    assert isinstance(cell, Cell)
    assert cell.name == "rim"
    assert cell.space.describe() == ProjectileCell(seed=0).space.describe()
    p = ProjectileConfig()
    c = cell.config
    assert (c.bucket_near, c.bucket_far, c.rim_height) == (
        p.bucket_near,
        p.bucket_far,
        p.rim_height,
    )
    assert c.move == p.move


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_landing_matches_projectile_within_1mm(seed):
    cell = RimCell(seed=seed, config=FREE)
    proj = ProjectileCell(config=ProjectileConfig(move=FREE.move))
    rng = np.random.default_rng(seed)
    S = rng.uniform(0.09, 0.2, 20)
    A = _actions(rng, 20, cell)
    for s, a in zip(S, A, strict=True):
        draw = cell.draw()
        r, _ = cell.run(s, a, draw)
        expected = float(proj.landing(np.array(s), a, draw.delay))
        assert r.details["rim_contacts"] == 0
        assert r.details["rim_plane_x"] == pytest.approx(expected, abs=1e-3)
        # the stone's own geometry must not matter in free flight: far better than 1 mm
        assert abs(r.details["rim_plane_x"] - expected) < 1e-4


def test_palm_changes_only_throws_it_touches():
    touched = untouched = 0
    free = dataclasses.replace(RimConfig(), velocity_error=0.0, release_spin=0.0, settle=False)
    with_palm = RimCell(seed=0, config=free)
    without = RimCell(seed=0, config=dataclasses.replace(free, gripper_contact=False))
    draw = with_palm.draw(np.random.default_rng(4))
    for t in np.linspace(0.06, 0.11, 6):
        for z in np.linspace(0.04, 0.09, 6):
            a = (t, 0.04, z)
            r1, t1 = with_palm.run(0.0, a, draw, record=True)
            r2, t2 = without.run(0.0, a, draw, record=True)
            assert t1 is not None and t2 is not None
            same = t1.stone.shape == t2.stone.shape and np.array_equal(t1.stone, t2.stone)
            if r1.details["palm_contacts"]:
                touched += 1
                assert not same
            else:
                untouched += 1
                assert same
    assert touched > 0 and untouched > 0


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("where", ["floor", "belt"])
def test_energy_does_not_grow_on_a_resting_stone(seed, where):
    cell = RimCell(seed=seed)
    draw = cell.draw()
    r = max(np.hypot(*v) for v in draw.vertices)
    if where == "floor":
        x, h = 0.5 * (cell.config.bucket_near + cell.config.bucket_far), cell.config.floor_height
    else:
        x, h = 0.0, 0.0
    run = cell.launch(draw, (x, h + r + 0.002), (0.0, 0.0), 3.0, spin=0.0)
    speed = np.hypot(run["vx"], run["vh"])
    moving = np.nonzero(speed >= cell.config.rest_speed)[0]
    start = int(moving[-1]) + 1 if moving.size else 0
    # at rest for the last half of the run at least
    assert start < 0.5 * len(speed)
    e = run["energy"]
    mg = float(run["mass"]) * cell.config.gravity
    # energy as a height: not even 10 um gained while resting, nor in any step before
    assert (e[start:] - e[start]).max() / mg < 1e-5
    assert np.all(np.diff(e) / mg < 1e-5)


def test_max_speed_bounds_the_throws():
    cell = RimCell(seed=3, config=dataclasses.replace(RimConfig(), settle=False))
    lo, hi = cell.space.action.lower_array, cell.space.action.upper_array
    dt = cell.config.dt
    fastest = 0.0
    rng = np.random.default_rng(3)
    for i in range(24):
        # the largest displacements give the fastest moves
        a = np.array([rng.uniform(lo[0], hi[0]), hi[1], hi[2] - 0.01 * (i % 2)])
        draw = cell.draw()
        _, trace = cell.run(rng.uniform(-0.2, 0.2), a, draw, record=True)
        assert trace is not None
        after = trace.time >= trace.release_time
        p = trace.stone[after]
        v = np.hypot(*np.diff(p, axis=0).T) / dt
        fastest = max(fastest, float(v.max()))
    assert 0.6 * cell.max_speed() < fastest <= cell.max_speed()


def test_refuses_a_step_that_tunnels():
    with pytest.raises(InvalidInput, match="tunnelling"):
        RimCell(config=dataclasses.replace(RimConfig(), dt=0.004))


def _solid(cell: RimCell, x: np.ndarray, h: np.ndarray) -> np.ndarray:
    """Where the stone's centre would be inside a wall, the floor or below the ground."""
    c = cell.config
    wall = (h < c.rim_height) & (
        ((x > c.bucket_near - c.wall_thickness) & (x < c.bucket_near))
        | ((x > c.bucket_far) & (x < c.bucket_far + c.wall_thickness))
    )
    floor = (x > c.bucket_near) & (x < c.bucket_far) & (h < c.floor_height)
    return wall | floor | (h < c.ground_height)


@pytest.mark.parametrize("seed", range(12))
def test_no_tunnelling_at_the_highest_speed(seed):
    cell = RimCell(seed=seed)
    c = cell.config
    v = cell.max_speed()
    rng = np.random.default_rng(seed)
    mid_h = c.rim_height - 0.5 * c.bucket_depth
    cases = [
        # (start, direction, side test that must hold at the end)
        ((c.bucket_near + 0.03, mid_h), (-1.0, 0.0), lambda x, h: x > c.bucket_near),
        ((c.bucket_far - 0.03, mid_h), (1.0, 0.0), lambda x, h: x < c.bucket_far),
        ((c.bucket_near - 0.05, mid_h), (1.0, 0.0), lambda x, h: x < c.bucket_near),
        ((c.bucket_far + 0.05, mid_h), (-1.0, 0.0), lambda x, h: x > c.bucket_far),
        ((0.5 * (c.bucket_near + c.bucket_far), c.floor_height + 0.05), (0.0, -1.0), None),
        ((c.bucket_near - 0.004, c.rim_height + 0.04), (0.0, -1.0), None),
        ((c.bucket_far + 0.004, c.rim_height + 0.04), (0.0, -1.0), None),
    ]
    for start, (dx, dh), stays in cases:
        for _ in range(3):
            draw = cell.draw()
            tilt = rng.uniform(-0.5, 0.5)
            d = np.array(
                [dx * np.cos(tilt) - dh * np.sin(tilt), dx * np.sin(tilt) + dh * np.cos(tilt)]
            )
            spin = rng.uniform(-c.release_spin, c.release_spin)
            run = cell.launch(draw, start, tuple(v * d), 0.08, spin=spin)
            assert not _solid(cell, run["x"], run["h"]).any(), (start, d)
            if stays is not None:
                assert stays(run["x"][-1], run["h"][-1]), (start, d)


def test_same_seed_same_everything():
    def play(seed):
        cell = RimCell(seed=seed)
        rng = np.random.default_rng(7)
        out = []
        for _ in range(25):
            s = cell.next_object()
            r = cell.throw(s, _actions(rng, 1, cell)[0])
            out.append((s, r.code, r.reason, r.details["rest_x"], r.details["steps"]))
        return out

    assert play(11) == play(11)
    assert play(11) != play(12)


def test_history_does_not_change_a_throw():
    fresh, used = RimCell(seed=0), RimCell(seed=1)
    rng = np.random.default_rng(2)
    for _ in range(30):
        used.throw(used.next_object(), _actions(rng, 1, used)[0])
    for i in range(10):
        draw = fresh.draw(np.random.default_rng([5, i]))
        a = _actions(rng, 1, fresh)[0]
        assert fresh.run(0.05, a, draw)[0].details == used.run(0.05, a, draw)[0].details


def test_outcomes_and_their_reasons():
    cell = RimCell(seed=5)
    rng = np.random.default_rng(5)
    seen = set()
    c = cell.config
    for _ in range(250):
        r = cell.throw(cell.next_object(), _actions(rng, 1, cell)[0])
        d = r.details
        seen.add(r.reason)
        assert r.reason in REASONS
        assert r.code == (1 if r.reason in ("direct", "rim-in") else 0)
        assert (d["rim_contacts"] > 0) == (r.reason in ("rim-in", "rim-out"))
        assert len(d["stone_vertices"]) >= 3 and c.move.delay_low <= d["delay"] <= c.move.delay_high
        if r.succeeded:
            assert c.bucket_near < d["rest_x"] < c.bucket_far
            assert isinstance(d["rest_angle"], float)
        if r.reason == "short":
            assert d["rest_x"] is None or d["rest_x"] < c.bucket_near
        if r.reason == "long":
            assert d["rest_x"] is None or d["rest_x"] > c.bucket_far
    assert {"direct", "rim-in", "rim-out", "short", "long"} <= seen
    assert len(cell.bucket) == sum(1 for _ in cell.bucket)
    assert all(c.bucket_near < b["x"] < c.bucket_far for b in cell.bucket) and cell.bucket
    cell.empty_bucket()
    assert cell.bucket == []


def test_stones_vary_within_their_ranges():
    cell = RimCell(seed=0)
    c = cell.config
    for _ in range(200):
        d = cell.draw()
        v = np.asarray(d.vertices)
        assert 3 <= len(v) <= c.stone_vertices[1]
        assert np.allclose(v.mean(axis=0), 0.0, atol=3e-3)
        span = np.max(np.hypot(*(v[:, None, :] - v[None, :, :]).transpose(2, 0, 1)))
        assert c.stone_size[0] * c.radius_jitter * 0.9 <= span <= c.stone_size[1] + 1e-12
        assert c.stone_friction[0] <= d.friction <= c.stone_friction[1]
        assert c.stone_restitution[0] <= d.restitution <= c.stone_restitution[1]
        assert max(abs(e) for e in d.velocity_error) <= c.velocity_error
        assert abs(d.spin) <= c.release_spin


def test_rejects_bad_input():
    cell = RimCell(seed=0)
    with pytest.raises(InvalidInput, match="0.2"):
        cell.throw(0.5, [0.08, 0.07, 0.06])
    with pytest.raises(InvalidInput):
        cell.throw(0.0, [0.08, 0.20, 0.06])
    with pytest.raises(InvalidInput):
        cell.success_probability([0.0], [[0.08, 0.07, float("nan")]])
    with pytest.raises(InvalidInput):
        cell.success_probability([0.0], [[0.08, 0.07, 0.06]], repeats=0)


def test_success_probability_common_random_numbers():
    cell = RimCell(seed=0)
    state = cell.rng.bit_generator.state
    proj = ProjectileCell()
    # a sure action of the projectile model, and one that lands on the belt
    S = np.array([0.1, 0.0, 0.0])
    A = np.array([[0.105, 0.1, 0.08], [0.11, 0.04, 0.04], [0.105, 0.1, 0.08]])
    p = cell.success_probability(S, A, repeats=16, seed=3)
    assert p.shape == (3,)
    assert np.array_equal(p, cell.success_probability(S, A, repeats=16, seed=3))
    assert proj.success_probability(S[:1], A[:1])[0] > 0.5
    assert p[0] > 0.5 and p[1] == 0.0
    assert cell.rng.bit_generator.state == state
    # the same draws for every action: a repeated action gets exactly the same estimate
    q = cell.success_probability(np.full(2, 0.1), np.vstack([A[0], A[0]]), repeats=16, seed=3)
    assert q[0] == q[1] == p[0]


def test_outcome_compares_by_code():
    cell = RimCell(seed=1)
    r = cell.throw(0.0, [0.07, 0.1, 0.04])
    assert r == Outcome.SUCCESS or r == Outcome.FAILURE


@pytest.mark.parametrize(
    "field, value",
    [
        ("dt", 0.0),
        ("substeps", 0),
        ("bucket_far", 0.2),
        ("stone_size", (0.04, 0.02)),
        ("stone_restitution", (0.2, 1.5)),
        ("stone_vertices", (2, 5)),
    ],
)
def test_config_is_checked(field, value):
    with pytest.raises(InvalidInput, match=field):
        RimConfig(**{field: value})


@pytest.mark.slow
@pytest.mark.parametrize("seed", range(12, 212))
def test_no_tunnelling_many_seeds(seed):
    test_no_tunnelling_at_the_highest_speed(seed)
