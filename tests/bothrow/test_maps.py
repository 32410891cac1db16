from __future__ import annotations

import copy
import csv
import json
from dataclasses import replace

import numpy as np
import pytest
from scipy.stats import norm

from bothrow import Controller, maps
from bothrow.dashboard.mapper import map_figures
from bothrow.errors import InvalidInput
from sims import ProjectileCell


def _rows(path) -> list[dict[str, str]]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def _trained(preset: str, n: int, seed: int = 0) -> tuple[Controller, ProjectileCell]:
    cell = ProjectileCell(seed=seed)
    ctrl = Controller.preset(preset, seed=seed, refit_every=0)
    rng = np.random.default_rng(seed)
    S = rng.uniform(-0.2, 0.2, n)
    A = ctrl.space.action.sample(rng, n)
    for s, a, r in zip(S, A, cell.simulate(S, A, rng), strict=True):
        ctrl.observe(s, a, int(r))
    assert ctrl.refit()
    return ctrl, cell


@pytest.fixture(scope="module")
def mlp() -> tuple[Controller, ProjectileCell]:
    return _trained("paper", 60)


@pytest.fixture(scope="module")
def gp() -> tuple[Controller, ProjectileCell]:
    return _trained("gp-ucb", 40)


@pytest.fixture(scope="module")
def mlp_map(mlp: tuple[Controller, ProjectileCell]) -> maps.UncertaintyMap:
    ctrl, cell = mlp
    return maps.uncertainty_map(
        ctrl, n_contexts=9, n_action=5, n_heat_contexts=3, truth=cell.success_probability
    )


@pytest.fixture(scope="module")
def gp_map(gp: tuple[Controller, ProjectileCell]) -> maps.UncertaintyMap:
    ctrl, cell = gp
    return maps.uncertainty_map(
        ctrl, n_contexts=9, n_action=5, n_heat_contexts=3, truth=cell.success_probability
    )


def test_mlp_map_has_no_band(mlp_map: maps.UncertaintyMap) -> None:
    m = mlp_map
    assert not m.has_uncertainty
    assert m.lower is None and m.upper is None
    np.testing.assert_array_equal(m.latent_std, 0.0)
    assert all(h.band_width is None for h in m.heat)
    cal = m.calibration()["best_action"]
    assert cal["coverage"] is None and cal["coverage_tol"] is None
    assert m.summary()["band"] is None


def test_map_grid_actions_and_probability_agree_with_the_controller(
    mlp: tuple[Controller, ProjectileCell], mlp_map: maps.UncertaintyMap
) -> None:
    ctrl, cell = mlp
    m = mlp_map
    np.testing.assert_allclose(m.s, np.linspace(-0.2, 0.2, 9))
    assert m.best_actions.shape == (9, 3)
    assert ctrl.space.action.validate_batch(m.best_actions) is not None
    np.testing.assert_allclose(
        m.probability, ctrl.success_probability(m.s[:, None], m.best_actions), atol=1e-12
    )
    np.testing.assert_allclose(
        m.true_probability, cell.success_probability(m.s, m.best_actions), atol=1e-12
    )
    assert m.observed_contexts.shape == (60, 1) and m.observed_actions.shape == (60, 3)
    assert set(np.unique(m.observed_outcomes)) <= {0.0, 1.0}


def test_heat_slices_hold_other_actions_at_their_greedy_values(
    mlp: tuple[Controller, ProjectileCell], mlp_map: maps.UncertaintyMap
) -> None:
    ctrl, _ = mlp
    m = mlp_map
    assert [h.action for h in m.heat] == ["t", "y", "z"]
    cols = [0, 4, 8]  # three heat contexts out of nine grid points
    for j, h in enumerate(m.heat):
        assert h.probability.shape == (5, 3)
        np.testing.assert_allclose(h.contexts, m.s[cols])
        np.testing.assert_allclose(
            h.values, np.linspace(ctrl.space.action.lower[j], ctrl.space.action.upper[j], 5)
        )
        i, c = 3, 1
        a = m.best_actions[cols[c]].copy()
        a[j] = h.values[i]
        assert h.probability[i, c] == pytest.approx(
            ctrl.success_probability(h.contexts[c], a), abs=1e-12
        )


def test_map_is_reproducible_and_leaves_the_controller_untouched(
    mlp: tuple[Controller, ProjectileCell],
) -> None:
    ctrl, _ = mlp
    state = copy.deepcopy(ctrl.rng.bit_generator.state)
    a = maps.uncertainty_map(ctrl, n_contexts=5, n_heat_contexts=0, seed=3)
    b = maps.uncertainty_map(ctrl, n_contexts=5, n_heat_contexts=0, seed=3)
    assert ctrl.rng.bit_generator.state == state
    np.testing.assert_array_equal(a.best_actions, b.best_actions)
    np.testing.assert_array_equal(a.probability, b.probability)
    assert a.heat == []


def test_gp_map_band_contains_the_mean_and_matches_the_latent(
    gp: tuple[Controller, ProjectileCell], gp_map: maps.UncertaintyMap
) -> None:
    ctrl, _ = gp
    m = gp_map
    assert m.has_uncertainty and m.summary()["band"] == "5-95%"
    assert m.lower is not None and m.upper is not None
    assert np.all(m.lower <= m.probability + 1e-12) and np.all(m.probability <= m.upper + 1e-12)
    assert np.all(m.latent_std > 0)
    # The probit band is the latent marginal's 5-95% interval mapped through Phi.
    z = norm.ppf(0.95)
    np.testing.assert_allclose(m.lower, norm.cdf(m.latent_mean - z * m.latent_std), atol=1e-6)
    np.testing.assert_allclose(m.upper, norm.cdf(m.latent_mean + z * m.latent_std), atol=1e-6)
    lo, hi = ctrl.success_interval(m.s[:, None], m.best_actions, level=0.9)
    np.testing.assert_allclose(m.lower, lo, atol=1e-12)
    np.testing.assert_allclose(m.upper, hi, atol=1e-12)
    for h in m.heat:
        assert h.band_width is not None and np.all(h.band_width > 0)


def test_gp_coverage_counts_truths_inside_the_band(gp: tuple[Controller, ProjectileCell]) -> None:
    ctrl, _ = gp

    def median(S: np.ndarray, A: np.ndarray) -> np.ndarray:
        # The band's median: Phi of the latent mean, always inside a band of positive width.
        X = ctrl.space.joint_unit(np.asarray(S).reshape(-1, 1), A)
        import torch

        mean, _ = ctrl.model.latent(torch.as_tensor(X))
        return norm.cdf(mean.detach().numpy())

    m = maps.uncertainty_map(ctrl, n_contexts=7, n_action=3, n_heat_contexts=2, truth=median)
    cal = m.calibration()
    assert cal["best_action"]["coverage"] == 1.0 and cal["heat"]["coverage"] == 1.0
    outside = maps.uncertainty_map(
        ctrl, n_contexts=7, n_heat_contexts=0, truth=lambda S, A: np.full(len(S), -1.0)
    )
    assert outside.calibration()["best_action"]["coverage"] == 0.0


def test_calibration_hand_computed() -> None:
    c = maps.calibration(
        np.array([0.5, 0.9, 0.2, 0.0]),
        np.array([0.6, 0.9, 0.0, 0.0]),
        np.array([0.4, 0.8, 0.005, 0.0]),
        np.array([0.55, 0.95, 0.4, 0.1]),
        tolerance=0.01,
    )
    assert c["n"] == 4
    assert c["mae"] == pytest.approx((0.1 + 0 + 0.2 + 0) / 4)
    assert c["max_abs_error"] == pytest.approx(0.2)
    assert c["bias"] == pytest.approx((-0.1 + 0 + 0.2 + 0) / 4)
    assert c["coverage"] == pytest.approx(0.5)  # 0.6 > 0.55 and 0.0 < 0.005
    assert c["coverage_tol"] == pytest.approx(0.75)  # 0.0 is within 0.01 of 0.005
    assert c["n_interior"] == 2 and c["coverage_interior"] == pytest.approx(0.5)
    assert c["mean_band_width"] == pytest.approx((0.15 + 0.15 + 0.395 + 0.1) / 4)
    with pytest.raises(InvalidInput, match="must be equal"):
        maps.calibration(np.zeros(3), np.zeros(2))


def test_distance_map_is_fig5(
    mlp: tuple[Controller, ProjectileCell], mlp_map: maps.UncertaintyMap
) -> None:
    ctrl, cell = mlp
    near = cell.config.bucket_near
    d = maps.distance_map(ctrl, near, extend=0.1, truth=cell.success_probability, base=mlp_map)
    step = 0.05
    np.testing.assert_allclose(d.contexts, np.arange(-0.3, 0.3 + 1e-9, step), atol=1e-12)
    np.testing.assert_allclose(d.distance, near - d.contexts)
    np.testing.assert_array_equal(d.inside, np.abs(d.contexts) <= 0.2 + 1e-12)
    np.testing.assert_array_equal(d.best_actions[d.inside], mlp_map.best_actions)
    assert np.all(np.isnan(d.true_probability[~d.inside]))
    np.testing.assert_allclose(d.true_probability[d.inside], mlp_map.true_probability)
    # Off the belt the actions are optimised too, and stay inside the action box.
    ctrl.space.action.validate_batch(d.best_actions)
    direct = maps.distance_map(ctrl, near, n=9)
    np.testing.assert_allclose(direct.contexts, mlp_map.s)
    assert direct.inside.all() and direct.lower is None


def test_save_and_plot(
    tmp_path, mlp_map: maps.UncertaintyMap, gp_map: maps.UncertaintyMap, gp
) -> None:
    ctrl, cell = gp
    d = maps.distance_map(ctrl, cell.config.bucket_near, extend=0.05, base=gp_map)
    paths = maps.save_map(gp_map, tmp_path / "gp", d)
    rows = _rows(paths["map"])
    assert len(rows) == 9 and float(rows[0]["s"]) == pytest.approx(-0.2)
    assert float(rows[4]["lower"]) <= float(rows[4]["probability"]) <= float(rows[4]["upper"])
    assert len(_rows(paths["heat"])) == 3 * 5 * 3
    assert len(_rows(paths["observed"])) == 40
    summary = json.loads(paths["summary"].read_text())
    assert summary["calibration"]["best_action"]["n"] == 9
    assert summary["distance"]["bucket_near"] == cell.config.bucket_near
    mlp_paths = maps.save_map(mlp_map, tmp_path / "mlp")
    assert (_rows(mlp_paths["map"]))[0]["lower"] == ""
    for m, name in ((mlp_map, "mlp"), (gp_map, "gp")):
        maps.plot_map(m, tmp_path / f"{name}_map.png")
        maps.plot_heat(m, tmp_path / f"{name}_heat.png")
        assert (tmp_path / f"{name}_map.png").read_bytes()[:4] == b"\x89PNG"
    fig = maps.plot_map(mlp_map)
    labels = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert any("no credible band" in t for t in labels)
    maps.plot_distance(d, tmp_path / "distance.png")
    assert (tmp_path / "distance.png").stat().st_size > 1000


def test_figures_name_the_preset_and_say_where_throws_teach_most(
    gp_map: maps.UncertaintyMap, gp
) -> None:
    ctrl, cell = gp
    assert gp_map.controller == "gp-ucb" and gp_map.summary()["controller"] == "gp-ucb"
    fig = maps.plot_map(gp_map)
    assert fig._suptitle.get_text() == "gp-ucb after 40 throws"
    width = gp_map.band_width
    assert width.max() > maps.UNSURE_WIDTH  # 40 throws: unsure somewhere
    teach = gp_map.teaches_most(0.25)
    widest = width >= np.quantile(width, 0.75)
    assert teach[np.argmax(width)] and np.array_equal(teach, widest & (width > maps.UNSURE_WIDTH))
    assert np.array_equal(gp_map.teaches_most(0.25, min_width=0.0), widest)
    # Sure everywhere (a band no wider than the threshold): nowhere is worth a throw to learn.
    mid = (gp_map.lower + gp_map.upper) / 2
    sure = replace(gp_map, lower=mid - 0.05, upper=mid + 0.05)
    assert not sure.teaches_most().any() and sure.teaches_most(min_width=0.05).any()
    # The dashboard marks the same contexts.
    figures = map_figures(gp_map, 40)
    assert figures["teaches_most"] == gp_map.teaches_most().tolist()
    assert figures["unsure_width"] == maps.UNSURE_WIDTH
    assert gp_map.summary()["widest_band"]["width"] == pytest.approx(width.max())
    sure = fig.axes[1]
    assert sure.get_ylabel() == "band width of P(success)"
    labels = [t.get_text() for t in sure.get_legend().get_texts()]
    assert "throws here would teach\nthe controller most" in labels
    # The latent std beside it, on a twin axis sharing the panel's x axis.
    assert any("latent posterior std" in a.get_ylabel() for a in fig.axes if a is not sure)
    with pytest.raises(InvalidInput, match="share=0"):
        gp_map.teaches_most(0)
    with pytest.raises(InvalidInput, match="min_width=-0.1"):
        gp_map.teaches_most(min_width=-0.1)


def test_distance_figure_runs_as_the_context_axis_and_keeps_the_band_visible(
    gp_map: maps.UncertaintyMap, gp
) -> None:
    ctrl, cell = gp
    d = maps.distance_map(ctrl, cell.config.bucket_near, extend=0.05, base=gp_map)
    fig = maps.plot_distance(d)
    ax = fig.axes[0]
    assert ax.get_title() == "gp-ucb after 40 throws"
    left, right = ax.get_xlim()
    # The bucket is on the + side of s: the near end (small distance) on the right, as in s.
    assert left == pytest.approx(d.distance.max()) and right == pytest.approx(d.distance.min())
    spans = [p for p in ax.patches if p.get_hatch()]
    assert spans and all(p.get_facecolor()[3] == 0 for p in spans)  # hatched, never filled


def test_bad_input(mlp: tuple[Controller, ProjectileCell]) -> None:
    ctrl, _ = mlp
    fresh = Controller.preset("paper", seed=0)
    with pytest.raises(InvalidInput, match="no fitted model"):
        maps.uncertainty_map(fresh)
    with pytest.raises(InvalidInput, match="level=1.5"):
        maps.uncertainty_map(ctrl, level=1.5)
    with pytest.raises(InvalidInput, match="n_contexts=1"):
        maps.uncertainty_map(ctrl, n_contexts=1)
    with pytest.raises(InvalidInput, match="context_axis=2"):
        maps.uncertainty_map(ctrl, n_contexts=3, context_axis=2)
    with pytest.raises(InvalidInput, match="extend=-0.1"):
        maps.distance_map(ctrl, 0.25, extend=-0.1)
    with pytest.raises(InvalidInput, match="truth returned shape"):
        maps.uncertainty_map(ctrl, n_contexts=3, n_heat_contexts=0, truth=lambda S, A: np.zeros(2))
    m = maps.uncertainty_map(ctrl, n_contexts=3, n_heat_contexts=0)
    with pytest.raises(InvalidInput, match="no true probability"):
        m.calibration()
    with pytest.raises(InvalidInput, match="no heat maps"):
        maps.plot_heat(m)


def test_truth_of_cells() -> None:
    from bothrow.commands.map import truth_of

    cell = ProjectileCell(seed=0)
    truth, tol, exact = truth_of(cell)
    assert truth == cell.success_probability and tol == 0.01 and exact

    class MonteCarlo:
        def success_probability(self, S, A, repeats=32, seed=0):
            return np.full(len(S), repeats / 100.0)

    truth, tol, exact = truth_of(MonteCarlo(), repeats=25)
    assert not exact
    assert truth(np.zeros(2), np.zeros((2, 3))).tolist() == [0.25, 0.25]
    assert tol == pytest.approx(0.1)
    assert truth_of(object()) is None


def test_map_command_fresh_run(tmp_path, capsys) -> None:
    from bothrow.cli import main

    out = tmp_path / "maps"
    argv = ["map", "--cell", "sim:projectile", "--throws", "30", "--preset", "paper"]
    argv += ["--refit-every", "30", "--contexts", "7", "--heat-contexts", "3"]
    argv += ["--heat-actions", "3", "--out", str(out)]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    assert "paper, 30 throws" in printed and "MAE" in printed  # the preset's name
    for name in ("map.png", "heat.png", "distance.png", "map.csv", "summary.json"):
        assert (out / name).exists(), name
    summary = json.loads((out / "summary.json").read_text())
    assert summary["n_observations"] == 30
    assert summary["meta"]["cell"] == "sim:projectile"
    assert main(["map", "--out", str(out)]) == 1
    assert "--store PATH" in capsys.readouterr().err


def test_a_map_under_an_objective_shows_the_learnt_cycle_time(tmp_path):
    from bothrow import maps as maps_pkg
    from bothrow.space import wide_space
    from bothrow.types import Outcome
    from sims import ProjectileCell

    space = wide_space()
    ctrl = Controller.preset("gp-greedy:objective=throughput", seed=0, space=space, refit_every=0)
    cell = ProjectileCell(seed=0, space=space)
    rng = np.random.default_rng(0)
    for _ in range(40):
        s, a = float(rng.uniform(-0.2, 0.2)), space.action.sample(rng)
        ctrl.observe(s, a, cell.throw(s, a))
    ctrl.refit()
    m = maps_pkg.uncertainty_map(
        ctrl, n_contexts=9, n_heat_contexts=0, cycle_truth=cell.mean_cycle_time
    )
    assert m.objective == "throughput" and m.cycle_time is not None
    np.testing.assert_allclose(m.cycle_time, m.true_cycle_time, rtol=0.15)
    paths = maps_pkg.save_map(m, tmp_path)
    header = paths["map"].read_text().splitlines()[0].split(",")
    assert header[-2:] == ["cycle_time_s", "true_cycle_time_s"]
    assert m.summary()["mean_cycle_time_s"] > 0
    plain = Controller.preset("gp-greedy", seed=0, space=space, refit_every=0)
    plain.observe(0.0, [0.1, 0.2, 0.06], Outcome(1, cycle_time=0.4))
    plain.observe(0.1, [0.2, 0.3, 0.06], Outcome(0, cycle_time=0.5))
    plain.refit()
    assert maps_pkg.uncertainty_map(plain, n_contexts=3, n_heat_contexts=0).cycle_time is None
