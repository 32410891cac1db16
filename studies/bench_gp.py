"""Benchmark: GP refit time against the number of throws, and the cost of one decision.

Prints, on the projectile simulator's paper space:

* GP classifier fit time at 50, 300, 1,000 and 10,000 throws: a fit from the prior (cold) and
  the warm-started refit after one more throw (what the sequential protocol pays per throw);
* the physics-informed model's first fit and its refit after one more throw;
* one decision (``act`` and ``best``) for each acquisition, p50 and p99 over repeated calls on
  a GP fitted to 300 throws, and the paper's decision (MLP, greedy from 20 random L-BFGS-B
  starts) in the same run, with the ratios.

With ``--window`` it instead times what a refit costs as the log grows to a year of throws
(``--window-sizes``, up to 100,000): a controller of the ``gp`` preset is fed a synthetic log of
a line that mostly exploits (80% of the throws at actions that succeed with probability > 0.5,
20% random, labelled from the exact success probability), fitted, fed one more throw and
refitted; once with its default training window (``max_data``) and, up to
``--full-max`` throws, on every throw. Beside each, the greedy policy's true ESR at 50 contexts.

``--batch-size`` sets the GP's minibatch (``batch_size``; 0: every throw) of ``--window``,
``--profile-refit``, ``--esr-window`` and ``--hash-actions``, to compare a refit on a minibatch
with one on every throw. ``--hash-actions PRESET ...`` prints a hash of the actions of a short
learning run of each preset, to show that two versions of bothrow throw the same.

Nothing is asserted; run it on a quiet machine::

    python -m studies.bench_gp --repeats 30
    python -m studies.bench_gp --window
    python -m studies.bench_gp --profile-refit 4096 --batch-size 0 1024
    python -m studies.bench_gp --hash-actions gp gp-phys --hash-throws 30
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable, Iterator, Sequence
from functools import partial
from typing import Any

import numpy as np
import torch


def _data(n: int, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    from sims.projectile import ProjectileCell

    cell = ProjectileCell(seed=seed)
    rng = np.random.default_rng(seed)
    S = cell.space.context.sample(rng, n)
    A = cell.space.action.sample(rng, n)
    # Random throws labelled from the exact success probability (~20% succeed).
    y = (rng.random(n) < cell.success_probability(S[:, 0], A)).astype(float)
    X = cell.space.joint_unit(S, A)
    return torch.as_tensor(X), torch.as_tensor(y)


def _decide(decide: Callable[[float], object], contexts: Iterator[float]) -> object:
    return decide(float(next(contexts)))


def _timed(fn: Callable[[], object], repeats: int) -> np.ndarray:
    out = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t)
    return np.asarray(out)


def bench_fits(sizes: Sequence[int], max_inducing: int = 128) -> None:
    """Cold fit and warm refit (one more throw) at each size."""
    from bothrow.models import GPClassifier

    print(f"GP classifier fit (paper space, d = 4, <= {max_inducing} inducing points)")
    print(f"{'throws':>8} {'cold s':>8} {'steps':>6} {'warm ms':>8} {'steps':>6} {'M':>5}")
    for n in sizes:
        X, y = _data(n + 1)
        t = time.perf_counter()
        cold = GPClassifier(X.shape[1], max_inducing=max_inducing).fitted(X[:n], y[:n])
        t_cold = time.perf_counter() - t
        t = time.perf_counter()
        warm = cold.fitted(X, y)
        t_warm = time.perf_counter() - t
        print(
            f"{n:>8} {t_cold:>8.2f} {cold.fit_info['steps']:>6} {1e3 * t_warm:>8.1f} "
            f"{warm.fit_info['steps']:>6} {warm.fit_info['inducing']:>5}",
            flush=True,
        )


def bench_physics_fits(sizes: Sequence[int]) -> None:
    """The physics-informed model: a fit on ``n`` throws, then the refit after one more."""
    from bothrow.models.physics import PhysicsGP

    print("Physics-informed model fit (512 particles, residual GP <= 128 inducing points)")
    print(f"{'throws':>8} {'first s':>8} {'refit ms':>9} {'physics ms':>11} {'resampled':>10}")
    for n in sizes:
        X, y = _data(n + 1)
        t = time.perf_counter()
        first = PhysicsGP().fitted(X[:n], y[:n])
        t_first = time.perf_counter() - t
        t = time.perf_counter()
        warm = first.fitted(X, y)
        t_warm = time.perf_counter() - t
        print(
            f"{n:>8} {t_first:>8.2f} {1e3 * t_warm:>9.1f} "
            f"{1e3 * warm.fit_info['physics_seconds']:>11.1f} {warm.fit_info['resampled']!s:>10}",
            flush=True,
        )


def _line_log(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A synthetic log of ``n`` throws of a line that mostly exploits: contexts, actions, y."""
    from sims.projectile import ProjectileCell

    cell = ProjectileCell(seed=seed)
    rng = np.random.default_rng(seed)
    S = cell.space.context.sample(rng, n)[:, 0]
    A = cell.space.action.sample(rng, n)
    good = rng.random(n) < 0.8
    todo = np.flatnonzero(good)
    while todo.size:
        cand = cell.space.action.sample(rng, todo.size)
        ok = cell.success_probability(S[todo], cand, nodes=17) > 0.5
        A[todo[ok]] = cand[ok]
        todo = todo[~ok]
    y = (rng.random(n) < cell.success_probability(S, A, nodes=17)).astype(int)
    return S, A, y


def _greedy_esr(ctrl: object, seed: int = 5) -> float:
    from sims.projectile import ProjectileCell

    cell = ProjectileCell(seed=seed)
    S = cell.space.context.sample(np.random.default_rng(seed), 50)[:, 0]
    A = ctrl.best_many(S, rng=np.random.default_rng(seed))  # type: ignore[attr-defined]
    return float(np.mean(cell.success_probability(S, A)))


def _model_options(batch_size: int | None, exact_steps: int | None = None) -> dict[str, Any]:
    """Preset options for a minibatch size and exact ``q(u)`` steps (None: the defaults)."""
    options: dict[str, Any] = {} if batch_size is None else {"batch_size": batch_size}
    return options if exact_steps is None else options | {"exact_steps": exact_steps}


def _variants(
    batches: Sequence[int | None], exact: Sequence[int] | None
) -> list[tuple[int | None, int | None]]:
    """Every (minibatch, exact steps) pair to compare; exact steps only beside a minibatch."""
    out: list[tuple[int | None, int | None]] = []
    for batch in batches:
        if exact is None or not batch:
            out.append((batch, None))
        else:
            out.extend((batch, k) for k in exact)
    return out


def bench_window(
    sizes: Sequence[int],
    full_max: int,
    preset: str = "gp",
    batch_size: int | None = None,
    exact_steps: int | None = None,
) -> None:
    """Refit time and greedy ESR against the log's length, windowed and on every throw."""
    from bothrow import Controller

    print(
        f"Refit on a growing log ({preset} preset, batch_size "
        f"{'default' if batch_size is None else batch_size}, exact_steps "
        f"{'default' if exact_steps is None else exact_steps}; synthetic line log, 80% "
        "exploiting)"
    )
    print(
        f"{'throws':>8} {'window':>7} {'trained':>8} {'batch':>6} {'cold s':>7} {'refit s':>8} "
        f"{'CPU s':>6} {'refit/throw us':>15} {'ESR':>6}"
    )
    S, A, y = _line_log(max(sizes) + 1)
    for n in sizes:
        for full in (False, True):
            if full and n > full_max:
                continue
            options: dict[str, Any] = {"max_data": 0} if full else {}
            options |= _model_options(batch_size, exact_steps)
            ctrl = Controller.preset(preset, seed=0, refit_every=0, **options)
            for i in range(n):
                ctrl.observe(S[i], A[i], int(y[i]))
            t = time.perf_counter()
            ctrl.refit()
            t_cold = time.perf_counter() - t
            ctrl.observe(S[n], A[n], int(y[n]))
            t, cpu = time.perf_counter(), time.process_time()
            ctrl.refit()
            t_warm, cpu = time.perf_counter() - t, time.process_time() - cpu
            trained = ctrl.training_data()[0].shape[0]
            label = "all" if full else str(ctrl.max_data)
            info: dict[str, Any] = getattr(ctrl.model, "fit_info", {})
            batch = info.get("batch", trained)
            print(
                f"{n:>8} {label:>7} {trained:>8} {batch:>6} {t_cold:>7.2f} {t_warm:>8.3f} "
                f"{cpu:>6.3f} {1e6 * t_warm / n:>15.2f} {_greedy_esr(ctrl):>6.3f}",
                flush=True,
            )


def profile_refit(
    n: int, preset: str = "gp", batch_size: int | None = None, exact_steps: int | None = None
) -> None:
    """Profile one steady refit (warm-started, one more throw) on ``n`` throws of the line log.

    The model starts from a 40-iteration fit on ``n - 1`` throws (a full cold fit costs
    minutes); prints the refit's wall and CPU seconds and the functions that took its time.
    ``batch_size`` is the model's minibatch (None: the preset's default).
    """
    import cProfile
    import pstats

    from bothrow import Controller
    from bothrow.models import GPClassifier

    S, A, y = _line_log(n)
    ctrl = Controller.preset(
        preset, seed=0, refit_every=0, max_data=0, **_model_options(batch_size, exact_steps)
    )
    for i in range(n):
        ctrl.observe(S[i], A[i], int(y[i]))
    X, Y = ctrl.training_data()
    model = ctrl.model
    assert isinstance(model, GPClassifier), f"{preset} is not a GP preset"
    first = GPClassifier(model.dim, **{**model.options(), "maxiter": 40}).fitted(X[:-1], Y[:-1])
    wall, cpu = time.perf_counter(), time.process_time()
    profile = cProfile.Profile()
    profile.enable()
    refit = first.fitted(X, Y, seed=1)
    profile.disable()
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    print(f"steady refit on {n} throws: {wall:.3f} s ({cpu:.3f} s CPU), {refit.fit_info}")
    pstats.Stats(profile).sort_stats("tottime").print_stats(8)


def chain_refits(
    refits: int,
    variants: Sequence[tuple[int | None, int | None]],
    n: int = 4096,
    preset: str = "gp",
) -> None:
    """Steady refits one throw at a time at the window's size, with each minibatch size.

    Every chain starts from the same model (a 40-iteration fit on the line log's first ``n``
    throws, as :func:`profile_refit`) in a controller with a window of ``n`` throws; each then
    observes the next throw and refits, ``refits`` times, so the window slides. After every 10
    refits it prints the greedy ESR at 50 contexts (the ``--window`` figure) and how far each
    chain's ``P(success)`` at 2,000 random points of the joint cube is from the first chain's
    (the mean and the largest absolute difference). Each variant is a minibatch size and the
    exact ``q(u)`` steps after it (None: the default); the first is the reference (batch 0:
    every throw).
    """
    from bothrow import Controller
    from bothrow.models import GPClassifier

    S, A, y = _line_log(n + refits)
    chains = []
    for batch, exact in variants:
        ctrl = Controller.preset(
            preset, seed=0, refit_every=0, max_data=n, **_model_options(batch, exact)
        )
        for i in range(n):
            ctrl.observe(S[i], A[i], int(y[i]))
        chains.append(ctrl)
    X, Y = chains[0].training_data()
    model = chains[0].model
    assert isinstance(model, GPClassifier), f"{preset} is not a GP preset"
    options = model.options()
    probe = torch.rand(2000, X.shape[1], generator=torch.Generator().manual_seed(3))
    probe = probe.double()
    for (batch, exact), ctrl in zip(variants, chains, strict=True):
        start = GPClassifier(
            model.dim, **{**options, "maxiter": 40, **_model_options(batch, exact)}
        )
        ctrl.install(start.fitted(X, Y))
    print(f"Chains of steady refits on {n} throws ({preset}; (batch, exact steps) {variants})")
    seconds = [0.0] * len(chains)
    for r in range(1, refits + 1):
        for j, ctrl in enumerate(chains):
            ctrl.observe(S[n + r - 1], A[n + r - 1], int(y[n + r - 1]))
            t = time.process_time()
            ctrl.refit()
            seconds[j] += time.process_time() - t
        if r % 10 and r != refits:
            continue
        ref = chains[0].model.probability(probe).detach()
        for (batch, exact), ctrl, cpu in zip(variants, chains, seconds, strict=True):
            gap = (ctrl.model.probability(probe).detach() - ref).abs()
            label = f"{batch}" if exact is None else f"{batch}+{exact}"
            print(
                f"refits {r:>4} batch {label:>7}: ESR {_greedy_esr(ctrl):.4f}, "
                f"|dP| mean {float(gap.mean()):.4f} max {float(gap.max()):.4f}, "
                f"{cpu / r:.3f} s CPU a refit",
                flush=True,
            )


def esr_with_window(
    max_data: int,
    throws: int,
    seed: int = 0,
    refit_every: int = 25,
    preset: str = "gp",
    batch_size: int | None = None,
    exact_steps: int | None = None,
) -> list[tuple[int, float]]:
    """Greedy ESR of a learning run on the projectile cell, training window ``max_data``.

    The sample-efficiency study's sequential protocol (its contexts, scoring contexts and
    exact ESR) with a synchronous refit every ``refit_every`` throws instead of every throw, so
    a 2,000-throw run on all data stays affordable; the greedy ESR at 200 fixed contexts is
    scored after every 250 throws and at the end. ``max_data=0`` trains on every throw;
    ``batch_size`` is the model's minibatch (None: the preset's default, 0: every throw).
    """
    from bothrow import Controller
    from studies.common import make_cell, true_esr
    from studies.sample_efficiency import eval_contexts

    cell = make_cell("projectile", seed=seed)
    S_eval = eval_contexts(cell, seed, 200)
    ctrl = Controller.preset(
        preset,
        seed=seed,
        refit_every=refit_every,
        max_data=max_data,
        **_model_options(batch_size, exact_steps),
    )
    ctx_rng = np.random.default_rng([seed, 1])
    score_rng = np.random.default_rng([seed, 11])
    curve = []
    for i in range(1, throws + 1):
        s = float(cell.space.context.sample(ctx_rng)[0])
        a = ctrl.act(s)
        ctrl.observe(s, a, cell.throw(s, a))
        if i % 250 == 0 or i == throws:
            esr = true_esr(cell, S_eval, ctrl.best_many(S_eval, rng=score_rng), seed)
            curve.append((i, esr))
            batch = "default" if batch_size is None else str(batch_size)
            if exact_steps is not None:
                batch += f"+{exact_steps}"
            print(
                f"max_data {max_data or 'all':>5} batch_size {batch:>7} seed {seed} "
                f"throws {i:>5} ESR {esr:.4f}",
                flush=True,
            )
    return curve


def hash_actions(presets: Sequence[str], throws: int, batch_size: int | None = None) -> None:
    """A short learning run per preset on the projectile cell; print a hash of its actions.

    The controller's defaults (a refit after every throw) from seed 0, the contexts from seed
    1: two versions of bothrow that print the same hash threw the same actions, bit for bit.
    ``batch_size`` is the GP's minibatch (None: the preset's default).
    """
    import hashlib

    from bothrow import Controller
    from sims.projectile import ProjectileCell

    for preset in presets:
        cell = ProjectileCell(seed=0)
        ctrl = Controller.preset(preset, seed=0, **_model_options(batch_size))
        rng = np.random.default_rng(1)
        actions = []
        for _ in range(throws):
            s = float(cell.space.context.sample(rng)[0])
            a = ctrl.act(s)
            actions.append(np.asarray(a, dtype=np.float64))
            ctrl.observe(s, a, cell.throw(s, a))
        digest = hashlib.sha256(np.stack(actions).tobytes()).hexdigest()[:16]
        batch = "" if batch_size is None else f" (batch_size {batch_size})"
        print(
            f"{preset}{batch}: {throws} throws, {ctrl.refit_count} refits, actions sha256 {digest}",
            flush=True,
        )


def bench_decisions(repeats: int, n: int = 300) -> None:
    """p50/p99 of act and best for every GP preset and for the paper's preset."""
    from bothrow import Controller
    from bothrow.presets import PRESETS
    from bothrow.space import paper_space

    space = paper_space()
    X, y = _data(n, seed=1)
    rng = np.random.default_rng(2)
    contexts = rng.uniform(-0.2, 0.2, repeats)
    rows = []
    for name in PRESETS:
        ctrl = Controller.preset(name, seed=0, space=space, refit_every=0)
        ctrl.install(ctrl.model.fitted(X, y, seed=0))
        it = iter(np.tile(contexts, 2))
        ctrl.act(0.0)  # warm-up (lazy imports, caches)
        act = _timed(partial(_decide, ctrl.act, it), repeats)
        it = iter(np.tile(contexts, 2))
        best = _timed(partial(_decide, ctrl.best, it), repeats)
        rows.append((name, act, best))
    base = np.median(rows[0][2])
    print(f"\nOne decision on a model fitted to {n} throws ({repeats} contexts each)")
    print(
        f"{'preset':>10} {'act p50':>9} {'act p99':>9} {'best p50':>9} {'best p99':>9}  best/paper"
    )
    for name, act, best in rows:
        print(
            f"{name:>10} {1e3 * np.median(act):>7.1f}ms {1e3 * np.percentile(act, 99):>7.1f}ms "
            f"{1e3 * np.median(best):>7.1f}ms {1e3 * np.percentile(best, 99):>7.1f}ms  "
            f"{np.median(best) / base:>6.2f}x"
        )
    print("(paper: MLP, greedy from 20 random L-BFGS-B starts, epsilon-greedy act)")


def main(argv: Sequence[str] | None = None) -> int:
    """Run the benchmark."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--sizes", type=int, nargs="+", default=[50, 300, 1000, 10000])
    parser.add_argument("--repeats", type=int, default=30, help="decisions timed per preset")
    parser.add_argument(
        "--inducing", type=int, nargs="+", default=[128, 256], help="inducing-point caps timed"
    )
    parser.add_argument(
        "--physics-max", type=int, default=10000, help="largest size the physics model is timed at"
    )
    parser.add_argument("--window", action="store_true", help="time refits on a growing log")
    parser.add_argument(
        "--window-sizes",
        type=int,
        nargs="+",
        default=[1000, 3000, 10000, 30000, 100000],
        help="log lengths timed with --window",
    )
    parser.add_argument(
        "--full-max", type=int, default=10000, help="largest log also fitted on every throw"
    )
    parser.add_argument(
        "--esr-window",
        type=int,
        nargs="+",
        default=[],
        help="instead, learn on the projectile cell with each of these training windows "
        "(max_data; 0: all throws) and print the greedy ESR",
    )
    parser.add_argument("--esr-throws", type=int, default=2000, help="throws of --esr-window")
    parser.add_argument("--esr-seeds", type=int, default=1, help="seeds of --esr-window")
    parser.add_argument("--first-seed", type=int, default=0, help="first seed of --esr-window")
    parser.add_argument(
        "--esr-refit-every", type=int, default=25, help="throws between refits of --esr-window"
    )
    parser.add_argument(
        "--profile-refit", type=int, default=0, help="instead, profile a steady refit on N throws"
    )
    parser.add_argument(
        "--batch-size",
        type=int,
        nargs="+",
        default=None,
        help="the GP's minibatch sizes (batch_size; 0: every throw) for --window, "
        "--profile-refit, --esr-window and --hash-actions, each in turn (the preset's default "
        "if not given)",
    )
    parser.add_argument(
        "--exact-steps",
        type=int,
        nargs="+",
        default=None,
        help="natural-gradient steps of q(u) on every throw after a minibatch refit "
        "(exact_steps), each in turn beside each nonzero --batch-size (the default if not given)",
    )
    parser.add_argument(
        "--chain",
        type=int,
        default=0,
        help="instead, N steady refits one throw at a time at 4096 throws for each --batch-size",
    )
    parser.add_argument(
        "--hash-actions",
        nargs="+",
        default=[],
        metavar="PRESET",
        help="instead, hash the actions of a short learning run of each preset",
    )
    parser.add_argument("--hash-throws", type=int, default=30, help="throws of --hash-actions")
    parser.add_argument("--preset", default="gp", help="the preset of --window and --esr-window")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    batches: list[int | None] = [None] if args.batch_size is None else list(args.batch_size)
    variants = _variants(batches, args.exact_steps)
    if args.hash_actions:
        for batch in batches:
            hash_actions(args.hash_actions, args.hash_throws, batch)
        return 0
    if args.chain:
        chain_refits(
            args.chain,
            _variants([0, 1024], args.exact_steps) if args.batch_size is None else variants,
        )
        return 0
    if args.profile_refit:
        for batch, exact in variants:
            profile_refit(args.profile_refit, batch_size=batch, exact_steps=exact)
        return 0
    if args.esr_window:
        for seed in range(args.first_seed, args.first_seed + args.esr_seeds):
            for max_data in args.esr_window:
                for batch, exact in variants:
                    esr_with_window(
                        max_data,
                        args.esr_throws,
                        seed,
                        args.esr_refit_every,
                        args.preset,
                        batch_size=batch,
                        exact_steps=exact,
                    )
        return 0
    if args.window:
        for batch, exact in variants:
            bench_window(args.window_sizes, args.full_max, args.preset, batch, exact)
        return 0
    for m in args.inducing:
        bench_fits(args.sizes, m)
        print()
    bench_physics_fits([n for n in args.sizes if n <= args.physics_max])
    print()
    bench_decisions(args.repeats)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
