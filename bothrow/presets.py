"""Built-in controller presets (see :meth:`bothrow.Controller.preset`)."""

from __future__ import annotations

from typing import Any

import numpy as np

from bothrow.acquisition.bald import BALD
from bothrow.acquisition.base import Acquisition
from bothrow.acquisition.ei import ExpectedImprovement
from bothrow.acquisition.greedy import EpsilonGreedy, Greedy
from bothrow.acquisition.thompson import ThompsonOrGreedy, ThompsonSampling
from bothrow.acquisition.ucb import LowerConfidenceBound, UpperConfidenceBound
from bothrow.controller import Controller, register_preset
from bothrow.errors import InvalidInput
from bothrow.models.gp import GPClassifier
from bothrow.models.mlp import MLPModel
from bothrow.space import Space

__all__ = ["parse_spec"]


def parse_spec(spec: str) -> tuple[str, dict[str, Any]]:
    """Split a preset spec ``NAME[:KEY=VALUE,...]`` into the name and its options.

    Values are read as int, then float, else kept as text, so
    ``"gp-phys:cell=mycell.toml,particles=1024"`` gives
    ``("gp-phys", {"cell": "mycell.toml", "particles": 1024})``. A spec is accepted wherever a
    preset name is (:meth:`Controller.preset`, ``bothrow learn --preset``, the studies).

    Raises:
        InvalidInput: For an option that is not ``KEY=VALUE``.

    Example:
        >>> parse_spec("gp-ucb:kappa=2,kernel=rbf")
        ('gp-ucb', {'kappa': 2, 'kernel': 'rbf'})
    """
    name, _, rest = str(spec).partition(":")
    options: dict[str, Any] = {}
    for item in filter(None, rest.split(",")):
        key, eq, text = item.partition("=")
        if not eq or not key.strip():
            raise InvalidInput(f"preset option {item!r} in {spec!r} is not KEY=VALUE")
        value: Any = text
        for kind in (int, float):
            try:
                value = kind(text)
                break
            except ValueError:
                pass
        options[key.strip()] = value
    return name, options


@register_preset("paper")
def _paper(
    space: Space,
    seed: int | np.random.Generator | None,
    refit_every: int,
    epsilon: float = 0.1,
    hidden: tuple[int, ...] = (70, 80),
    **kwargs: Any,
) -> Controller:
    """The paper's method: MLP (70, 80), epsilon-greedy, L-BFGS-B greedy from 20 random starts."""
    greedy = Greedy(num_restarts=20, raw_samples=None)
    return Controller(
        space,
        MLPModel(space.dim, hidden=hidden, **kwargs),
        EpsilonGreedy(epsilon, greedy),
        refit_every=refit_every,
        seed=seed,
        greedy=greedy,
        name="paper",
    )


def _gp_controller(
    name: str,
    space: Space,
    seed: int | np.random.Generator | None,
    refit_every: int,
    acquisition: Acquisition,
    model_kwargs: dict[str, Any],
) -> Controller:
    greedy = Greedy(num_restarts=acquisition.num_restarts, raw_samples=acquisition.raw_samples)
    initial_design = int(model_kwargs.pop("initial_design", 0))
    return Controller(
        space,
        GPClassifier(space.dim, **model_kwargs),
        acquisition,
        refit_every=refit_every,
        seed=seed,
        greedy=greedy,
        name=name,
        initial_design=initial_design,
    )


def _restarts(kwargs: dict[str, Any]) -> dict[str, Any]:
    # 4 L-BFGS-B starts from the best of 128 random actions: as good as 8 of 256 for the greedy
    # ESR on the projectile simulator, at half the cost.
    out = {"num_restarts": 4, "raw_samples": 128}
    out.update({k: kwargs.pop(k) for k in ("num_restarts", "raw_samples") if k in kwargs})
    return out


@register_preset("gp-greedy")
def _gp_greedy(
    space: Space, seed: int | np.random.Generator | None, refit_every: int, **kwargs: Any
) -> Controller:
    """GP classifier, always the action of highest mean success probability (no exploration)."""
    acq = Greedy(**_restarts(kwargs))
    return _gp_controller("gp-greedy", space, seed, refit_every, acq, kwargs)


@register_preset("gp-ucb")
def _gp_ucb(
    space: Space,
    seed: int | np.random.Generator | None,
    refit_every: int,
    kappa: float = 1.0,
    **kwargs: Any,
) -> Controller:
    """GP classifier, UCB on the latent (``kappa`` posterior standard deviations)."""
    return _gp_ucb_named("gp-ucb", space, seed, refit_every, kappa, kwargs)


def _gp_ucb_named(
    name: str,
    space: Space,
    seed: int | np.random.Generator | None,
    refit_every: int,
    kappa: float,
    kwargs: dict[str, Any],
) -> Controller:
    acq = UpperConfidenceBound(kappa, **_restarts(kwargs))
    return _gp_controller(name, space, seed, refit_every, acq, kwargs)


@register_preset("gp-ts")
def _gp_ts(
    space: Space, seed: int | np.random.Generator | None, refit_every: int, **kwargs: Any
) -> Controller:
    """GP classifier, Thompson sampling with pathwise posterior samples."""
    acq = ThompsonSampling(**_restarts(kwargs))
    return _gp_controller("gp-ts", space, seed, refit_every, acq, kwargs)


@register_preset("gp-ei")
def _gp_ei(
    space: Space, seed: int | np.random.Generator | None, refit_every: int, **kwargs: Any
) -> Controller:
    """GP classifier, expected improvement on the success probability at the context."""
    acq = ExpectedImprovement(**_restarts(kwargs))
    return _gp_controller("gp-ei", space, seed, refit_every, acq, kwargs)


@register_preset("gp-bald")
def _gp_bald(
    space: Space, seed: int | np.random.Generator | None, refit_every: int, **kwargs: Any
) -> Controller:
    """GP classifier, BALD information gain (pure exploration; greedy for :meth:`best`)."""
    acq = BALD(**_restarts(kwargs))
    return _gp_controller("gp-bald", space, seed, refit_every, acq, kwargs)


@register_preset("gp")
def _gp_best(
    space: Space,
    seed: int | np.random.Generator | None,
    refit_every: int,
    kappa: float = 1.0,
    **kwargs: Any,
) -> Controller:
    """The recommended GP controller: latent UCB, ``kappa = 1``, 256 inducing points.

    ``gp-ucb`` with twice the inducing points, so the posterior stays exact (no subset of the
    throws) for the first 256 throws: on the projectile simulator its greedy ESR after 300
    throws is 0.997 against gp-ucb's 0.995 (20 seeds), at about 3x the refit cost at 300-1,000
    throws (the sample-efficiency study and ``studies/bench_gp.py``).
    """
    kwargs.setdefault("max_inducing", 256)
    return _gp_ucb_named("gp", space, seed, refit_every, kappa, kwargs)


def _physics_controller(
    name: str,
    sides: bool,
    space: Space,
    seed: int | np.random.Generator | None,
    refit_every: int,
    kwargs: dict[str, Any],
) -> Controller:
    from bothrow.models.physics import PhysicsGP

    policy = kwargs.pop("policy", "ts")
    # Only ``policy=ts-greedy`` takes ``greedy_rate``; elsewhere it is an unknown option.
    greedy_rate = kwargs.pop("greedy_rate", 0.5) if policy == "ts-greedy" else 0.5
    acquisitions: dict[str, Any] = {
        "ts": ThompsonSampling,
        "greedy": Greedy,
        "ucb": UpperConfidenceBound,
        "ts-greedy": lambda **kw: ThompsonOrGreedy(greedy_rate, ThompsonSampling(**kw)),
    }
    if policy not in acquisitions:
        raise InvalidInput(f"policy={policy!r} is not one of {', '.join(acquisitions)}")
    greedy_policy = kwargs.pop("greedy", "mean")
    greedies = {"mean": Greedy, "lcb": LowerConfidenceBound}
    if greedy_policy not in greedies:
        raise InvalidInput(f"greedy={greedy_policy!r} is not one of {', '.join(greedies)}")
    # Screening is cheap without gradients: 512 candidates per context, not 128.
    kwargs.setdefault("raw_samples", 512)
    acq = acquisitions[policy](**_restarts(kwargs))
    model_keys: tuple[str, ...] = ("description", "particles", "predict_particles", "residual")
    model_keys += ("residual_scale",)
    model_keys += ("max_inducing", "kernel", "maxiter", "warm_maxiter")
    model_kwargs = {k: kwargs.pop(k) for k in model_keys if k in kwargs}
    if "cell" in kwargs:
        model_kwargs["description"] = kwargs.pop("cell")
    if kwargs:
        raise InvalidInput(f"unknown option(s) for preset {name!r}: {', '.join(sorted(kwargs))}")
    model_seed = int(np.random.default_rng(seed).integers(2**31))
    model = PhysicsGP(space, sides=sides, seed=model_seed, **model_kwargs)
    greedy = greedies[greedy_policy](num_restarts=acq.num_restarts, raw_samples=acq.raw_samples)
    # Each evaluation of the landing integrals costs more than a batch of them: search
    # without gradients (a Sobol screen, then shrinking local clouds around the best starts).
    acq.maxiter = greedy.maxiter = 0
    return Controller(
        space, model, acq, refit_every=refit_every, seed=seed, greedy=greedy, name=name
    )


@register_preset("gp-phys")
def _gp_phys(
    space: Space, seed: int | np.random.Generator | None, refit_every: int, **kwargs: Any
) -> Controller:
    """Physics-informed model, binary outcomes: landing physics with learned unknowns + GP.

    Options: ``cell`` (a cell description file, TOML or JSON; the paper's cell by default),
    ``particles``, ``predict_particles``, ``residual``, and the residual GP's options.
    Throws the greedy action: the posterior over the cell's unknowns already makes it explore.
    """
    return _physics_controller("gp-phys", False, space, seed, refit_every, kwargs)


@register_preset("gp-phys-sides")
def _gp_phys_sides(
    space: Space, seed: int | np.random.Generator | None, refit_every: int, **kwargs: Any
) -> Controller:
    """``gp-phys`` that also learns from where a miss landed (short or long), when told."""
    return _physics_controller("gp-phys-sides", True, space, seed, refit_every, kwargs)
