"""Tabulated decisions: a decision at line speed is a lookup, not an optimisation.

After each refit the online loop builds a :class:`DecisionTable` for the new model: the greedy
action ``a*(s)`` (and a deterministic acquisition's choice) on a fine uniform grid of contexts,
linearly interpolated in between. The interpolation error is *measured*, not assumed: at the
midpoint of every grid interval the action is also optimised directly, and the interval is used
only when the interpolated action's value (``P(success)`` for the greedy choice, the
acquisition's own value otherwise) is within ``tolerance`` of the directly optimised one. An
interval that fails is split at its midpoint (whose optimised action becomes a node) and checked
again, a few times; where it still fails (the optimum jumps between two modes there) the decision
falls back to direct optimisation, so the table never makes a decision worse than ``tolerance``
at the points it was checked. Where it falls back, the search is seeded with the actions of the
interval's two nodes, so a decision there is never worse than the basin the table found nearby.

Every acquisition is evaluated the same way, ``acquisition.objective_function(model, contexts,
rng)`` with the contexts it will be evaluated at (expected improvement computes its incumbents
there), so a table holds the choices under the controller's objective and checks them in that
objective's units (objects per second for ``throughput``, log seconds for ``fastest-above``).

Tables are built for one-dimensional contexts (the paper's cell); for a richer context
:func:`build_table` returns None and decisions are optimised directly.
"""

from __future__ import annotations

import bisect
import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from bothrow.acquisition.base import Policy
from bothrow.acquisition.greedy import EpsilonGreedyPolicy
from bothrow.errors import InvalidInput
from bothrow.models.base import SuccessModel

if TYPE_CHECKING:
    from bothrow.controller import Controller

__all__ = [
    "DecisionTable",
    "TableEntry",
    "build_table",
    "serves_exploration",
    "tabulated_acquisitions",
]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class TableEntry:
    """One acquisition's tabulated choices.

    Args:
        name: The acquisition's name.
        nodes: Grid contexts (unit cube), increasing from 0 to 1, shape ``n``.
        actions: Chosen actions at the grid nodes, unit cube, shape ``n x d_a``.
        ok: Whether each of the ``n - 1`` intervals passed the check, shape ``n - 1``.
        error: Measured loss of value of the interpolated action at each interval's midpoint,
            shape ``n - 1`` (negative where interpolation did better than direct optimisation).
    """

    name: str
    nodes: np.ndarray
    actions: np.ndarray
    ok: np.ndarray
    error: np.ndarray

    def __post_init__(self) -> None:
        object.__setattr__(self, "_nodes", self.nodes.tolist())

    @property
    def max_error(self) -> float:
        """Largest measured loss over the intervals in use (0 when none are)."""
        used = self.error[self.ok]
        return float(max(used.max(), 0.0)) if used.size else 0.0

    @property
    def coverage(self) -> float:
        """Fraction of the context range where the table is used."""
        return float(np.diff(self.nodes)[self.ok].sum() / (self.nodes[-1] - self.nodes[0]))

    def _interval(self, u: float) -> int:
        x: list[float] = self._nodes  # type: ignore[attr-defined]
        return min(max(bisect.bisect_right(x, u) - 1, 0), len(x) - 2)

    def bracket(self, u: float) -> np.ndarray:
        """The actions at the two nodes around unit context ``u``, shape ``2 x d_a``."""
        i = self._interval(u)
        return self.actions[i : i + 2]

    def lookup(self, u: float) -> np.ndarray | None:
        """The interpolated action at unit context ``u``, or None where the check failed."""
        x: list[float] = self._nodes  # type: ignore[attr-defined]
        i = self._interval(u)
        if not self.ok[i]:
            return None
        f = min(max((u - x[i]) / (x[i + 1] - x[i]), 0.0), 1.0)
        a = self.actions
        return a[i] + f * (a[i + 1] - a[i])


class DecisionTable:
    """Interpolated decisions of one model over a grid of a 1-D context (unit cube).

    Args:
        model: The model the table was built for (decisions use it only for that model).
        entries: Tabulated choices by acquisition identity (``id(acquisition)``).
        acquisitions: The acquisition objects, by the same keys (kept alive).
        action_dim: ``d_a``.
        tolerance: The tolerance the intervals were checked against.
        build_seconds: Time taken to build the table, s.
    """

    def __init__(
        self,
        model: SuccessModel,
        entries: dict[int, TableEntry],
        acquisitions: dict[int, Policy],
        action_dim: int,
        tolerance: float,
        build_seconds: float,
    ) -> None:
        self.model = model
        self.entries = entries
        self._acquisitions = acquisitions
        self.action_dim = int(action_dim)
        self.tolerance = float(tolerance)
        self.build_seconds = float(build_seconds)
        first = next(iter(entries.values()))
        self.size = int(first.actions.shape[0])

    def lookup(self, acquisition: Policy, context_u: Any) -> np.ndarray | None:
        """The tabulated choice of ``acquisition`` at a unit context, or None if not covered."""
        entry = self.entries.get(id(acquisition))
        if entry is None:
            return None
        return entry.lookup(float(np.asarray(context_u, dtype=np.float64).reshape(-1)[0]))

    def choose(
        self, acquisition: Policy, context_u: Any, rng: np.random.Generator
    ) -> np.ndarray | None:
        """The acquisition's choice at a unit context from the table (unit cube), or None.

        A tabulated acquisition is looked up; where its table does not cover the context, its
        choice is optimised directly, seeded with the actions of the two nodes around the
        context. An :class:`~bothrow.acquisition.greedy.EpsilonGreedyPolicy` whose inner acquisition
        is tabulated explores from ``rng`` as usual and otherwise takes the inner choice from the
        table, so the exploration rate is unchanged. None for an acquisition the table lacks.
        """
        if id(acquisition) in self.entries:
            return self._tabulated(acquisition, context_u, rng)
        if isinstance(acquisition, EpsilonGreedyPolicy) and id(acquisition.inner) in self.entries:
            if rng.random() < acquisition.epsilon:
                return rng.random(self.action_dim)
            return self._tabulated(acquisition.inner, context_u, rng)
        return None

    def _tabulated(
        self, acquisition: Policy, context_u: Any, rng: np.random.Generator
    ) -> np.ndarray:
        u = np.asarray(context_u, dtype=np.float64).reshape(-1)
        entry = self.entries[id(acquisition)]
        a = entry.lookup(float(u[0]))
        if a is not None:
            return a
        seeds = torch.as_tensor(entry.bracket(float(u[0])), dtype=torch.float64)
        chosen = acquisition.choose(self.model, torch.as_tensor(u), self.action_dim, rng, seeds)
        return chosen.numpy()

    def summary(self) -> dict[str, Any]:
        """Plain-data description: size, build time and per-acquisition error and coverage."""
        return {
            "size": self.size,
            "tolerance": self.tolerance,
            "build_seconds": self.build_seconds,
            "entries": {
                e.name: {"max_error": e.max_error, "coverage": e.coverage, "nodes": e.nodes.size}
                for e in self.entries.values()
            },
        }

    def __repr__(self) -> str:
        parts = ", ".join(
            f"{e.name}: {100 * e.coverage:.0f}% <= {e.max_error:.2g}" for e in self.entries.values()
        )
        return f"DecisionTable({self.size} contexts; {parts})"


def tabulated_acquisitions(controller: Controller) -> list[Policy]:
    """The acquisitions a controller's table holds.

    Its greedy choice, and its deterministic acquisition (or the deterministic inner choice of an
    epsilon-greedy one).
    """
    out: list[Policy] = [controller.greedy]
    acq = controller.acquisition
    if isinstance(acq, EpsilonGreedyPolicy):
        acq = acq.inner
    if acq.deterministic and all(acq is not a for a in out):
        out.append(acq)
    return out


def serves_exploration(controller: Controller) -> bool:
    """Whether a table would hold the controller's exploratory choice (what ``act`` throws).

    False for an acquisition that draws afresh at every decision (Thompson sampling,
    information-directed sampling): its ``act`` optimises directly with or without a table,
    which then serves only the greedy ``best``.
    """
    acq = controller.acquisition
    inner = acq.inner if isinstance(acq, EpsilonGreedyPolicy) else acq
    return any(inner is a for a in tabulated_acquisitions(controller))


def _values(
    acquisition: Policy,
    model: SuccessModel,
    contexts: torch.Tensor,
    actions: Sequence[torch.Tensor],
    rng: np.random.Generator,
) -> list[np.ndarray]:
    """The acquisition's value at ``contexts`` (``m x d_s``) for each ``m x d_a`` of ``actions``."""
    fn = acquisition.objective_function(model, contexts, rng)
    with torch.no_grad():
        return [fn(torch.cat([contexts, A], 1)[:, None, :]).reshape(-1).numpy() for A in actions]


def _tabulate(
    acq: Policy,
    model: SuccessModel,
    action_dim: int,
    rng: np.random.Generator,
    size: int,
    tolerance: float,
    refine: int,
    cancel: Callable[[], bool] | None = None,
) -> TableEntry | None:
    x = torch.linspace(0.0, 1.0, size, dtype=torch.float64)
    A = acq.choose_many(model, x[:, None], action_dim, rng).detach()
    nodes: list[float] = x.tolist()
    acts: list[np.ndarray] = list(A.numpy())
    # Intervals still to check, as (left node, right node) context/action pairs.
    todo = [(i, i + 1) for i in range(size - 1)]
    checked: dict[float, tuple[bool, float]] = {}
    for level in range(refine + 1):
        if not todo:
            break
        if cancel is not None and cancel():
            return None
        lo = torch.tensor([nodes[i] for i, _ in todo], dtype=torch.float64)
        hi = torch.tensor([nodes[j] for _, j in todo], dtype=torch.float64)
        mids = (0.5 * (lo + hi))[:, None]
        a_lo = torch.as_tensor(np.stack([acts[i] for i, _ in todo]))
        a_hi = torch.as_tensor(np.stack([acts[j] for _, j in todo]))
        interp = 0.5 * (a_lo + a_hi)
        # The direct search at a midpoint also starts from its nodes' actions (and their
        # interpolation), so it is never worse than the basin the table interpolates in.
        seeds = torch.stack([a_lo, a_hi, interp], dim=1)
        direct = acq.choose_many(model, mids, action_dim, rng, seeds=seeds).detach()
        v_direct, v_interp = _values(acq, model, mids, [direct, interp], rng)
        err = v_direct - v_interp
        nxt = []
        for k, (i, j) in enumerate(todo):
            good = bool(np.isfinite(err[k]) and err[k] <= tolerance)
            if good or level == refine:
                checked[nodes[i]] = (good, float(err[k]))
                continue
            # Split the interval at its midpoint, whose directly optimised action is exact.
            nodes.append(float(mids[k, 0]))
            acts.append(direct[k].numpy())
            m = len(nodes) - 1
            nxt += [(i, m), (m, j)]
        todo = nxt
    order = np.argsort(nodes)
    xs = np.asarray(nodes)[order]
    As = np.stack(acts)[order]
    ok = np.array([checked[float(v)][0] for v in xs[:-1]])
    error = np.array([checked[float(v)][1] for v in xs[:-1]])
    return TableEntry(acq.name, xs, As.copy(), ok, error)


def build_table(
    model: SuccessModel,
    acquisitions: Sequence[Policy],
    context_dim: int,
    action_dim: int,
    rng: np.random.Generator,
    size: int = 101,
    tolerance: float = 0.01,
    refine: int = 4,
    cancel: Callable[[], bool] | None = None,
) -> DecisionTable | None:
    """Tabulate ``acquisitions``' choices for ``model`` and measure the interpolation error.

    Args:
        model: A fitted model.
        acquisitions: Deterministic acquisitions to tabulate (the greedy one first).
        context_dim: ``d_s``; only 1 is tabulated.
        action_dim: ``d_a``.
        rng: Generator for the optimisers' restarts.
        size: Number of grid contexts to start from (``>= 3``).
        tolerance: Largest loss of value accepted at an interval's midpoint (``P(success)``
            units for the greedy choice, the acquisition's own units otherwise).
        refine: Times a failing interval is split at its midpoint (whose directly optimised
            action becomes a node) and checked again; an interval still failing after that is
            left to direct optimisation.
        cancel: Checked before each acquisition's search and each refinement round; once it
            returns True the build stops and returns None (the live loop cancels a table that
            holds back the fit it is waiting for).

    Returns:
        The table, or None for a context of more than one dimension, when no interval passed
        or when cancelled.

    Raises:
        InvalidInput: For ``size < 3``, a negative tolerance or a non-deterministic acquisition.
    """
    if int(size) < 3:
        raise InvalidInput(f"table size={size!r} must be >= 3")
    if not float(tolerance) >= 0.0:
        raise InvalidInput(f"table tolerance={tolerance!r} must be >= 0")
    if int(refine) < 0:
        raise InvalidInput(f"table refine={refine!r} must be >= 0")
    if context_dim != 1:
        log.info("no decision table for a %d-dimensional context", context_dim)
        return None
    start = time.perf_counter()
    entries: dict[int, TableEntry] = {}
    keep: dict[int, Policy] = {}
    for acq in acquisitions:
        if not acq.deterministic:
            raise InvalidInput(f"acquisition {acq!r} is not deterministic: it cannot be tabulated")
    for acq in acquisitions:
        entry = None
        if cancel is None or not cancel():
            entry = _tabulate(
                acq, model, action_dim, rng, int(size), float(tolerance), int(refine), cancel
            )
        if entry is None:
            log.debug("decision table cancelled after %.2f s", time.perf_counter() - start)
            return None
        entries[id(acq)] = entry
        keep[id(acq)] = acq
    seconds = time.perf_counter() - start
    table = DecisionTable(model, entries, keep, action_dim, tolerance, seconds)
    if not any(e.ok.any() for e in entries.values()):
        log.info("decision table rejected (no interval within %.3g): %r", tolerance, table)
        return None
    log.debug("built %r in %.2f s", table, seconds)
    return table
