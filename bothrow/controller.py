"""The controller: a model, an acquisition and a space; it chooses throws and learns from them."""

from __future__ import annotations

import logging
import math
import time
import warnings
from typing import Any

import numpy as np
import torch
from torch import Tensor

from bothrow._threads import single_threaded
from bothrow.acquisition.base import Policy
from bothrow.acquisition.greedy import GreedyPolicy
from bothrow.errors import FitWarning, InvalidInput
from bothrow.models.base import SuccessModel
from bothrow.models.cycle import CycleTimeModel
from bothrow.objectives import Objective, make_objective
from bothrow.presets import get_preset, parse_spec
from bothrow.space import Space, paper_space
from bothrow.types import Outcome

__all__ = ["Controller"]

#: The most outcomes a decision folds into a model behind the log (the most recent ones): the
#: staleness bound keeps the loop's lag far below it; a model left far behind (refits failing
#: for a long time) is conditioned on its last outcomes only, at a bounded cost.
CATCH_UP_MAX = 64

log = logging.getLogger(__name__)


class Controller:
    """Chooses throws for contexts and learns ``P(success | s, a)`` from their outcomes.

    Before its first fit the controller knows nothing and throws uniformly random actions
    (the paper's initialisation). After that, :meth:`act` asks the acquisition and :meth:`best`
    maximises the mean success probability. Everything stochastic draws from the controller's
    own generator, so a run is reproducible from its seed.

    Args:
        space: Context and action spaces.
        model: An unfitted (or previously fitted) success model.
        acquisition: How exploratory actions are chosen.
        refit_every: Refit after this many known outcomes (1: after every throw; 0: never on
            its own, only when :meth:`refit` is called).
        seed: Seed or generator for every random choice.
        greedy: How :meth:`best` is optimised (defaults to :class:`GreedyPolicy` with the
            acquisition's restart settings).
        name: Name for reports (the preset name for presets).
        initial_design: :meth:`act` throws the first this many actions from a scrambled Sobol
            sequence over the action box (whatever the context), then asks the acquisition;
            0 (default) asks the acquisition from the first fit on. :meth:`best` is unchanged.
        objective: What :meth:`act` and :meth:`best` maximise (:mod:`bothrow.objectives`):
            ``"success"`` (default; the paper's), ``"throughput"``, ``"fastest-above"``, or an
            :class:`~bothrow.objectives.Objective`. An objective other than ``success`` makes
            every refit also fit a :class:`~bothrow.models.cycle.CycleTimeModel` on the cycle
            times the outcomes carried, attached to the model as its ``cycle``.
        floor: ``fastest-above``'s success floor (0.95 when None); only with that objective.
        quantile: ``fastest-above``'s credible bound: constrain this lower quantile of the
            success probability, e.g. 0.1, instead of its mean (None, the default: the mean);
            only with that objective.
        max_data: Train on at most this many known outcomes, the most recent (0 or None: all). It
            bounds the cost of a refit however long the line runs (a fit is linear in the
            training-set size); the outcomes before the window stay in the log.
        catch_up: Decide with the model conditioned on the known outcomes it was not fitted
            on (:meth:`~bothrow.models.base.SuccessModel.conditioned`) when it is behind and no
            decision table serves the decision: what the online loop does while a background
            refit runs (:func:`bothrow.loop.run` switches it on). False (default) decides with
            the model as fitted.

    Example:
        >>> ctrl = Controller.preset("paper", seed=0)
        >>> a = ctrl.act(0.1)
        >>> a.shape
        (3,)
    """

    def __init__(
        self,
        space: Space,
        model: SuccessModel,
        acquisition: Policy,
        refit_every: int = 1,
        seed: int | np.random.Generator | None = None,
        greedy: Policy | None = None,
        name: str | None = None,
        initial_design: int = 0,
        objective: str | Objective | None = None,
        floor: float | None = None,
        max_data: int | None = None,
        quantile: float | None = None,
        catch_up: bool = False,
    ) -> None:
        if int(refit_every) < 0:
            raise InvalidInput(f"refit_every={refit_every!r} must be >= 0")
        if int(initial_design) < 0:
            raise InvalidInput(f"initial_design={initial_design!r} must be >= 0")
        if max_data is not None and (
            isinstance(max_data, bool) or int(max_data) != max_data or int(max_data) < 0
        ):
            raise InvalidInput(f"max_data={max_data!r} must be an integer >= 0 (0 or None: all)")
        self.max_data = int(max_data) if max_data else None
        self.space = space
        self.model = model
        self.acquisition = acquisition
        self.greedy = greedy or GreedyPolicy(acquisition.num_restarts, acquisition.raw_samples)
        self.refit_every = int(refit_every)
        self.rng = np.random.default_rng(seed)
        self.initial_design = int(initial_design)
        self._design: np.ndarray | None = None
        if self.initial_design:
            from scipy.stats import qmc

            sobol = qmc.Sobol(space.action.dim, scramble=True, seed=self.rng.integers(2**63))
            m = max(0, (self.initial_design - 1).bit_length())  # a power of 2 keeps the balance
            self._design = sobol.random_base2(m)[: self.initial_design]
        self.name = name or f"{model.name}-{acquisition.name}"
        options = {k: v for k, v in (("floor", floor), ("quantile", quantile)) if v is not None}
        self.objective = make_objective(objective, **options)
        self.acquisition.set_objective(self.objective)
        self.greedy.set_objective(self.objective)
        self._X: list[np.ndarray] = []
        self._cycle: list[float] = []
        self._y: list[float] = []
        self._side: list[float] = []
        self._start = 0
        # The model the next fit starts from, when not the current one (after an adaptation).
        self._next_model: SuccessModel | None = None
        self.n_unknown = 0
        self._since_refit = 0
        self.last_refit_seconds: float | None = None
        self.refit_count = 0
        self.failed_refits = 0
        #: Tabulated decisions for the current model (see :mod:`bothrow.table`), or None.
        self.table: Any = None
        #: Whether decisions fold the outcomes the model lacks into it (see ``catch_up``).
        self.catch_up = bool(catch_up)
        #: Known outcomes (an index into the log) the current model was fitted on; None when
        #: unknown (a model given to the constructor or installed without it).
        self.model_n: int | None = None if model.is_fitted else 0
        self._caught: tuple[SuccessModel, int, int, SuccessModel] | None = None
        #: Decisions made with a model conditioned on outcomes it lacked.
        self.caught_up_decisions = 0

    # -- construction -------------------------------------------------------------------------

    @classmethod
    def preset(
        cls,
        name: str,
        seed: int | np.random.Generator | None = 0,
        space: Space | None = None,
        refit_every: int = 1,
        **kwargs: Any,
    ) -> Controller:
        """Build a registered preset: ``"paper"`` (MLP + epsilon-greedy), the GP presets, ...

        Args:
            name: A preset spec ``NAME[:KEY=VALUE,...]``; :data:`bothrow.presets.PRESETS`
                lists the names, :func:`bothrow.presets.parse_spec` reads the options.
            seed: Seed or generator.
            space: Spaces (the paper preset by default).
            refit_every: Refit schedule (see :class:`Controller`).
            **kwargs: Preset options (e.g. ``epsilon`` for ``"paper"``), over the spec's; every
                preset takes ``objective`` (``success``, ``throughput``, ``fastest-above``),
                ``floor`` (``fastest-above``'s success floor, 0.95 by default) and
                ``quantile`` (its credible bound, none by default: the mean).

        Raises:
            InvalidInput: For an unknown preset name or an option the preset does not take.

        Example:
            >>> Controller.preset("gp-ucb:kappa=2", seed=0).acquisition
            UCBPolicy(kappa=2.0)
        """
        name, options = parse_spec(name)
        preset = get_preset(name)
        space = space or paper_space()
        parts = preset.build(space, seed, {**options, **kwargs})
        return cls(
            space,
            parts.model,
            parts.policy,
            refit_every=refit_every,
            seed=seed,
            greedy=parts.greedy,
            name=preset.name,
            **parts.controller_options,
        )

    def set_objective(self, objective: str | Objective) -> None:
        """Make :meth:`act` and :meth:`best` maximise ``objective`` from the next refit on."""
        self.objective = make_objective(objective)
        self.acquisition.set_objective(self.objective)
        self.greedy.set_objective(self.objective)
        self.table = None

    # -- data ---------------------------------------------------------------------------------

    @property
    def n_observations(self) -> int:
        """Number of known outcomes observed (all of them, inside the training window or not)."""
        return len(self._y)

    @property
    def window_start(self) -> int:
        """Index of the first known outcome the model is trained on (0 until :meth:`adapt`)."""
        return self._start

    def training_data(self, n: int | None = None) -> tuple[Tensor, Tensor]:
        """The training set in the unit cube: ``X`` (``m x d``) and ``y`` (``m``).

        Args:
            n: Take the known outcomes before index ``n`` only (all by default): a snapshot
                that later observations do not change.

        The set starts at :attr:`window_start` (after an adaptation to a detected change the
        outcomes before it are no longer trained on) and holds at most ``max_data`` outcomes,
        the most recent.
        """
        d = self.space.dim
        start, end = self._window(n)
        X = np.asarray(self._X[start:end], dtype=np.float64).reshape(-1, d)
        y = np.asarray(self._y[start:end], dtype=np.float64)
        return torch.as_tensor(X), torch.as_tensor(y)

    def _context_unit(self, context: Any) -> Tensor:
        s = self.space.context.validate(context)
        return torch.as_tensor(self.space.context.to_unit(s), dtype=torch.float64)

    def observe(self, context: Any, action: Any, outcome: Any, refit: bool | None = None) -> bool:
        """Record one throw; refit when the schedule says so.

        An unknown outcome is counted but never trained on.

        Args:
            context: The context the throw was made at.
            action: The action thrown.
            outcome: An :class:`~bothrow.types.Outcome` or a 0/1 label.
            refit: None follows ``refit_every``; False never refits here (the online loop
                refits in the background and installs the result with :meth:`install`).

        Returns:
            Whether a refit happened (and succeeded).

        Raises:
            InvalidInput: If the context, action or outcome is invalid; nothing is recorded.
        """
        s = self.space.context.validate(context)
        a = self.space.action.validate(action)
        r = Outcome.from_label(outcome)
        if not r.known:
            self.n_unknown += 1
            return False
        self._X.append(
            np.concatenate([self.space.context.to_unit(s), self.space.action.to_unit(a)])
        )
        self._y.append(float(r.code))
        self._side.append(float(r.side))
        self._cycle.append(math.nan if r.cycle_time is None else float(r.cycle_time))
        self._since_refit += 1
        if refit is False:
            return False
        if self.refit_every and self._since_refit >= self.refit_every:
            return self.refit()
        return False

    # -- fitting ------------------------------------------------------------------------------

    def cycle_times(self, n: int | None = None) -> Tensor:
        """Cycle times of the outcomes :meth:`training_data` holds, s (``m``; NaN where none)."""
        start, end = self._window(n)
        return torch.as_tensor(np.asarray(self._cycle[start:end], dtype=np.float64))

    def miss_sides(self, n: int | None = None) -> Tensor:
        """Sides of the outcomes :meth:`training_data` holds (``m``): -1 short, +1 long, 0 else."""
        start, end = self._window(n)
        return torch.as_tensor(np.asarray(self._side[start:end], dtype=np.float64))

    def _window(self, n: int | None) -> tuple[int, int]:
        """``[start, end)`` of the known outcomes trained on, in a snapshot of the first ``n``."""
        end = len(self._y) if n is None else int(n)
        start = min(self._start, end)
        if self.max_data is not None:
            start = max(start, end - self.max_data)
        return start, end

    def adapt(self, start: int, mode: str = "transfer") -> None:
        """Adapt to a change of the cell first seen at known outcome index ``start``.

        From now on the model is trained on the outcomes from ``start`` on only, and the next
        fit starts afresh (the current model and its table stay in use until it lands):

        * ``"window"``: from the current model's hyper-parameters (lengthscales, output scale,
          mean), with no memory of its posterior;
        * ``"transfer"``: the same, with the current model's posterior mean as the prior mean,
          so that the new model learns how the changed cell differs from the old one (a model
          with ``restart_history`` above 0, the physics-informed one, is handed that many of
          the last outcomes before ``start`` instead, and keeps a tempered account of them);
        * ``"none"``: nothing changes.

        A model that cannot start afresh (:meth:`~bothrow.models.gp.GPClassifier.restarted`
        missing or not implemented) keeps warm-starting from itself, on the window.

        Raises:
            InvalidInput: For an unknown mode or a start outside ``[0, n_observations]``.
        """
        from bothrow.drift import ADAPTATIONS

        if mode not in ADAPTATIONS:
            raise InvalidInput(f"adaptation {mode!r} is not one of {', '.join(ADAPTATIONS)}")
        if not 0 <= int(start) <= self.n_observations:
            raise InvalidInput(f"adaptation start={start!r} is outside [0, {self.n_observations}]")
        if mode == "none":
            return
        restarted = getattr(self.model, "restarted", None)
        # A model that keeps an account of the old cell's throws (``restart_history`` of them,
        # the physics-informed model's power prior) is handed them with ``transfer``.
        keep = int(getattr(self.model, "restart_history", 0) or 0)
        history = self._history(int(start), keep) if mode == "transfer" and keep > 0 else None
        self._start = int(start)
        if restarted is None:
            return
        try:
            if history is not None:
                self._next_model = restarted(transfer=True, history=history)
            else:
                self._next_model = restarted(transfer=mode == "transfer")
        except NotImplementedError:
            self._next_model = None

    def _history(self, start: int, n: int) -> tuple[Tensor, Tensor, Tensor]:
        """The last ``n`` known outcomes of the training window before index ``start``.

        ``(X, y, side)``: unit-cube throws, labels and miss sides.
        """
        lo, hi = self._window(start)
        lo = max(lo, hi - n)
        d = self.space.dim
        X = np.asarray(self._X[lo:hi], dtype=np.float64).reshape(-1, d)
        y = np.asarray(self._y[lo:hi], dtype=np.float64)
        side = np.asarray(self._side[lo:hi], dtype=np.float64)
        return torch.as_tensor(X), torch.as_tensor(y), torch.as_tensor(side)

    @single_threaded
    def fit_model(self, X: Tensor, y: Tensor, seed: int, n: int | None = None) -> SuccessModel:
        """Fit a new model on ``X``, ``y`` warm-started from the current one (no state change).

        A model that uses the side of a miss (``uses_sides``) also gets the sides of the same
        outcomes (:meth:`miss_sides`).

        Args:
            X: Inputs, ``training_data(n)[0]``.
            y: Labels, ``training_data(n)[1]``.
            seed: Seed of the fit.
            n: The snapshot ``X`` and ``y`` were taken from (None: all outcomes so far).
        """
        model = self.model if self._next_model is None else self._next_model
        side = self.miss_sides(n) if model.uses_sides else None
        new = model.fitted(X, y, seed=seed, side=side)
        if self.objective.needs_cycle_time:
            new.cycle = self._fit_cycle(X, seed, n)
        return new

    def _fit_cycle(self, X: Tensor, seed: int, n: int | None = None) -> CycleTimeModel | None:
        """The cycle-time model on the outcomes of ``X`` (None without cycle times)."""
        T = self.cycle_times(n)[: X.shape[0]]
        if not bool((~torch.isnan(T)).any()):
            log.warning(
                "no cycle times reported yet: the %s objective acts as success", self.objective.name
            )
            return None
        previous = getattr(self.model, "cycle", None)
        base = previous if previous is not None else CycleTimeModel(self.space.dim)
        return base.fitted(X, T, seed=seed)

    def refit(self) -> bool:
        """Refit the model on every known outcome so far.

        A fit that raises (non-PSD matrix, NaN loss, ...) keeps the last good model and emits a
        :class:`~bothrow.errors.FitWarning`; the controller keeps working.

        Returns:
            Whether the new model was installed.
        """
        self._since_refit = 0
        if self.n_observations <= self._start:
            return False
        X, y = self.training_data()
        seed = int(self.rng.integers(2**31))
        start = time.perf_counter()
        try:
            model = self.fit_model(X, y, seed)
        except Exception as exc:  # noqa: BLE001 - any numerical failure must not stop the cell
            self.failed_refits += 1
            warnings.warn(
                f"refit of {self.model.name!r} on {len(y)} throws failed ({exc!r}); "
                "keeping the last good model",
                FitWarning,
                stacklevel=2,
            )
            return False
        self.last_refit_seconds = time.perf_counter() - start
        self.model = model
        self.model_n = self.n_observations
        self.table = None
        self._next_model = None
        self.refit_count += 1
        log.debug("refit %s on %d throws in %.3f s", model.name, len(y), self.last_refit_seconds)
        return True

    def install(
        self,
        model: SuccessModel,
        table: Any = None,
        seconds: float | None = None,
        n: int | None = None,
    ) -> None:
        """Swap in a model fitted elsewhere (a background refit), with its decision table.

        The table is cleared, then the model and the table assigned (each assignment is atomic);
        a decision uses the table only when it was built for the model it sees, so a decision
        never mixes a model with another model's table.

        Args:
            model: A fitted model (from :meth:`fit_model`).
            table: Its :class:`~bothrow.table.DecisionTable`, or None.
            seconds: How long the fit took.
            n: The known outcomes it was fitted on (the snapshot ``training_data(n)``), so
                that decisions can fold in the later ones (``catch_up``); None: unknown.
        """
        self.table = None
        self.model = model
        self.model_n = None if n is None else int(n)
        self.table = table
        self._next_model = None
        self.refit_count += 1
        if seconds is not None:
            self.last_refit_seconds = float(seconds)

    def attach_table(self, table: Any) -> None:
        """Use ``table`` (built for the current model) for :meth:`act` and :meth:`best`."""
        if table is not None and table.model is not self.model:
            raise InvalidInput("the decision table was built for another model")
        self.table = table

    # -- decisions ----------------------------------------------------------------------------

    def decision_model(self) -> SuccessModel:
        """The model a direct decision uses now.

        The current model, or with :attr:`catch_up` and a model behind the log, that model
        conditioned on the known outcomes after its fit (those inside the training window, at
        most :data:`CATCH_UP_MAX`, the most recent), computed once per new outcome; before the
        first fit, the prior conditioned on the outcomes so far. A model that cannot be
        conditioned is used as it is.
        """
        model = self.model
        if not self.catch_up or self.model_n is None:
            return model
        start, end = self._window(None)
        start = max(start, self.model_n, end - CATCH_UP_MAX)
        if end <= start:
            return model
        cached = self._caught
        if cached is not None and cached[0] is model and cached[1:3] == (start, end):
            return cached[3]
        X, y = self.training_data()
        k = end - start
        try:
            conditioned = model.conditioned(X[-k:], y[-k:])
        except NotImplementedError:
            conditioned = model
        self._caught = (model, start, end, conditioned)
        return conditioned

    @single_threaded
    def _decide(
        self, acquisition: Policy, context: Any, rng: np.random.Generator | None
    ) -> np.ndarray:
        rng = self.rng if rng is None else rng
        u = self._context_unit(context)
        design = self._design
        if acquisition is self.acquisition and design is not None:
            i = self.n_observations + self.n_unknown
            if i < design.shape[0]:
                return self.space.action.validate(self.space.action.from_unit(design[i]))
        model = self.model
        table = self.table
        if model.is_fitted and table is not None and table.model is model:
            a_t = table.choose(acquisition, u.numpy(), rng)
            if a_t is not None:
                a = self.space.action.clip(self.space.action.from_unit(a_t))
                return self.space.action.validate(a)
        decider = self.decision_model()
        if not decider.is_fitted:
            return self.space.action.sample(rng)
        if decider is not model:
            self.caught_up_decisions += 1
        a_u = acquisition.choose(decider, u, self.space.action.dim, rng)
        a = self.space.action.clip(self.space.action.from_unit(a_u.numpy()))
        return self.space.action.validate(a)

    def act(self, context: Any, rng: np.random.Generator | None = None) -> np.ndarray:
        """Choose an exploratory action for ``context`` (SI units, shape ``d_a``, in bounds).

        Args:
            context: The object's context (SI units).
            rng: Generator for the optimiser's random starts (and a random action before the
                first fit); None uses the controller's own.
        """
        return self._decide(self.acquisition, context, rng)

    def best(self, context: Any, rng: np.random.Generator | None = None) -> np.ndarray:
        """The greedy action for ``context``: the maximiser of the mean success probability.

        Args:
            context: The object's context (SI units).
            rng: Generator for the optimiser's random starts; None uses the controller's own.
                An evaluation that must not change the controller's trajectory (a study
                scoring the policy) passes a generator of its own.
        """
        return self._decide(self.greedy, context, rng)

    @single_threaded
    def _decide_many(
        self, acquisition: Policy, contexts: Any, rng: np.random.Generator | None
    ) -> np.ndarray:
        rng = self.rng if rng is None else rng
        S = self.space.context.validate_batch(contexts)
        decider = self.decision_model()
        if not decider.is_fitted:
            return self.space.action.sample(rng, S.shape[0])
        U = torch.as_tensor(self.space.context.to_unit(S), dtype=torch.float64)
        A_u = acquisition.choose_many(decider, U, self.space.action.dim, rng)
        A = self.space.action.clip(self.space.action.from_unit(A_u.numpy()))
        return self.space.action.validate_batch(A)

    def act_many(self, contexts: Any, rng: np.random.Generator | None = None) -> np.ndarray:
        """Exploratory actions for a batch of contexts with the current model, in one batch.

        Equivalent to calling :meth:`act` on each context without observing in between (the
        paper's protocol chooses each dataset of 50 throws with one fixed model).

        Args:
            contexts: Shape ``m x d_s`` (or ``m`` for a one-dimensional context).
            rng: Generator for the optimiser's random starts; None uses the controller's own.

        Returns:
            Actions in SI units, shape ``m x d_a``.
        """
        return self._decide_many(self.acquisition, contexts, rng)

    def best_many(self, contexts: Any, rng: np.random.Generator | None = None) -> np.ndarray:
        """Greedy actions for a batch of contexts (``m x d_s``, or ``m`` for a 1-D context).

        One batched optimisation instead of ``m`` calls of :meth:`best`: what studies use to
        score a policy and what tables of decisions are built from.

        Args:
            contexts: Shape ``m x d_s`` (or ``m`` for a one-dimensional context).
            rng: Generator for the optimiser's random starts; None uses the controller's own.
                Scoring that must leave the controller's trajectory alone passes its own.

        Returns:
            Actions in SI units, shape ``m x d_a``.
        """
        return self._decide_many(self.greedy, contexts, rng)

    def _joint(self, context: Any, action: Any) -> tuple[Tensor, bool]:
        S = np.asarray(context, dtype=np.float64)
        A = np.asarray(action, dtype=np.float64)
        single = A.ndim == 1
        A2 = np.atleast_2d(A)
        S2 = S.reshape(-1, self.space.context.dim) if S.ndim else np.full((1, 1), float(S))
        if S2.shape[0] == 1 and A2.shape[0] > 1:
            S2 = np.repeat(S2, A2.shape[0], axis=0)
        return torch.as_tensor(self.space.joint_unit(S2, A2)), single

    @single_threaded
    def success_probability(self, context: Any, action: Any) -> Any:
        """Mean ``P(success)`` at one (context, action) pair (a float) or a batch (an array)."""
        if not self.model.is_fitted:
            raise InvalidInput("the controller has no fitted model yet: observe some throws first")
        X, single = self._joint(context, action)
        with torch.no_grad():
            p = self.model.probability(X).numpy()
        return float(p[0]) if single else p

    @single_threaded
    def cycle_time(self, context: Any, action: Any) -> Any:
        """Predicted cycle time at one (context, action) pair (a float, s) or a batch (an array).

        Raises:
            InvalidInput: If the model carries no cycle-time model (objective ``success``, or
                no cycle time reported yet).
        """
        cycle = getattr(self.model, "cycle", None)
        if cycle is None:
            raise InvalidInput(
                "the controller has no cycle-time model: use an objective other than success "
                "and observe throws whose cell reports cycle times"
            )
        X, single = self._joint(context, action)
        with torch.no_grad():
            T = cycle.mean_time(X).numpy()
        return float(T[0]) if single else T

    @single_threaded
    def success_interval(self, context: Any, action: Any, level: float = 0.9) -> Any:
        """Credible band ``(lower, upper)`` of ``P(success)`` at ``level`` (GP models only).

        Raises:
            NotImplementedError: For a model without uncertainty (the paper's MLP).
            InvalidInput: For a level outside (0, 1).
        """
        if not 0.0 < float(level) < 1.0:
            raise InvalidInput(f"level={level!r} is outside (0, 1)")
        if not self.model.is_fitted:
            raise InvalidInput("the controller has no fitted model yet: observe some throws first")
        X, single = self._joint(context, action)
        with torch.no_grad():
            lo, hi = self.model.interval(X, level)
        lo_n, hi_n = lo.numpy(), hi.numpy()
        return (float(lo_n[0]), float(hi_n[0])) if single else (lo_n, hi_n)

    def __repr__(self) -> str:
        return (
            f"Controller({self.name!r}, model={self.model.name!r}, "
            f"acquisition={self.acquisition!r}, objective={self.objective!r}, "
            f"refit_every={self.refit_every}, "
            f"n={self.n_observations})"
        )
