import math

import numpy as np
import pytest

from bothrow import InvalidInput, Outcome
from sims import ProjectileCell, ThrowMove


def test_hand_computed_throw():
    # s = 0, t = 60 ms, y = 0.06 m, z = 0.08 m, release delay 85 ms (defaults: move latency
    # 75 ms, a_max 40 m/s^2, v_max 4 m/s, pick height 0.05 m, rim 0.10 m below the belt).
    # Path length D = 0.1 m; T = max(2 D / v_max, sqrt(2 pi D / a_max)) = 0.125331 s.
    # Release at 145 ms: sigma = 0.070 / 0.125331 = 0.558519,
    # u = sigma - sin(2 pi sigma) / (2 pi) = 0.615729, du/dtau = (1 - cos 2 pi sigma) / T = 15.4244.
    # x = 0.036944, h = 0.099258, vx = 0.925464, vh = 1.233952;
    # flight to h = -0.1: (vh + sqrt(vh^2 + 2 g (h + 0.1))) / g = 0.363367 s;
    # landing x = 0.036944 + 0.925464 * 0.363367 = 0.373227 m.
    cell = ProjectileCell(seed=0)
    x = float(cell.landing(np.array(0.0), np.array([0.06, 0.06, 0.08]), 0.085))
    assert x == pytest.approx(0.373227, abs=1e-5)
    # Independent recomputation from the equations.
    T = math.sqrt(2 * math.pi * 0.1 / 40)
    sig = 0.07 / T
    u = sig - math.sin(2 * math.pi * sig) / (2 * math.pi)
    du = (1 - math.cos(2 * math.pi * sig)) / T
    h, vh = 0.05 + 0.08 * u, 0.08 * du
    flight = (vh + math.sqrt(vh**2 + 2 * 9.81 * (h + 0.1))) / 9.81
    assert x == pytest.approx(0.06 * u + 0.06 * du * flight, abs=1e-12)
    # 0.3732 m is inside [0.25 + 0.015, 0.40 - 0.015] = [0.265, 0.385]: a success.
    assert cell._margin(np.array(x)) > 0


def test_release_after_move_end_drops_straight_down():
    move = ThrowMove()
    x, h, vx, vh = move.state(np.array(0.1), np.array(0.04), np.array(0.04), np.array(10.0))
    assert (float(x), float(h), float(vx), float(vh)) == pytest.approx((0.14, 0.09, 0.0, 0.0))


def test_delay_stays_in_80_90_ms():
    cell = ProjectileCell(seed=1)
    delays = [cell.throw(0.0, [0.08, 0.07, 0.06]).details["delay"] for _ in range(2000)]
    assert min(delays) >= 0.080 and max(delays) <= 0.090
    assert max(delays) - min(delays) > 0.009  # the whole range is used


def test_determinism_by_seed():
    def run(seed):
        cell = ProjectileCell(seed=seed)
        rng = np.random.default_rng(0)
        out = []
        for _ in range(200):
            s = cell.next_object()
            a = cell.space.action.sample(rng)
            out.append((s, cell.throw(s, a).code))
        return out

    assert run(7) == run(7)
    assert run(7) != run(8)


def test_exact_probability_matches_monte_carlo():
    cell = ProjectileCell(seed=2)
    rng = np.random.default_rng(3)
    S = cell.space.context.sample(rng, 300)[:, 0]
    A = cell.space.action.sample(rng, 300)
    p = cell.success_probability(S, A)
    mc = np.mean([cell.simulate(S, A, rng) for _ in range(2000)], axis=0)
    # 2,000 draws: standard error <= 0.011.
    assert np.max(np.abs(p - mc)) < 0.06
    assert np.mean(np.abs(p - mc)) < 0.01


def test_geometry_every_context_has_a_sure_action_and_random_is_hard():
    cell = ProjectileCell(seed=0)
    rng = np.random.default_rng(4)
    A = cell.space.action.sample(rng, 20000)
    for s in np.linspace(-0.2, 0.2, 9):
        assert cell.success_probability(np.full(len(A), s), A).max() > 0.999
    S = cell.space.context.sample(rng, 20000)[:, 0]
    rate = cell.success_probability(S, A).mean()
    assert 0.10 <= rate <= 0.30


def test_throw_rejects_out_of_bounds_action():
    cell = ProjectileCell(seed=0)
    with pytest.raises(InvalidInput, match="y=0.5"):
        cell.throw(0.0, [0.08, 0.5, 0.06])
    with pytest.raises(InvalidInput, match="s=0.3"):
        cell.throw(0.3, [0.08, 0.07, 0.06])


def test_outcome_reasons():
    cell = ProjectileCell(seed=0)
    short = cell.throw(0.2, [0.11, 0.04, 0.04])  # released after the move: drops on the belt
    assert short == Outcome.FAILURE and short.reason == "short"
    assert short.details["landing_x"] == pytest.approx(0.24, abs=1e-9)


def test_minimum_jerk_move_obeys_its_limits():
    move = ThrowMove(profile="minimum-jerk")
    y, z = np.array(0.09), np.array(0.07)
    T = float(move.duration(y, z))
    taus = move.latency + np.linspace(0.0, T, 2001)
    _, _, vx, vh = move.state(np.array(0.0), y, z, taus)
    speed = np.hypot(vx, vh)
    accel = np.abs(np.gradient(speed, taus))
    assert speed.max() <= move.max_speed + 1e-9
    assert accel.max() <= move.max_acceleration * (1 + 1e-3)
    # One of the two limits is reached (the move is the shortest that respects both).
    assert max(speed.max() / move.max_speed, accel.max() / move.max_acceleration) > 0.99
    with pytest.raises(ValueError, match="profile='trapezoid'"):
        ThrowMove(profile="trapezoid")


def test_cells_drawn_from_a_description_are_in_its_priors_and_seeded():
    from bothrow.physics import paper_cell
    from sims.projectile import ProjectileConfig

    desc = paper_cell()
    a = ProjectileConfig.drawn(desc, np.random.default_rng(5))
    b = ProjectileConfig.drawn(desc, np.random.default_rng(5))
    c = ProjectileConfig.drawn(desc, np.random.default_rng(6))
    assert a == b and a != c
    assert desc.bucket_near.low <= a.bucket_near <= desc.bucket_near.high
    latency = 0.5 * (a.move.delay_low + a.move.delay_high)
    assert desc.release_latency.low <= latency <= desc.release_latency.high
    assert 0.0 <= a.move.delay_high - a.move.delay_low <= desc.release_spread.high
    odd = ProjectileConfig.drawn(
        desc, np.random.default_rng(5), profile="minimum-jerk", release_latency=(0.13, 0.14)
    )
    assert odd.move.profile == "minimum-jerk"
    assert 0.13 <= 0.5 * (odd.move.delay_low + odd.move.delay_high) <= 0.14


def test_every_throw_carries_the_motion_laws_cycle_time():
    import torch

    from bothrow.physics import cycle_time

    cell = ProjectileCell(seed=4)
    a = np.array([0.08, 0.07, 0.06])
    r = cell.throw(0.0, a)
    m = cell.config.move
    expected = cycle_time(
        *(torch.tensor(v) for v in (a[0], a[1], a[2], r.details["delay"])),
        m.max_speed,
        m.max_acceleration,
        m.profile,
        m.latency,
    )
    assert r.cycle_time == pytest.approx(float(expected), abs=1e-12)
    # A throw releases during the move: its cycle is the latency and the move out and back.
    T = float(m.duration(np.array(a[1]), np.array(a[2])))
    assert r.cycle_time == pytest.approx(m.latency + 2 * T, abs=1e-12)


def test_the_wide_box_expresses_pick_and_place():
    from bothrow.space import wide_space

    cell = ProjectileCell(seed=0, space=wide_space())
    m = cell.config.move
    for s in (-0.2, 0.0, 0.2):
        y, z = 0.325 - s, 0.04
        T = float(m.duration(np.array(y), np.array(z)))
        a = [m.latency + T, y, z]  # open when the carry stops: a drop over the bucket
        assert cell.success_probability(s, a)[0] == 1.0
        r = cell.throw(s, a)
        assert r.succeeded and r.cycle_time == pytest.approx(
            m.latency + T + r.details["delay"] + T, abs=1e-12
        )
        # Slower than the paper's throws.
        assert r.cycle_time > cell.mean_cycle_time([[0.11, 0.10, 0.09]])[0]
