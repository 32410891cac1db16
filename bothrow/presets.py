"""Controller presets: named recipes of a model, a policy and controller options, as data.

A :class:`Preset` names the model part and the policy parts a controller is built from, and the
options each gets; :data:`PRESETS` holds the registered presets by name, in registration order.
:meth:`bothrow.Controller.preset` builds a controller from a spec ``NAME[:KEY=VALUE,...]``
(:func:`parse_spec`); a spec's options override the preset's and go to the layer that takes
them (:meth:`Preset.options`).

A new preset is one :func:`register_preset` call; a new model or policy is one entry in
:data:`MODELS` or :data:`POLICIES` (:func:`register_part`). The registry imports neither torch
nor the controller (the parts import their classes when they are built), so listing presets is
cheap and the controller imports the registry, never the reverse.

Example:
    >>> [name for name in PRESETS][:3]
    ['paper', 'gp-greedy', 'gp-ucb']
    >>> PRESETS["gp-ucb"].policy
    'ucb'
    >>> sorted(PRESETS["gp-ucb"].options())[:3]
    ['batch_size', 'exact_steps', 'floor']
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from bothrow.errors import InvalidInput

if TYPE_CHECKING:
    import numpy as np

    from bothrow.acquisition.base import Policy
    from bothrow.models.base import SuccessModel
    from bothrow.space import Space

__all__ = [
    "CONTROLLER_OPTIONS",
    "DEFAULT_MAX_DATA",
    "MODELS",
    "POLICIES",
    "PRESETS",
    "SEARCH_OPTIONS",
    "Part",
    "Preset",
    "PresetParts",
    "get_preset",
    "parse_spec",
    "register_part",
    "register_preset",
]

#: Options every preset passes to :class:`~bothrow.Controller` itself: the initial design,
#: what the controller maximises (``objective``: success, throughput or fastest-above, with
#: ``floor`` and its credible bound ``quantile`` for fastest-above; :mod:`bothrow.objectives`)
#: and the training window (``max_data``).
CONTROLLER_OPTIONS: tuple[str, ...] = (
    "initial_design",
    "objective",
    "floor",
    "quantile",
    "max_data",
)
#: Every preset trains on at most this many known outcomes, the most recent (the option
#: ``max_data``; 0: all): a refit then costs the same after a year of throws as after a week
#: (``python -m studies.bench_gp --window``, docs/online.md).
DEFAULT_MAX_DATA = 4096
#: Options of the action search, shared by the exploratory and the greedy policy.
SEARCH_OPTIONS: tuple[str, ...] = ("num_restarts", "raw_samples")


@dataclass(frozen=True)
class Part:
    """A model or a policy that presets name.

    Args:
        build: Builds it. A model part is called ``build(space, seed, **options)`` (``seed`` is
            the controller's seed or generator); a policy part ``build(search, greedy,
            **options)``, with ``search`` the action search's settings (``num_restarts``,
            ``raw_samples`` and, when a preset sets it, ``maxiter``) and ``greedy`` the
            controller's greedy policy (None while the greedy policy itself is built).
        options: The options a spec may pass it (beyond those a preset sets itself).
        summary: One line for listings.
    """

    build: Callable[..., Any]
    options: tuple[str, ...] = ()
    summary: str = ""


@dataclass(frozen=True)
class PresetParts:
    """What :meth:`Preset.build` makes: a controller's model, policies and options."""

    model: SuccessModel
    policy: Policy
    greedy: Policy
    controller_options: dict[str, Any]


@dataclass(frozen=True)
class Preset:
    """A named controller recipe: which parts, with which options.

    Args:
        name: The name specs use (``gp-ucb``), also the controller's name in stores and reports.
        summary: What it is, in one or two sentences.
        model: Key of the model part in :data:`MODELS`.
        policy: Key in :data:`POLICIES` of the exploratory policy (:meth:`Controller.act`).
        greedy: Key in :data:`POLICIES` of the greedy policy (:meth:`Controller.best`).
        model_options: The model part's options.
        policy_options: The exploratory policy's options.
        search: The action search's settings, shared by both policies.
        controller_options: Options of :class:`~bothrow.Controller` (``initial_design``,
            ``objective``, ``floor``, ``max_data``: :data:`DEFAULT_MAX_DATA` unless given).
        choices: Layers a spec may switch, ``policy`` or ``greedy``: the value a spec gives
            (``policy=ucb``) mapped to the key of the part in :data:`POLICIES`.
    """

    name: str
    summary: str
    model: str
    policy: str
    greedy: str = "greedy"
    model_options: Mapping[str, Any] = field(default_factory=dict)
    policy_options: Mapping[str, Any] = field(default_factory=dict)
    search: Mapping[str, Any] = field(default_factory=dict)
    controller_options: Mapping[str, Any] = field(default_factory=dict)
    choices: Mapping[str, Mapping[str, str]] = field(default_factory=dict)

    def options(self) -> set[str]:
        """Every option a spec of this preset may set."""
        names = {*CONTROLLER_OPTIONS, *SEARCH_OPTIONS, *self.choices}
        names.update(MODELS[self.model].options)
        for key in {self.policy, *self.choices.get("policy", {}).values()}:
            names.update(POLICIES[key].options)
        return names

    def build(
        self,
        space: Space,
        seed: int | np.random.Generator | None,
        options: Mapping[str, Any] | None = None,
    ) -> PresetParts:
        """Build the parts with ``options`` (a spec's) over the preset's own.

        Args:
            space: The controller's spaces.
            seed: The controller's seed or generator (a model that needs a seed of its own, the
                physics-informed one, draws it from this first).
            options: Options by name; each goes to the layer that takes it.

        Raises:
            InvalidInput: For an option no layer takes, a choice that is not offered, or a
                value a part refuses (of the wrong kind, or out of its range).
        """
        left = dict(options or {})
        keys = {"policy": self.policy, "greedy": self.greedy}
        for layer, offered in self.choices.items():
            if layer in left:
                value = left.pop(layer)
                if value not in offered:
                    raise InvalidInput(f"{layer}={value!r} is not one of {', '.join(offered)}")
                keys[layer] = offered[value]
        model_part = MODELS[self.model]
        policy_part, greedy_part = POLICIES[keys["policy"]], POLICIES[keys["greedy"]]

        def take(names: tuple[str, ...]) -> dict[str, Any]:
            return {k: left.pop(k) for k in names if k in left}

        controller = {
            "max_data": DEFAULT_MAX_DATA,
            **self.controller_options,
            **take(CONTROLLER_OPTIONS),
        }
        search = {**self.search, **take(SEARCH_OPTIONS)}
        policy_options = {**self.policy_options, **take(policy_part.options)}
        model_options = {**self.model_options, **take(model_part.options)}
        if left:
            raise InvalidInput(
                f"unknown option(s) for preset {self.name!r}: {', '.join(sorted(left))} "
                f"(it takes {', '.join(sorted(self.options()))})"
            )
        try:
            model = model_part.build(space, seed, **model_options)
            greedy = greedy_part.build(search, None)
            policy = policy_part.build(search, greedy, **policy_options)
        except InvalidInput:
            raise
        except (TypeError, ValueError) as exc:
            # A value of the wrong kind (text where a number goes): name what was given.
            given = ", ".join(f"{k}={v!r}" for k, v in sorted((options or {}).items()))
            raise InvalidInput(
                f"preset {self.name!r}: an option's value is not of the kind it takes ({exc}); "
                f"given: {given or 'no options'}"
            ) from exc
        return PresetParts(model, policy, greedy, controller)


#: Model parts by key (:class:`Part`).
MODELS: dict[str, Part] = {}
#: Policy parts by key (:class:`Part`); a preset names one for :meth:`Controller.act` and one
#: for :meth:`Controller.best`.
POLICIES: dict[str, Part] = {}
#: Registered presets by name, in registration order.
PRESETS: dict[str, Preset] = {}


def register_part(table: dict[str, Part], key: str, part: Part) -> Part:
    """Add ``part`` to ``table`` (:data:`MODELS` or :data:`POLICIES`) under ``key``.

    Raises:
        InvalidInput: If ``key`` is taken.
    """
    if key in table:
        raise InvalidInput(f"{key!r} is already registered")
    table[key] = part
    return part


def register_preset(preset: Preset) -> Preset:
    """Add ``preset`` to :data:`PRESETS` (its parts must be registered).

    Raises:
        InvalidInput: If its name is taken or it names a part that is not registered.
    """
    if preset.name in PRESETS:
        raise InvalidInput(f"preset {preset.name!r} is already registered")
    if ":" in preset.name or "," in preset.name:
        raise InvalidInput(f"preset name {preset.name!r} may not contain ':' or ','")
    parts = [(MODELS, preset.model), (POLICIES, preset.policy), (POLICIES, preset.greedy)]
    parts += [(POLICIES, key) for offered in preset.choices.values() for key in offered.values()]
    for table, key in parts:
        if key not in table:
            raise InvalidInput(f"preset {preset.name!r} names {key!r}, which is not registered")
    PRESETS[preset.name] = preset
    return preset


def get_preset(name: str) -> Preset:
    """The registered preset called ``name``.

    Raises:
        InvalidInput: For a name that is not registered (the message lists the known ones).
    """
    if name not in PRESETS:
        raise InvalidInput(f"unknown preset {name!r}; known: {', '.join(sorted(PRESETS))}")
    return PRESETS[name]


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


# -- the built-in parts ----------------------------------------------------------------------


def _mlp(space: Space, seed: Any, **options: Any) -> SuccessModel:
    from bothrow.models.mlp import MLPModel

    return MLPModel(space.dim, **options)


def _gp(space: Space, seed: Any, **options: Any) -> SuccessModel:
    from bothrow.models.gp import GPClassifier

    return GPClassifier(space.dim, **options)


def _physics(space: Space, seed: Any, cell: Any = None, **options: Any) -> SuccessModel:
    import numpy as np

    from bothrow.models.physics import PhysicsGP

    if cell is not None:
        options["description"] = cell
    return PhysicsGP(space, seed=int(np.random.default_rng(seed).integers(2**31)), **options)


_GP_OPTIONS = ("max_inducing", "kernel", "maxiter", "warm_maxiter", "batch_size", "exact_steps")
_MLP_OPTIONS = ("hidden", "learning_rate", "alpha", "max_epochs", "tol", "n_iter_no_change")
register_part(MODELS, "mlp", Part(_mlp, (*_MLP_OPTIONS, "batch_size"), "the paper's MLP"))
register_part(MODELS, "gp", Part(_gp, _GP_OPTIONS, "variational GP classifier (probit)"))
_PHYSICS_OPTIONS: tuple[str, ...] = ("cell", "description", "particles", "predict_particles")
_PHYSICS_OPTIONS += ("residual", "residual_scale", "doubt", "memory", "memory_throws", "refresh")
register_part(
    MODELS,
    "physics",
    Part(_physics, (*_PHYSICS_OPTIONS, *_GP_OPTIONS), "landing physics + GP residual"),
)


def _searched(acquisition: Policy, search: Mapping[str, Any]) -> Policy:
    if "maxiter" in search:
        acquisition.maxiter = int(search["maxiter"])
    return acquisition


def _restarts(search: Mapping[str, Any]) -> dict[str, Any]:
    return {k: search[k] for k in SEARCH_OPTIONS if k in search}


def _policy(module: str, cls: str) -> Callable[..., Policy]:
    def build(search: Mapping[str, Any], greedy: Any, **options: Any) -> Policy:
        from importlib import import_module

        kind = getattr(import_module(f"bothrow.acquisition.{module}"), cls)
        return _searched(kind(**options, **_restarts(search)), search)

    return build


def _epsilon_greedy(
    search: Mapping[str, Any], greedy: Policy | None, epsilon: float = 0.1
) -> Policy:
    from bothrow.acquisition.greedy import EpsilonGreedyPolicy

    if greedy is None:
        raise InvalidInput("epsilon-greedy explores around a greedy policy; it cannot be one")
    return _searched(EpsilonGreedyPolicy(epsilon, greedy), search)


register_part(POLICIES, "greedy", Part(_policy("greedy", "GreedyPolicy"), (), "mean P(success)"))
register_part(
    POLICIES,
    "epsilon-greedy",
    Part(_epsilon_greedy, ("epsilon",), "a random action with probability epsilon, else greedy"),
)
register_part(
    POLICIES,
    "ucb",
    Part(_policy("ucb", "UCBPolicy"), ("kappa",), "latent upper confidence bound"),
)
register_part(
    POLICIES,
    "lcb",
    Part(_policy("ucb", "LCBPolicy"), ("kappa",), "latent lower confidence bound"),
)
register_part(
    POLICIES,
    "ts",
    Part(_policy("thompson", "ThompsonPolicy"), ("num_features",), "Thompson sampling"),
)


def _thompson_or_greedy(
    search: Mapping[str, Any], greedy: Policy | None, greedy_rate: float = 0.5
) -> Policy:
    from bothrow.acquisition.thompson import ThompsonOrGreedy, ThompsonPolicy

    policy = ThompsonOrGreedy(greedy_rate, ThompsonPolicy(**_restarts(search)))
    return _searched(policy, search)


register_part(
    POLICIES,
    "ts-greedy",
    Part(
        _thompson_or_greedy,
        ("greedy_rate",),
        "Thompson sampling, the greedy throw with probability greedy_rate",
    ),
)
register_part(POLICIES, "ei", Part(_policy("ei", "EIPolicy"), (), "expected improvement"))
register_part(POLICIES, "bald", Part(_policy("bald", "BALDPolicy"), (), "BALD information gain"))
register_part(
    POLICIES,
    "ids",
    Part(
        _policy("ids", "IDSPolicy"),
        (
            "draws",
            "num_features",
            "side_info",
            "precision",
            "draw_restarts",
            "ratio_restarts",
            "draw_gain",
            "ratio_search",
            "info",
        ),
        "information-directed sampling: least squared regret per unit of information",
    ),
)


# -- the built-in presets --------------------------------------------------------------------

# 4 L-BFGS-B starts from the best of 128 random actions: as good as 8 of 256 for the greedy
# ESR on the projectile simulator, at half the cost.
_GP_SEARCH = {"num_restarts": 4, "raw_samples": 128}

register_preset(
    Preset(
        "paper",
        "The paper's method: MLP (70, 80), epsilon-greedy (epsilon 0.1), greedy by L-BFGS-B "
        "from 20 random starts.",
        model="mlp",
        policy="epsilon-greedy",
        model_options={"hidden": (70, 80)},
        policy_options={"epsilon": 0.1},
        search={"num_restarts": 20, "raw_samples": None},
    )
)
register_preset(
    Preset(
        "gp-greedy",
        "GP classifier, always the action of highest mean success probability (no exploration).",
        model="gp",
        policy="greedy",
        search=_GP_SEARCH,
    )
)
register_preset(
    Preset(
        "gp-ucb",
        "GP classifier, UCB on the latent (kappa posterior standard deviations, 1 by default).",
        model="gp",
        policy="ucb",
        policy_options={"kappa": 1.0},
        search=_GP_SEARCH,
    )
)
register_preset(
    Preset(
        "gp-ts",
        "GP classifier, Thompson sampling with pathwise posterior samples.",
        model="gp",
        policy="ts",
        search=_GP_SEARCH,
    )
)
register_preset(
    Preset(
        "gp-ei",
        "GP classifier, expected improvement on the success probability at the context.",
        model="gp",
        policy="ei",
        search=_GP_SEARCH,
    )
)
register_preset(
    Preset(
        "gp-bald",
        "GP classifier, BALD information gain (pure exploration; greedy for best).",
        model="gp",
        policy="bald",
        search=_GP_SEARCH,
    )
)
# gp-ucb with twice the inducing points, so the posterior stays exact (no subset of the throws)
# for the first 256 throws: on the projectile simulator its greedy ESR after 300 throws is 0.997
# against gp-ucb's 0.995 (20 seeds), at about 3x the refit cost at 300-1,000 throws (the
# sample-efficiency study and studies/bench_gp.py).
register_preset(
    Preset(
        "gp",
        "The recommended GP controller: latent UCB, kappa 1, 256 inducing points.",
        model="gp",
        policy="ucb",
        model_options={"max_inducing": 256},
        policy_options={"kappa": 1.0},
        search=_GP_SEARCH,
    )
)
# Each evaluation of the landing integrals costs more than a batch of them: search without
# gradients (maxiter 0: a Sobol screen, then shrinking local clouds around the best starts), and
# screen 512 candidates per context, not 128. The policy is information-directed sampling: on
# cells drawn from the prior and on the rim world it misses about half as many stones while
# learning as Thompson sampling, as fast to 90% (docs/studies/physics.md).
_PHYSICS_SEARCH = {"num_restarts": 4, "raw_samples": 512, "maxiter": 0}
_PHYSICS_CHOICES = {
    "policy": {
        "ts": "ts",
        "greedy": "greedy",
        "ucb": "ucb",
        "ts-greedy": "ts-greedy",
        "ids": "ids",
    },
    "greedy": {"mean": "greedy", "lcb": "lcb"},
}
register_preset(
    Preset(
        "gp-phys",
        "Physics-informed model, binary outcomes: landing physics with learned unknowns and a "
        "GP residual; information-directed sampling (policy=ids|ts|greedy|ucb|ts-greedy with "
        "greedy_rate; draws, side_info, precision, draw_restarts, ratio_restarts, draw_gain, "
        "ratio_search and info for ids; "
        "greedy=mean|lcb). Options: cell (a cell description file, TOML or JSON; the paper's "
        "cell by default), particles, predict_particles, "
        "residual, residual_scale, doubt (0: trust the cell file's ranges as stated), memory "
        "and memory_throws (what a detected change's transfer keeps of the old throws: each "
        "at weight memory, the latest memory_throws), and the residual GP's options.",
        model="physics",
        policy="ids",
        search=_PHYSICS_SEARCH,
        choices=_PHYSICS_CHOICES,
    )
)
register_preset(
    Preset(
        "gp-phys-sides",
        "gp-phys that also learns from where a miss landed (short or long), when told.",
        model="physics",
        policy="ids",
        model_options={"sides": True},
        search=_PHYSICS_SEARCH,
        choices=_PHYSICS_CHOICES,
    )
)
