r"""The physics-informed success model: where the stone lands, what the cell's unknowns are.

Two parts, each doing what it is good at.

**The landing model.** For the cell's unknowns ``theta`` (:data:`bothrow.physics.THETA_NAMES`:
bucket walls, release latency and spread, speed and acceleration limits) a throw ``(s, a)``
lands at :func:`bothrow.physics.landing` with the release delay uniform over
``[latency - spread / 2, latency + spread / 2]`` and a Gaussian scatter ``sigma`` (the cell
file's ``landing_noise``) on top. With the opening ``[near + r, far - r]`` the three outcomes
have probabilities (``K`` midpoint nodes ``d_k`` over the delay window)

.. math::

    P_{short} = \frac1K \sum_k \Phi\Big(\frac{near + r - x_k}{\sigma}\Big), \quad
    P_{long} = \frac1K \sum_k \Phi\Big(\frac{x_k - far + r}{\sigma}\Big), \quad
    P_{in} = 1 - P_{short} - P_{long},

an ordinal likelihood on the landing latent. A cell that says where a miss landed is scored
with all three; a plain failure with ``P_short + P_long``. A fraction ``epsilon`` of outcomes
(the file's ``outlier_rate``) is taken to be unrelated to the physics, so a single odd throw
never rules out the truth.

The posterior over ``theta`` is a cloud of particles (sequential Monte Carlo with
resample-move): particles start as a scrambled Sobol sample of the prior, each refit reweights
them by the new outcomes' likelihood, and when the effective sample size falls below half
they are resampled and moved by a few random-walk Metropolis steps on the full data
(proposal: the particles' own covariance, scaled for the acceptance rate). The posterior is
multi-modal early on (one failure may be short or long) and particles say so, where a point
estimate or a Laplace approximation would not. The marginal over the particles,

.. math:: P_{phys}(s, a) = (1 - \epsilon) \sum_j w_j P_{in}(s, a; \theta_j) + \epsilon / 2,

is the physics' prediction, honest about what the cell's unknowns leave open.

**The residual.** Whatever the physics gets wrong (another motion law, rim bounces, stone
shapes) is learned by a probit GP classifier (:class:`~bothrow.models.GPClassifier`) whose
prior mean is the physics on the probit scale, ``f(s, a) = Phi^{-1}(P_phys(s, a)) + g(s, a)``
with ``g`` a GP over (context, action). Where the physics is right the residual stays near
zero; where it is wrong the residual grows with the data, so the model converges like the
plain classifier. The latent ``f`` is probit-scaled like the classifier's, so every
acquisition, the decision table and the maps work with this model unchanged.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import torch
from torch import Tensor

from bothrow.errors import InvalidInput
from bothrow.models.base import normal_cdf
from bothrow.models.gp import GPClassifier, GPPriors, _LatentGP
from bothrow.physics import THETA_NAMES, CellDescription, landing, paper_cell
from bothrow.space import Space, paper_space

__all__ = ["LandingPosterior", "PhysicsGP"]


def residual_priors(scale: float) -> GPPriors:
    """The residual's priors: output scale Gamma(2, 2 / scale) (mean ``scale``), from its mode.

    ``scale`` says how wrong the physics may be where no throw has been made, as a variance on
    the probit scale; the constant is N(0, 0.5^2), the physics unbiased until data say so.
    """
    return GPPriors(outputscale=(2.0, 2.0 / scale), mean=(0.0, 0.5), init_outputscale=scale / 2)


#: Prior mean of the residual's output scale: where nothing was thrown, the physics may be off
#: by about 2 on the probit scale (a predicted 0.98 could truly be anywhere from 0.5 to 1), so
#: the greedy throw prefers the actions that throws have confirmed.
RESIDUAL_SCALE = 4.0
RESIDUAL_PRIORS = residual_priors(RESIDUAL_SCALE)

#: Weight of each old throw in the account a detected change restarts from (a power prior,
#: :meth:`PhysicsGP.restarted` with ``transfer``). 0 by measurement: at 0.1 (the old cell's 200
#: latest throws counting as 20 of the new one's) the drift study's physics-informed runs made
#: 84 misses over four changes against 77 restarting from the priors, the conflict between the
#: old throws and the changed cell's costing more after a step in the release delay than what
#: it kept saved after a moved bucket (docs/studies/drift.md).
MEMORY = 0.0
#: The most recent old throws that account keeps.
MEMORY_THROWS = 200
#: What a change may have moved, one hypothesis each (:meth:`LandingPosterior.refreshed`): the
#: bucket's walls, the release's timing, the move's limits (and, beside them, everything).
REFRESH_GROUPS: tuple[tuple[str, ...], ...] = (
    ("bucket_near", "bucket_far"),
    ("release_latency", "release_spread"),
    ("max_speed", "max_acceleration"),
)
#: How a detected change restarts the account of the cell (:meth:`PhysicsGP.restarted`):
#: ``"prior"``, every unknown from its prior; ``"groups"``, a mixture of hypotheses each
#: redrawing one group of :data:`REFRESH_GROUPS` and keeping the rest from the old posterior.
REFRESH = "prior"

_PROB_FLOOR = 1e-9
#: Below this chance of a miss, its side is a coin flip (the share of short misses is 0.5).
_TINY_MISS = 1e-12


def _probit(p: Tensor) -> Tensor:
    """``Phi^-1(p)``, ``p`` kept off 0 and 1 (a probability as the residual GP's prior mean)."""
    return torch.special.ndtri(p.clamp(1e-6, 1.0 - 1e-6))


#: Standardised distances beyond this are in the normal's far tail (``Phi(-12) = 1.8e-33``):
#: ``Phi`` and ``phi`` take the argument clamped here, which changes a landing probability by
#: less than 1e-30, and single-precision ``exp`` and ``erfc`` run about ten times slower on
#: arguments whose result underflows (most of a decision's evaluations, far from the bucket's
#: edges).
_TAIL = 12.0


def _tail_cdf(u: Tensor) -> Tensor:
    """``Phi(u)`` with ``u`` clamped to ``[-_TAIL, _TAIL]`` (see :data:`_TAIL`)."""
    return normal_cdf(u.clamp(-_TAIL, _TAIL))


def _antiderivative_cdf(u: Tensor) -> Tensor:
    """``G(u) = u Phi(u) + phi(u)``, whose derivative is ``Phi(u)`` (tails as :data:`_TAIL`).

    Below ``-_TAIL`` it is ``G(-_TAIL)`` (about 1e-34, the true value lies between it and 0);
    above ``_TAIL``, ``u`` plus ``phi(_TAIL)``.
    """
    lo = u.clamp_min(-_TAIL)
    c = lo.clamp_max(_TAIL)
    return lo * normal_cdf(c) + torch.exp(-0.5 * c * c) / math.sqrt(2.0 * math.pi)


def _dropped_rows(old: tuple[Tensor, ...], new: tuple[Tensor, ...]) -> int | None:
    """How many of the old data's first rows the new data dropped, keeping the rest as a prefix.

    ``old`` and ``new`` are ``(X, y, side)``. 0: the new data extend the old; ``k``: they are
    the old data less their first ``k`` rows, then new rows (a training window that slid);
    None: neither, or a slide that would score more outcomes than re-scoring all of them.
    """
    n_old, n = old[0].shape[0], new[0].shape[0]

    def prefix(k: int) -> bool:
        kept = n_old - k
        return kept <= n and all(
            torch.equal(o[k:], t[:kept]) for o, t in zip(old, new, strict=True)
        )

    if n_old == 0 or prefix(0):
        return 0
    if n == 0:
        return None
    for k in torch.nonzero((old[0] == new[0][0]).all(-1)).flatten().tolist():
        # The k dropped rows and the n - (n_old - k) added ones are fewer than all n to score.
        if 0 < k and 2 * k < n_old and prefix(k):
            return int(k)
    return None


def _systematic(weights: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """Indices of ``n`` systematic-resampling draws from normalised ``weights``."""
    positions = (rng.random() + np.arange(n)) / n
    cum = np.cumsum(weights)
    cum[-1] = 1.0
    return np.searchsorted(cum, positions)


class LandingPosterior:
    """Particle posterior over the cell's unknowns, and the landing-outcome probabilities.

    Immutable like the models: :meth:`updated` returns a new posterior.

    Args:
        description: The cell (fixed geometry, priors, landing noise, outlier rate).
        space: Context and action spaces; the action must hold ``t``, ``y``, ``z`` and the
            context an ``s`` (lateral position), SI units.
        sides: Whether outcomes' miss sides are used (ordinal likelihood) or only
            success/failure.
        particles: Particles of the posterior.
        predict_particles: Particles (resampled, merged) behind predictions.
        delay_nodes: Segments over the release window (the landing is linear in each).
        moves: Metropolis steps after each resampling.
        seed: Seed of the initial Sobol sample.
        doubted: Take the doubted priors (each range widened by its width on each side,
            :meth:`~bothrow.physics.CellDescription.theta_from_unit`) instead of the stated ones.
    """

    #: The old cell's outcomes ``(X, y, side)`` a restarted account keeps (:meth:`tempered`).
    _base: tuple[Tensor, Tensor, Tensor] | None = None
    #: Their untempered log likelihood under each particle, ``N``.
    _base_loglik: Tensor | None = None
    #: The weight of each of them in the posterior (0: none kept).
    base_weight = 0.0
    #: Per particle, the unknowns the Metropolis moves leave alone (``N x 6``; None: none),
    #: set by :meth:`refreshed`: those a hypothesis about a change kept from the old cell.
    _frozen: Tensor | None = None

    def __init__(
        self,
        description: CellDescription,
        space: Space,
        sides: bool = False,
        particles: int = 512,
        predict_particles: int = 16,
        delay_nodes: int = 2,
        moves: int = 5,
        seed: int = 0,
        doubted: bool = False,
    ) -> None:
        for name, v, low in (
            ("particles", particles, 8),
            ("predict_particles", predict_particles, 1),
            ("delay_nodes", delay_nodes, 1),
            ("moves", moves, 0),
        ):
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < low:
                raise InvalidInput(f"{name}={v!r} must be an integer >= {low}")
        self.description = description
        self.space = space
        self.sides = bool(sides)
        self.n_particles = int(particles)
        self.n_predict = int(predict_particles)
        self.delay_nodes = int(delay_nodes)
        self.moves = int(moves)
        self.doubted = bool(doubted)
        #: Seed of the initial Sobol sample (:meth:`fresh` starts from the same one).
        self.seed = int(seed)
        self._columns = _physics_columns(space)
        lo = np.concatenate([space.context.lower_array, space.action.lower_array])
        hi = np.concatenate([space.context.upper_array, space.action.upper_array])
        self._lo = torch.as_tensor(lo, dtype=torch.float64)
        self._width = torch.as_tensor(hi - lo, dtype=torch.float64)
        from scipy.stats import qmc

        sobol = qmc.Sobol(len(description.priors), scramble=True, seed=seed)
        m = max(0, (self.n_particles - 1).bit_length())
        #: Particles in the prior's unit cube, ``N x 6``.
        self.U = torch.as_tensor(sobol.random_base2(m)[: self.n_particles], dtype=torch.float64)
        # A bucket narrower than the object is no cell: such particles of the doubted priors
        # carry no prior weight (the stated ranges cannot produce one).
        if not self._weigh_feasible():
            raise InvalidInput("no particle of the prior has a bucket wider than the object")
        #: Log likelihood of the data seen so far under each particle, ``N``.
        self.loglik = torch.zeros(self.n_particles, dtype=torch.float64)
        #: Estimate of the log marginal likelihood (evidence) of the data seen so far.
        self.log_evidence = 0.0
        self._data: tuple[Tensor, Tensor, Tensor] | None = None
        #: Diagnostics of the last update (effective sample size, resampled, acceptance).
        self.info: dict[str, Any] = {}

    def _weigh_feasible(self) -> bool:
        """Equal weights on the particles that are cells, none on the others; False if none is.

        Sets the normalised log weights :attr:`logw` and the prediction particles.
        """
        feasible = self.feasible(self.U)
        n_ok = int(feasible.sum())
        if n_ok == 0:
            return False
        n = self.U.shape[0]
        #: Normalised log weights, ``N``.
        self.logw = torch.where(
            feasible,
            torch.full((n,), -math.log(n_ok), dtype=torch.float64),
            torch.full((n,), -math.inf, dtype=torch.float64),
        )
        ok = np.flatnonzero(feasible.numpy())
        self._set_prediction(ok[np.arange(self.n_predict) % ok.size])
        return True

    def fresh(self) -> LandingPosterior:
        """This posterior's prior: the same settings and initial particles, no outcomes seen."""
        return LandingPosterior(
            self.description,
            self.space,
            self.sides,
            self.n_particles,
            self.n_predict,
            self.delay_nodes,
            self.moves,
            self.seed,
            self.doubted,
        )

    # -- the landing model ----------------------------------------------------------------------

    def theta(self, U: Tensor | None = None) -> Tensor:
        """Particles (``N x 6``, or ``U``'s) in SI units, columns :data:`THETA_NAMES`."""
        return self.description.theta_from_unit(self.U if U is None else U, self.doubted)

    def feasible(self, U: Tensor) -> Tensor:
        """Which particles ``U`` (``N x 6``, unit cube) are cells: openings wider than objects."""
        th = self.theta(U)
        return th[:, 1] - th[:, 0] > 2.0 * self.description.object_radius

    def _si(self, X: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        """``(s, t, y, z)`` in SI units from joint unit-cube points ``b x d``."""
        P = self._lo + self._width * X
        i_s, i_t, i_y, i_z = self._columns
        return P[:, i_s], P[:, i_t], P[:, i_y], P[:, i_z]

    def class_probabilities(
        self, X: Tensor, theta: Tensor, paired: bool = False
    ) -> tuple[Tensor, Tensor]:
        """``(P_short, P_long)`` of throws ``X`` (``b x d``, unit cube) under each of ``theta``.

        The landing point is evaluated at ``K`` delays spanning the release window and taken
        as linear in the delay between them, so each segment's probability of landing below
        an edge ``c`` is exact for a uniform delay plus Gaussian scatter ``sigma``:
        ``(sigma / (x_1 - x_0)) [G((c - x_0) / sigma) - G((c - x_1) / sigma)]`` with
        ``G(u) = u Phi(u) + phi(u)``, the antiderivative of ``Phi``.

        Returns:
            Two tensors of shape ``b x J`` for ``J`` rows of ``theta``; with ``paired`` (``theta``
            of ``b`` rows), throw ``i`` under ``theta[i]`` alone, shape ``b``.
        """
        d = self.description
        # Single precision: the landing is known to far better than a millimetre either way,
        # and the batched decisions that evaluate it are memory-bound.
        f32 = torch.float32
        s, t, y, z = (c.to(f32).reshape(-1, 1, 1) for c in self._si(X))
        shape = (-1, 1, 1) if paired else (1, -1, 1)
        near, far, lat, spread, vmax, amax = (theta[:, i].to(f32).reshape(shape) for i in range(6))
        k = self.delay_nodes
        q = torch.linspace(-0.5, 0.5, k + 1, dtype=f32).reshape(1, 1, -1)
        x = landing(d, s, t, y, z, lat + spread * q, vmax, amax)  # b x J x (K + 1)
        sigma = d.landing_noise
        step = x[..., 1:] - x[..., :-1]
        # A segment much narrower than the scatter (the move over before the release) is a
        # point: the difference of G would cancel, so it is Phi at the segment's middle.
        narrow = step.abs() < 0.05 * sigma
        scale = sigma / torch.where(narrow, torch.full_like(step, sigma), step)
        middle = 0.5 * (x[..., 1:] + x[..., :-1])

        def below(edge: Tensor) -> Tensor:
            g = _antiderivative_cdf((edge - x) / sigma)
            wide = scale * (g[..., :-1] - g[..., 1:])
            point = _tail_cdf((edge - middle) / sigma)
            return torch.where(narrow, point, wide).clamp(0.0, 1.0).mean(-1)

        short = below(near + d.object_radius)
        long = 1.0 - below(far - d.object_radius)
        if paired:
            short, long = short[:, 0], long[:, 0]
        return short.to(X.dtype), long.to(X.dtype)

    def _outcome_loglik(self, X: Tensor, y: Tensor, side: Tensor, theta: Tensor) -> Tensor:
        """Log likelihood of each outcome under each particle, ``n x J`` (outliers mixed in)."""
        eps = self.description.outlier_rate
        short, long = self.class_probabilities(X, theta)
        p_in = (1.0 - short - long).clamp_min(0.0)
        yy, ss = y.reshape(-1, 1), side.reshape(-1, 1)
        if self.sides:
            p_miss = torch.where(ss < 0, short, torch.where(ss > 0, long, short + long))
            chance = torch.where(ss == 0, 2.0 / 3.0, 1.0 / 3.0)
            p_fail = (1.0 - eps) * p_miss + eps * chance
            p_ok = (1.0 - eps) * p_in + eps / 3.0
        else:
            p_fail = (1.0 - eps) * (short + long) + eps / 2.0
            p_ok = (1.0 - eps) * p_in + eps / 2.0
        p = torch.where(yy > 0.5, p_ok, p_fail)
        return torch.log(p.clamp_min(_PROB_FLOOR))

    def loglik_of(self, U: Tensor, X: Tensor, y: Tensor, side: Tensor) -> Tensor:
        """Summed log likelihood of outcomes ``(X, y, side)`` under particles ``U``, shape ``N``."""
        theta = self.theta(U)
        total = torch.zeros(U.shape[0], dtype=torch.float64)
        chunk = max(1, 2**21 // max(1, U.shape[0] * self.delay_nodes))
        for i in range(0, X.shape[0], chunk):
            sl = slice(i, i + chunk)
            total = total + self._outcome_loglik(X[sl], y[sl], side[sl], theta).sum(0)
        return total

    # -- the posterior --------------------------------------------------------------------------

    @property
    def ess(self) -> float:
        """Effective sample size of the particle weights."""
        w = torch.exp(self.logw)
        return float(1.0 / (w * w).sum())

    def updated(
        self, X: Tensor, y: Tensor, side: Tensor, rng: np.random.Generator
    ) -> LandingPosterior:
        """The posterior given every outcome ``(X, y, side)``, from this one (not changed).

        When the data extend the data this posterior has seen, only the new outcomes are
        scored; when they are a training window that slid (the oldest outcomes dropped, new
        ones added), the dropped outcomes' log likelihoods are taken off and the new ones'
        added; otherwise every particle is re-scored on all of them (importance weights
        ``p(D_new | theta) / p(D_old | theta)`` keep the update exact in every case).

        Args:
            X: Throws in the unit cube, ``n x d``.
            y: 1 success, 0 failure, ``n``.
            side: -1 short, +1 long, 0 unknown side (or success), ``n``.
            rng: Source of the resampling and Metropolis randomness.
        """
        start = time.perf_counter()
        new = object.__new__(LandingPosterior)
        new.__dict__.update(self.__dict__)
        old = self._data
        dropped = None if old is None else _dropped_rows(old, (X, y, side))
        if old is None or dropped is None:
            loglik = self.loglik_of(self.U, X, y, side)
        else:
            kept = old[0].shape[0] - dropped
            loglik = self.loglik + self.loglik_of(self.U, X[kept:], y[kept:], side[kept:])
            if dropped:
                loglik = loglik - self.loglik_of(self.U, *(t[:dropped] for t in old))
        logw = self.logw + (loglik - self.loglik)
        # Z(D) / Z(D_old) = E over the old posterior of p(D | theta) / p(D_old | theta): the
        # new data's evidence, for an extension (the usual SMC increment) as for any other data.
        increment = float(torch.logsumexp(logw, 0))
        logw = logw - increment
        new.U, new.loglik, new.logw = self.U, loglik, logw
        new.log_evidence = self.log_evidence + increment
        new._data = (X.clone(), y.clone(), side.clone())
        ess = new.ess
        info: dict[str, Any] = {"ess_before": ess, "resampled": False, "acceptance": float("nan")}
        if ess < 0.5 * self.n_particles:
            new._resample_move(rng, info)
        new.info = info | {"ess": new.ess, "seconds": time.perf_counter() - start}
        new._set_prediction(_systematic(np.exp(new.logw.numpy()), new.n_predict, rng))
        return new

    def _scores(self, U: Tensor) -> tuple[Tensor, Tensor]:
        """Log likelihood of particles ``U`` on the data and (untempered) on the kept old throws."""
        zeros = torch.zeros(U.shape[0], dtype=torch.float64)
        data = zeros if self._data is None else self.loglik_of(U, *self._data)
        base = zeros if self._base is None else self.loglik_of(U, *self._base)
        return data, base

    def _resample_move(self, rng: np.random.Generator, info: dict[str, Any]) -> None:
        idx = torch.as_tensor(_systematic(np.exp(self.logw.numpy()), self.n_particles, rng))
        U, loglik = self.U[idx], self.loglik[idx]
        if self._frozen is not None:
            self._frozen = self._frozen[idx]
        free = None if self._frozen is None else (~self._frozen).to(U.dtype)
        base = torch.zeros_like(loglik) if self._base_loglik is None else self._base_loglik[idx]
        lam = self.base_weight
        n, dim = U.shape
        # Scaled particle covariance (Roberts & Rosenthal's 2.38 / sqrt(d)), regularised.
        cov = torch.cov(U.mT) + 1e-8 * torch.eye(dim, dtype=U.dtype)
        scale = 2.38 / math.sqrt(dim)
        accepted = 0
        for _ in range(self.moves):
            chol = torch.linalg.cholesky(scale**2 * cov)
            step = torch.as_tensor(rng.standard_normal((n, dim)), dtype=U.dtype) @ chol.mT
            prop = U + (step if free is None else step * free)
            inside = ((prop >= 0.0) & (prop <= 1.0)).all(-1)
            if self.doubted:
                inside = inside & self.feasible(prop.clamp(0.0, 1.0))
            ll_prop = torch.full_like(loglik, -math.inf)
            base_prop = torch.full_like(loglik, -math.inf)
            if bool(inside.any()):
                ll_prop[inside], base_prop[inside] = self._scores(prop[inside])
            target = torch.where(inside, ll_prop + lam * base_prop, -math.inf)
            log_u = torch.as_tensor(np.log(rng.random(n)), dtype=U.dtype)
            accept = inside & (log_u < target - (loglik + lam * base))
            U = torch.where(accept.unsqueeze(-1), prop, U)
            loglik = torch.where(accept, ll_prop, loglik)
            base = torch.where(accept, base_prop, base)
            rate = float(accept.double().mean())
            accepted += int(accept.sum())
            # Keep the acceptance near a quarter: shrink a proposal that is rejected too often.
            scale *= 0.6 if rate < 0.15 else (1.3 if rate > 0.45 else 1.0)
        self.U, self.loglik = U, loglik
        if self._base is not None:
            self._base_loglik = base
        self.logw = torch.full((n,), -math.log(n), dtype=U.dtype)
        info["resampled"] = True
        info["acceptance"] = accepted / max(1, n * self.moves)

    def refreshed(
        self, rng: np.random.Generator, groups: tuple[tuple[str, ...], ...] = REFRESH_GROUPS
    ) -> LandingPosterior:
        """An account of a changed cell: each particle one hypothesis about what changed.

        A change moves some of the cell's unknowns (a worn gripper the release, a moved bucket
        its walls) and leaves the others. The particles are drawn from this posterior and
        split evenly among the hypotheses ``groups`` and "everything changed": a particle of
        hypothesis ``g`` draws the unknowns of ``g`` afresh from the prior and keeps the
        others, which the Metropolis moves then leave alone (its account of them is the old
        posterior's). The new cell's outcomes, added by :meth:`updated`, weigh the hypotheses
        against each other as they weigh the particles: the joint target is the old
        posterior of the kept unknowns times the prior of the redrawn ones, times the new
        outcomes' likelihood, and the moves of the redrawn unknowns alone keep it.

        Args:
            rng: Source of the draws.
            groups: Names of :data:`~bothrow.physics.THETA_NAMES`, one tuple per hypothesis.

        Raises:
            InvalidInput: For a name that is not one of the unknowns.
        """
        names = list(THETA_NAMES)
        for g in groups:
            for name in g:
                if name not in names:
                    raise InvalidInput(f"{name!r} is not one of the unknowns {names}")
        new = self.fresh()
        n, dim = new.U.shape
        idx = torch.as_tensor(_systematic(np.exp(self.logw.numpy()), n, rng))
        U = self.U[idx].clone()
        hypothesis = torch.as_tensor(rng.permutation(n) % (len(groups) + 1))
        redraw = torch.ones(n, dim, dtype=torch.bool)  # the last hypothesis: all of them
        for h, g in enumerate(groups):
            cols = [names.index(name) for name in g]
            row = torch.zeros(dim, dtype=torch.bool)
            row[cols] = True
            redraw[hypothesis == h] = row
        prior = torch.as_tensor(rng.random((n, dim)), dtype=U.dtype)
        new.U = torch.where(redraw, prior, U)
        new._frozen = ~redraw
        if not new._weigh_feasible():
            return self.fresh()
        new.info = {"refreshed": len(groups) + 1}
        return new

    def tempered(
        self, X: Tensor, y: Tensor, side: Tensor, weight: float, rng: np.random.Generator
    ) -> LandingPosterior:
        """This posterior's prior, with outcomes ``(X, y, side)`` kept at ``weight`` each.

        The account a changed cell restarts from: ``p(theta) L_old(theta)^weight``, a power
        prior. An unknown the change did not touch stays about where the old throws put it
        (as if ``weight * n`` of them had been seen), one it did touch is free to move as soon
        as the new outcomes disagree. The particles are brought there by annealing from the
        prior: the old throws' weight rises from 0 in steps that keep half the effective sample
        size, each followed by resampling and Metropolis moves, to ``weight``. Later
        :meth:`updated` calls add the new cell's outcomes at full weight, and the moves keep
        the old throws' tempered term.

        Args:
            X: The old cell's throws in the unit cube, ``n x d``.
            y: Their outcomes, 1 success, 0 failure.
            side: Their miss sides (-1 short, +1 long, 0 unknown or success).
            weight: Weight of each old outcome, in ``[0, 1]`` (0: the prior itself).
            rng: Source of the resampling and Metropolis randomness.

        Raises:
            InvalidInput: For a weight outside ``[0, 1]``.
        """
        w = float(weight)
        if not 0.0 <= w <= 1.0:
            raise InvalidInput(f"weight={weight!r} must be in [0, 1]")
        new = self.fresh()
        if w == 0.0 or X.shape[0] == 0:
            return new
        start = time.perf_counter()
        new._base = (X.clone(), y.clone(), side.clone())
        full = new.loglik_of(new.U, X, y, side)
        new._base_loglik = full
        half = 0.5 * new.n_particles

        def ess(lw: Tensor) -> float:
            p = torch.softmax(lw, 0)
            return float(1.0 / (p * p).sum())

        tau, steps = 0.0, 0
        while tau < w:
            full = new._base_loglik
            if ess(new.logw + (w - tau) * full) >= half:
                nxt = w
            else:
                lo, hi = tau, w
                for _ in range(40):
                    mid = 0.5 * (lo + hi)
                    lo, hi = (mid, hi) if ess(new.logw + (mid - tau) * full) >= half else (lo, mid)
                nxt = max(lo, tau + 1e-6 * w)
            lw = new.logw + (nxt - tau) * full
            increment = float(torch.logsumexp(lw, 0))
            new.logw = lw - increment
            new.log_evidence += increment
            tau = new.base_weight = nxt
            steps += 1
            if new.ess < half or tau >= w:
                new._resample_move(rng, {})
        new.info = {"ess": new.ess, "steps": steps, "seconds": time.perf_counter() - start}
        new._set_prediction(_systematic(np.exp(new.logw.numpy()), new.n_predict, rng))
        return new

    def _set_prediction(self, idx: np.ndarray) -> None:
        unique, counts = np.unique(idx, return_counts=True)
        self._theta_pred = self.theta(self.U[torch.as_tensor(unique)])
        self._w_pred = torch.as_tensor(counts / counts.sum(), dtype=torch.float64)

    # -- predictions ----------------------------------------------------------------------------

    def probability(
        self, X: Tensor, theta: Tensor | None = None, weights: Tensor | None = None
    ) -> Tensor:
        """``P_phys(success)`` at ``X`` (``b x d``, unit cube), differentiable in ``X``.

        The mixture over the prediction particles, or over ``theta`` (``J x 6``) with
        ``weights`` (``J``, summing to 1) when given; outliers mixed in.
        """
        if theta is None or weights is None:
            theta, weights = self._theta_pred, self._w_pred
        eps = self.description.outlier_rate
        short, long = self.class_probabilities(X, theta)
        p_in = (1.0 - short - long).clamp_min(0.0) @ weights
        return (1.0 - eps) * p_in + eps / 2.0

    def probabilities(self, X: Tensor, theta: Tensor, paired: bool = False) -> Tensor:
        """``P_phys(success)`` at ``X`` under each of ``theta`` (``b x J``; outliers mixed in).

        With ``paired`` (``theta`` of ``b`` rows), throw ``i`` under ``theta[i]``, shape ``b``.
        """
        return self.success_of(*self.class_probabilities(X, theta, paired))

    def success_of(self, short: Tensor, long: Tensor) -> Tensor:
        """``P_phys(success)`` from the chances of landing short and long (outliers mixed in)."""
        eps = self.description.outlier_rate
        return (1.0 - eps) * (1.0 - short - long).clamp_min(0.0) + eps / 2.0

    def miss_sides(self, X: Tensor) -> tuple[Tensor, Tensor]:
        """Marginal ``(P_short, P_long)`` at ``X`` (``b x d``), without outliers."""
        short, long = self.class_probabilities(X, self._theta_pred)
        return short @ self._w_pred, long @ self._w_pred

    def summary(self) -> dict[str, tuple[float, float]]:
        """Posterior mean and standard deviation of each unknown (SI units), by name."""
        w = torch.exp(self.logw)
        th = self.theta()
        mean = w @ th
        sd = torch.sqrt((w @ (th - mean) ** 2).clamp_min(0.0))
        return {n: (float(m), float(s)) for n, m, s in zip(THETA_NAMES, mean, sd, strict=True)}


def _physics_columns(space: Space) -> tuple[int, int, int, int]:
    """Joint columns of ``s``, ``t``, ``y``, ``z``; the physics needs exactly these variables."""
    ctx, act = space.context.names, space.action.names
    missing = [n for n in ("t", "y", "z") if n not in act]
    if missing or "s" not in ctx:
        raise InvalidInput(
            f"the physics-informed model needs a context 's' and actions 't', 'y', 'z' "
            f"(SI units); this space has context {ctx} and actions {act}"
        )
    d_s = len(ctx)
    return ctx.index("s"), d_s + act.index("t"), d_s + act.index("y"), d_s + act.index("z")


class PhysicsGP(GPClassifier):
    """Physics-informed probit classifier: a landing model with learned unknowns, plus a GP.

    ``P(success)`` comes from the particle posterior's landing model
    (:class:`LandingPosterior`), on the probit scale, plus a GP residual over (context,
    action); see the module's documentation. Unlike the plain classifier, the model is usable
    before its first fit (the prior over the cell is already a prediction), so the first throw
    is the one the drawings suggest.

    Args:
        space: Context and action spaces (with ``s`` and ``t``, ``y``, ``z``).
        description: The cell description (:func:`bothrow.physics.paper_cell` by default), or
            the path of a TOML/JSON cell file.
        sides: Use the side of a miss (short / long) when the outcome says it.
        particles: Particles of the posterior over the cell's unknowns.
        predict_particles: Particles behind each prediction.
        residual: Learn a GP residual on top of the physics (False: the physics alone).
        seed: Seed of the initial particle sample.
        doubt: Keep the doubted account of the cell (the description's ``range_doubt``
            above 0): False keeps the stated ranges alone.
        memory: Weight of each old throw in the account a detected change restarts from
            (:meth:`restarted` with ``transfer``), in ``[0, 1]``; 0 restarts from the priors.
        memory_throws: The most recent old throws that account keeps (0: none).
        refresh: How a detected change restarts the account of the cell without old
            throws: ``"prior"`` (every unknown from its prior) or ``"groups"``
            (:meth:`LandingPosterior.refreshed`: hypotheses that each redraw one group of
            unknowns and keep the others).
        **gp_options: The residual classifier's options (``max_inducing``, ``kernel``, ...).

    Example:
        >>> model = PhysicsGP(paper_space())
        >>> X = torch.tensor([[0.5, 0.5, 0.5, 0.5]], dtype=torch.float64)
        >>> bool(0.0 < float(model.probability(X)) < 1.0)
        True
    """

    name = "gp-phys"
    priors = RESIDUAL_PRIORS
    #: Whether :meth:`fitted` takes the miss sides.
    uses_sides = True
    # Defaults of the restart's memory for models pickled before it existed.
    memory = MEMORY
    memory_throws = MEMORY_THROWS
    refresh = REFRESH
    restart_history = MEMORY_THROWS if MEMORY > 0.0 else 0

    def __init__(
        self,
        space: Space | None = None,
        description: CellDescription | str | None = None,
        sides: bool = False,
        particles: int = 512,
        predict_particles: int = 16,
        residual: bool = True,
        residual_scale: float = RESIDUAL_SCALE,
        seed: int = 0,
        doubt: bool = True,
        memory: float = MEMORY,
        memory_throws: int = MEMORY_THROWS,
        refresh: str = REFRESH,
        _posterior: LandingPosterior | None = None,
        _doubt: LandingPosterior | None = None,
        _gp: _LatentGP | None = None,
        **gp_options: Any,
    ) -> None:
        space = space or paper_space()
        if description is None:
            description = paper_cell()
        elif isinstance(description, str):
            description = CellDescription.load(description)
        elif not isinstance(description, CellDescription):
            raise InvalidInput(
                f"description={description!r} is neither a CellDescription nor a file path"
            )
        self.space = space
        self.description = description
        self.sides = bool(sides)
        self.residual = bool(residual)
        scale = float(residual_scale)
        if not (math.isfinite(scale) and scale > 0.0):
            raise InvalidInput(f"residual_scale={residual_scale!r} must be a positive number")
        self.residual_scale = scale
        if scale != RESIDUAL_SCALE:
            self.priors = residual_priors(scale)
        self.gp_options = dict(gp_options)
        self.doubt = bool(doubt)
        w = float(memory)
        if not 0.0 <= w <= 1.0:
            raise InvalidInput(f"memory={memory!r} must be in [0, 1]")
        if isinstance(memory_throws, bool) or not isinstance(memory_throws, (int, np.integer)):
            raise InvalidInput(f"memory_throws={memory_throws!r} must be an integer >= 0")
        if memory_throws < 0:
            raise InvalidInput(f"memory_throws={memory_throws!r} must be an integer >= 0")
        if refresh not in ("prior", "groups"):
            raise InvalidInput(f"refresh={refresh!r} is not one of 'prior', 'groups'")
        self.refresh = str(refresh)
        self.memory = w
        self.memory_throws = int(memory_throws)
        #: How many old throws :meth:`restarted` takes (the controller passes them).
        self.restart_history = self.memory_throws if w > 0.0 else 0
        if _posterior is None:

            def account(doubted: bool) -> LandingPosterior:
                return LandingPosterior(
                    description, space, self.sides, particles, predict_particles, seed=seed,
                    doubted=doubted,
                )  # fmt: skip

            #: The posterior over the cell with the ranges as stated.
            self.cell_posterior = account(False)
            #: The posterior with the ranges doubted (None: not kept).
            keep = self.doubt and description.range_doubt > 0.0
            self.doubt_posterior = account(True) if keep else None
        else:
            self.cell_posterior, self.doubt_posterior = _posterior, _doubt
        super().__init__(space.dim, _gp=_gp, **gp_options)
        self.name = "gp-phys-sides" if self.sides else "gp-phys"

    @property
    def is_fitted(self) -> bool:
        """Always: before any throw the prior over the cell already predicts."""
        return True

    @property
    def log_doubt_odds(self) -> float:
        """Log posterior odds of the doubted ranges against the stated ones (nan: not kept).

        The log Bayes factor of the two accounts' evidences plus the prior log odds
        ``log(range_doubt / (1 - range_doubt))``.
        """
        if self.doubt_posterior is None:
            return float("nan")
        q = self.description.range_doubt
        bf = self.doubt_posterior.log_evidence - self.cell_posterior.log_evidence
        return bf + math.log(q / (1.0 - q))

    @property
    def doubted(self) -> bool:
        """Whether the outcomes favour the doubted ranges, so the model predicts with them."""
        return self.doubt_posterior is not None and self.log_doubt_odds > 0.0

    def beyond_ranges(self) -> dict[str, tuple[float, float, float, float]]:
        """The unknowns the doubted account places outside the cell file's ranges.

        Returns:
            ``name -> (posterior mean, sd, stated low, stated high)``, SI units, for each
            unknown whose mean under the doubted account lies outside its stated range; empty
            while the stated ranges are favoured (:attr:`doubted` False).
        """
        if not self.doubted:
            return {}
        assert self.doubt_posterior is not None
        out = {}
        summary = self.doubt_posterior.summary()
        for name, prior in zip(THETA_NAMES, self.description.priors, strict=True):
            mean, sd = summary[name]
            if not prior.low <= mean <= prior.high:
                out[name] = (mean, sd, prior.low, prior.high)
        return out

    @property
    def landing_posterior(self) -> LandingPosterior:
        """The account of the cell behind the predictions.

        The stated ranges', or the doubted ranges' once the outcomes favour them
        (:attr:`doubted`).
        """
        if self.doubted:
            assert self.doubt_posterior is not None
            return self.doubt_posterior
        return self.cell_posterior

    def prior_mean(self, X: Tensor) -> Tensor:
        """The physics' prediction on the probit scale, ``Phi^-1(P_phys)``, at ``X``."""
        return _probit(self.landing_posterior.probability(X))

    def fitted(self, X: Tensor, y: Tensor, seed: int = 0, side: Tensor | None = None) -> PhysicsGP:
        """Update the posterior over the cell, then fit the residual; self is unchanged.

        Args:
            X: Throws in the unit cube, ``n x d``.
            y: 1 success, 0 failure, ``n``.
            seed: Seed of the particle resampling and moves.
            side: Miss sides (-1 short, +1 long, 0 unknown), ``n``; ignored unless the model
                uses sides.

        Raises:
            InvalidInput: For wrong shapes, labels or sides.
        """
        X, y = self._check_data(X, y)
        if side is None or not self.sides:
            side_t = torch.zeros_like(y)
        else:
            side_t = torch.as_tensor(side, dtype=torch.float64).reshape(-1)
            if side_t.shape != y.shape:
                raise InvalidInput(f"side has shape {tuple(side_t.shape)}, y {tuple(y.shape)}")
            bad = ~((side_t == -1) | (side_t == 0) | (side_t == 1))
            if bool(bad.any()):
                raise InvalidInput(f"sides must be -1, 0 or 1, got {float(side_t[bad][0])!r}")
            side_t = torch.where(y > 0.5, torch.zeros_like(side_t), side_t)
        start = time.perf_counter()
        posterior = self.cell_posterior.updated(X, y, side_t, np.random.default_rng(seed))
        doubt = self.doubt_posterior
        if doubt is not None:
            doubt = doubt.updated(X, y, side_t, np.random.default_rng([seed, 1]))
        t_physics = time.perf_counter() - start

        def make(gp: _LatentGP) -> GPClassifier:
            return self._like(posterior, doubt, gp)

        if not self.residual:
            new = make(self.model)
            new.train_inputs = (X,)
            new.fit_info = {"n": int(X.shape[0]), "seconds": t_physics}
        else:
            new = self._fit_into(make, X, y, seed)
        new.fit_info = new.fit_info | {
            "physics_seconds": t_physics,
            "ess": posterior.info.get("ess", float("nan")),
            "resampled": posterior.info.get("resampled", False),
            "doubted": new.doubted,
            "log_doubt_odds": new.log_doubt_odds,
        }
        assert isinstance(new, PhysicsGP)
        return new

    #: A resume need not refit this model on the throws before a change: :meth:`restarted`
    #: takes no posterior from the old model, only (with ``transfer``) the old throws.
    restart_transfers = False

    def restarted(
        self, transfer: bool = False, history: tuple[Tensor, Tensor, Tensor] | None = None
    ) -> GPClassifier:
        """The model a detected change of the cell starts from.

        What the model becomes after :meth:`~bothrow.controller.Controller.adapt`. A change of
        the cell (a longer release delay, a moved bucket) is a change of some of its unknowns.

        * ``window`` (``transfer`` False): the particle posteriors start again from the cell
          file's priors, and the changed cell is learnt as a new one is;
        * ``transfer``: they start from the old throws ``history`` kept at weight
          :attr:`memory` each (:meth:`LandingPosterior.tempered`, a power prior), so what
          the change left alone (the bucket when the delay moved) need not be learnt again,
          while what it changed moves with the first outcomes that disagree.

        Either way the residual keeps its hyper-parameters and none of its posterior
        (:meth:`GPClassifier.restarted`): it is what the physics got wrong about the old
        cell, relative to unknowns that may have moved.

        Args:
            transfer: Keep a tempered account of the old throws.
            history: The old cell's most recent throws ``(X, y, side)`` (unit cube, labels,
                sides), at most :attr:`memory_throws` of them are kept; None or empty
                restarts from the priors.
        """
        gp = GPClassifier.restarted(self).model  # the residual's hyper-parameters, no posterior
        doubt = self.doubt_posterior
        keep = history is not None and self.restart_history > 0 and history[0].shape[0] > 0
        if not (transfer and keep):
            if self.refresh == "groups":
                seed = self.cell_posterior.seed
                cell = self.cell_posterior.refreshed(np.random.default_rng([seed, 4]))
                if doubt is not None:
                    doubt = doubt.refreshed(np.random.default_rng([seed, 5]))
            else:
                cell = self.cell_posterior.fresh()
                doubt = None if doubt is None else doubt.fresh()
            new = self._like(cell, doubt, gp)
            new._fitted = False
            return new
        assert history is not None
        X, y, side = (torch.as_tensor(v, dtype=torch.float64) for v in history)
        X, y = self._check_data(X, y)
        side = side.reshape(-1)
        if not self.sides:
            side = torch.zeros_like(y)
        side = torch.where(y > 0.5, torch.zeros_like(side), side)
        n = self.memory_throws
        X, y, side = X[-n:], y[-n:], side[-n:]
        seed = self.cell_posterior.seed
        posterior = self.cell_posterior.tempered(
            X, y, side, self.memory, np.random.default_rng([seed, 2])
        )
        if doubt is not None:
            doubt = doubt.tempered(X, y, side, self.memory, np.random.default_rng([seed, 3]))
        new = self._like(posterior, doubt, gp)
        new._fitted = False
        return new

    def _like(
        self, posterior: LandingPosterior, doubt: LandingPosterior | None, gp: _LatentGP
    ) -> PhysicsGP:
        """A model with this one's settings around the given accounts of the cell and residual."""
        return PhysicsGP(
            self.space,
            self.description,
            self.sides,
            residual=self.residual,
            residual_scale=self.residual_scale,
            doubt=self.doubt,
            memory=self.memory,
            memory_throws=self.memory_throws,
            refresh=self.refresh,
            _posterior=posterior,
            _doubt=doubt,
            _gp=gp,
            **self.gp_options,
        )

    def sample_prior_means(self, generator: torch.Generator, n: int) -> Callable[..., Tensor]:
        """The physics of ``n`` particles drawn from the posterior, on the probit scale.

        A posterior sample of the whole model (:meth:`sample_path`, Thompson sampling) is a
        cell drawn from the posterior over its unknowns plus a draw of the residual.

        Returns:
            ``mean(X, which=None)``: every drawn cell at every point of ``X``, ``batch x n``;
            with ``which`` (``batch`` integers) the cell ``which[i]`` at ``X[i]``, ``batch``.
            ``mean.split(X)`` gives every drawn cell's mean with the share of its misses that
            land short (``batch x n`` each).
        """
        post = self.landing_posterior
        w = torch.exp(post.logw)
        if n == 1:
            j = torch.multinomial(w, 1, generator=generator)
        else:
            j = torch.multinomial(w, n, replacement=True, generator=generator)
        theta = post.theta(post.U[j])
        one = torch.ones(1, dtype=torch.float64)

        def mean(X: Tensor, which: Tensor | None = None) -> Tensor:
            if which is None:
                if n == 1:
                    return _probit(post.probability(X, theta, one)).unsqueeze(-1)
                return _probit(post.probabilities(X, theta))
            return _probit(post.probabilities(X, theta[which.reshape(-1)], paired=True))

        def split(X: Tensor) -> tuple[Tensor, Tensor]:
            """Every drawn cell's probit mean and the share of its misses that land short."""
            short, long = post.class_probabilities(X, theta)
            p = post.success_of(short, long)
            miss = short + long
            share = torch.where(miss > _TINY_MISS, short / miss.clamp_min(_TINY_MISS), 0.5)
            return _probit(p), share

        setattr(mean, "split", split)  # noqa: B010
        return mean

    def miss_sides(self, X: Tensor) -> tuple[Tensor, Tensor]:
        """The physics' ``(P_short, P_long)`` at ``X`` (``b x d``)."""
        return self.landing_posterior.miss_sides(X)

    def __repr__(self) -> str:
        n = self.train_inputs[0].shape[0]
        doubted = ", doubted" if self.doubted else ""
        return f"PhysicsGP({self.description.name!r}, sides={self.sides}, n={n}{doubted})"
