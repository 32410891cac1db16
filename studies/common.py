"""What every study shares: output folders that record their command, and parallel execution.

Runs (method x seed x simulator) are independent pure functions of their arguments, so they go
through a :mod:`concurrent.futures` executor: local processes by default, a Dask cluster when a
scheduler address is given. Results never depend on where a run executed: every run seeds its
own generators from its arguments.
"""

from __future__ import annotations

import json
import os
import shlex
import sys
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import Executor, ProcessPoolExecutor, as_completed
from dataclasses import asdict, fields, is_dataclass
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

T = TypeVar("T")

__all__ = [
    "add_dataclass_arguments",
    "bootstrap_ci",
    "ceiling",
    "ceiling_table",
    "fill_ceilings",
    "first_reach",
    "reach_of_ceiling",
    "make_cell",
    "make_executor",
    "mean_ceiling",
    "output_dir",
    "parse_preset",
    "run_all",
    "save_ceilings",
    "seed_ceilings",
    "true_esr",
    "write_json",
]


def output_dir(root: str | os.PathLike[str], study: str, variant: str = "") -> Path:
    """Create ``root/study[-variant]`` and record the exact command that fills it."""
    path = Path(root) / (f"{study}-{variant}" if variant else study)
    path.mkdir(parents=True, exist_ok=True)
    (path / "command.txt").write_text(command_line() + "\n")
    return path


def command_line() -> str:
    """The command this process was started with, as a shell would take it."""
    return " ".join(shlex.quote(a) for a in [Path(sys.argv[0]).name, *sys.argv[1:]])


def write_json(path: str | os.PathLike[str], data: Any) -> None:
    """Write ``data`` (dataclasses and numpy values allowed) as indented JSON."""

    def default(o: Any) -> Any:
        if is_dataclass(o) and not isinstance(o, type):
            return asdict(o)
        if isinstance(o, np.ndarray):
            return o.tolist()
        if isinstance(o, np.generic):
            return o.item()
        if isinstance(o, Path):
            return str(o)
        raise TypeError(f"cannot serialise {type(o).__name__}")

    Path(path).write_text(json.dumps(data, indent=2, default=default) + "\n")


def make_executor(workers: int | None = None, scheduler: str | None = None) -> Executor:
    """A process pool of ``workers`` (default: all cores), or a Dask client's executor.

    Args:
        workers: Local worker processes.
        scheduler: Address of a Dask scheduler (``tcp://host:8786``), or a
            ``distributed.LocalCluster`` object's address; needs the ``cluster`` extra.
    """
    if scheduler:
        try:
            from distributed import Client
        except ImportError as exc:  # pragma: no cover - depends on the environment
            raise SystemExit(
                "--scheduler needs the cluster extra: pip install 'bothrow[cluster]'"
            ) from exc
        client = Client(scheduler)
        return client.get_executor()
    return ProcessPoolExecutor(max_workers=workers or os.cpu_count() or 1)


def run_all(
    fn: Callable[..., T],
    tasks: Sequence[dict[str, Any]],
    workers: int | None = None,
    scheduler: str | None = None,
    progress: bool = True,
) -> list[T]:
    """Run ``fn(**task)`` for every task in parallel; results come back in task order.

    ``workers=1`` without a scheduler runs in this process (handy for debugging and tests).
    ``progress`` draws a progress bar on standard error when it is a terminal.
    """
    from bothrow.progress import ProgressBar, wants_bar

    bar = ProgressBar(len(tasks), "runs", unit="runs", enabled=wants_bar(quiet=not progress))
    if workers == 1 and not scheduler:
        out = []
        with bar:
            for task in tasks:
                out.append(fn(**task))
                bar.advance()
        return out
    results: list[Any] = [None] * len(tasks)
    with make_executor(workers, scheduler) as pool, bar:
        futures = {pool.submit(fn, **task): i for i, task in enumerate(tasks)}
        for fut in as_completed(futures):
            results[futures[fut]] = fut.result()
            bar.advance()
    return results


def bootstrap_ci(
    values: np.ndarray, stat: Callable[[np.ndarray], float], n_boot: int = 2000, seed: int = 0
) -> tuple[float, float]:
    """A 95% percentile-bootstrap interval of ``stat`` over the first axis of ``values``."""
    rng = np.random.default_rng(seed)
    n = values.shape[0]
    draws = [stat(values[rng.integers(0, n, n)]) for _ in range(n_boot)]
    finite = np.asarray([d for d in draws if np.isfinite(d)], dtype=float)
    if finite.size < 0.5 * n_boot:
        return float("nan"), float("nan")
    return float(np.percentile(finite, 2.5)), float(np.percentile(finite, 97.5))


def first_reach(n_train: np.ndarray, curve: np.ndarray, level: float) -> float:
    """First number of training throws at which ``curve`` reaches ``level`` (nan if never)."""
    hit = np.flatnonzero(curve >= level)
    return float(n_train[hit[0]]) if hit.size else float("nan")


def reach_of_ceiling(
    n_train: np.ndarray, curves: np.ndarray, ceiling: float, level: float = 0.9
) -> tuple[float, tuple[float, float]]:
    """Throws until the mean of ``curves`` (seeds x points) first reaches ``level * ceiling``.

    With its 95% bootstrap interval over seeds; nan (and a nan interval) for a nan ceiling.
    """
    target = level * ceiling

    def reach(c: np.ndarray) -> float:
        return first_reach(n_train, c.mean(axis=0), target)

    return reach(curves), bootstrap_ci(curves, reach)


def add_dataclass_arguments(parser: Any, config_type: type, skip: Iterable[str] = ()) -> None:
    """Add one ``--field`` option per dataclass field, its docstring line as help (cleanrl style).

    The help text is the field's ``name: text`` line in the ``Args:`` section of the class
    docstring.
    """
    docs: dict[str, str] = {}
    for line in (config_type.__doc__ or "").splitlines():
        line = line.strip()
        if ":" in line:
            key, _, text = line.partition(":")
            docs[key.strip()] = text.strip()
    for f in fields(config_type):
        if f.name in skip:
            continue
        default = f.default
        flag = "--" + f.name.replace("_", "-")
        text = docs.get(f.name, "")
        if isinstance(default, (tuple, list)):
            shown = " ".join(str(v) for v in default)
        else:
            shown = str(default) if default not in (None, "") else "none"
        help_text = text if "default" in text else f"{text} (default: {shown})"
        if isinstance(default, bool):
            help_text = text
            if default:
                flag = "--no-" + f.name.replace("_", "-")
                help_text = f"{text} (on unless --no-{f.name.replace('_', '-')} is given)"
            parser.add_argument(
                flag,
                action="store_false" if default else "store_true",
                dest=f.name,
                help=help_text,
            )
        elif isinstance(default, (tuple, list)):
            kind = type(default[0]) if default else str
            parser.add_argument(
                flag, type=kind, nargs="+", default=list(default), dest=f.name, help=help_text
            )
        else:
            kind = type(default) if default is not None else str
            parser.add_argument(flag, type=kind, default=default, dest=f.name, help=help_text)


def parse_preset(spec: str) -> tuple[str, dict[str, Any]]:
    """Split a preset spec ``NAME[:KEY=VALUE,...]`` into the name and its options.

    :func:`bothrow.presets.parse_spec`, with a malformed spec ending the study with its message:
    ``gp-ucb:kappa=2,kernel=rbf`` gives ``("gp-ucb", {"kappa": 2, "kernel": "rbf"})``, what
    :meth:`bothrow.Controller.preset` takes as keyword arguments.

    Raises:
        SystemExit: For an option that is not ``KEY=VALUE``.
    """
    from bothrow.errors import InvalidInput
    from bothrow.presets import parse_spec

    try:
        return parse_spec(spec)
    except InvalidInput as exc:
        raise SystemExit(str(exc)) from None


def make_cell(name: str, seed: int) -> Any:
    """A simulator by its registered name (``projectile``, ``rim``, ...)."""
    from bothrow.cell.registry import open_cell

    return open_cell(f"sim:{name}", seed=seed)


def true_esr(cell: Any, S: np.ndarray, A: np.ndarray, seed: int, repeats: int = 16) -> float:
    """Mean true success probability of actions ``A`` at contexts ``S``.

    Exact on the projectile simulator; on a simulator that can only estimate it (the rim
    world), ``repeats`` throws per action with common random numbers drawn from ``seed``.
    """
    if getattr(cell, "name", "") == "projectile":
        return float(np.mean(cell.success_probability(S, A)))
    return float(np.mean(cell.success_probability(S, A, repeats=repeats, seed=seed)))


def ceiling(cell: Any, S: np.ndarray, seed: int, repeats: int) -> np.ndarray:
    """Best true success probability at each context ``S`` that a dense search finds.

    The world's *ceiling*: the best any policy can score there, as far as the search finds, so
    a study reads its ESR against it. Projectile worlds: the exact probability on a
    21 x 25 x 21 action grid, then the best action refined by a 5 x 5 x 5 grid around it. Rim
    world: the 16 best actions of that search under the projectile model of the same geometry
    and the 4 best of its refinement, each rolled out ``repeats`` times with common random
    numbers drawn from ``seed`` (an estimate, like the rim ESR), and the best kept.

    Two shortcuts leave every figure as the full search gives it, bit for bit: an exact
    probability of 1 on every other grid point ends a projectile context's search (nothing
    scores more), and a rim candidate that succeeds in every rollout ends its context's.

    Args:
        cell: A projectile cell (``name == "projectile"``) or a rim cell.
        S: Contexts, shape ``n``.
        seed: Seed of the rim world's common random numbers.
        repeats: Rim world: rollouts per candidate action.

    Returns:
        Shape ``n``: the best success probability found at each context, in ``[0, 1]``.
    """
    from sims.projectile import ProjectileCell, ProjectileConfig

    space = cell.space
    lo, hi = space.action.lower_array, space.action.upper_array
    shape = (21, 25, 21)
    axes = [np.linspace(lo[i], hi[i], n) for i, n in enumerate(shape)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    coarse = grid.reshape(*shape, 3)[::2, ::2, ::2].reshape(-1, 3)
    step = (hi - lo) / (np.array(shape) - 1)
    local = np.stack(np.meshgrid(*[np.linspace(-1, 1, 5)] * 3, indexing="ij"), -1).reshape(-1, 3)
    exact = getattr(cell, "name", "") == "projectile"
    proxy = cell
    if not exact:
        c = cell.config
        proxy = ProjectileCell(
            config=ProjectileConfig(
                move=c.move,
                bucket_near=c.bucket_near,
                bucket_far=c.bucket_far,
                rim_height=c.rim_height,
            ),
            space=space,
        )

    def prob(s: float, A: np.ndarray, **kw: Any) -> np.ndarray:
        return np.asarray(proxy.success_probability(np.full(len(A), s), A, **kw))

    best = np.zeros(len(S))
    for i, s in enumerate(S):
        if exact and prob(s, coarse, nodes=33).max() == 1.0:
            best[i] = 1.0
            continue
        p = prob(s, grid, nodes=33)
        top = grid[np.argsort(-p)[:16]]
        fine = np.clip(top[0] + local * step, lo, hi)
        if exact:
            best[i] = max(p.max(), prob(s, fine).max())
            continue
        cand = np.vstack([top, fine[np.argsort(-prob(s, fine))[:4]]])
        for a in cand:
            q = float(cell.success_probability(s, a, repeats=repeats, seed=seed)[0])
            best[i] = max(best[i], q)
            if q == 1.0:
                break
    return best


def fill_ceilings(
    runs: list[dict[str, Any]],
    fn: Callable[..., float],
    task_of: Callable[[dict[str, Any]], dict[str, Any]],
    workers: int | None = None,
    scheduler: str | None = None,
) -> None:
    """Give every run that has no ``ceiling`` (a run saved before ceilings were) its ceiling.

    ``fn(**task_of(run))`` computes it, once per distinct task (runs of one world and seed share
    it), in parallel like the runs.
    """
    missing = [r for r in runs if r.get("ceiling") is None]
    tasks: list[dict[str, Any]] = []
    for r in missing:
        if task_of(r) not in tasks:
            tasks.append(task_of(r))
    if not tasks:
        return
    print(f"computing the ceiling of {len(tasks)} world(s) for runs saved without one")
    values = run_all(fn, tasks, workers=workers, scheduler=scheduler)
    for r in missing:
        r["ceiling"] = values[tasks.index(task_of(r))]


def mean_ceiling(runs: list[dict[str, Any]]) -> float:
    """The mean of the runs' ceilings; nan where a run has none (saved before ceilings were)."""
    values = [r.get("ceiling") for r in runs]
    if any(v is None for v in values):
        return float("nan")
    return float(np.mean(np.asarray(values, dtype=np.float64)))


def seed_ceilings(
    fn: Callable[..., float],
    tasks: dict[int, dict[str, Any]],
    cell: str,
    folder: Path,
    contexts: str,
    rollouts: int,
    workers: int | None = None,
    scheduler: str | None = None,
) -> tuple[dict[int, float], str]:
    """Each seed's ceiling on simulator ``cell``, ``fn(**tasks[seed])``, in parallel like runs.

    Saved to ``folder`` (:func:`save_ceilings`; ``contexts`` says where they were scored, and
    ``rollouts`` per action is added for a simulator other than the projectile one).

    Returns:
        The ceilings (seed -> ceiling) and their Markdown table.
    """
    print(f"ceilings of {len(tasks)} seeds on the {cell} simulator")
    values = run_all(fn, list(tasks.values()), workers=workers, scheduler=scheduler)
    ceilings = dict(zip(tasks, values, strict=True))
    if cell != "projectile":
        contexts += f", {rollouts} rollouts per action"
    return ceilings, save_ceilings(folder, {cell: list(ceilings.items())}, contexts)


def save_ceilings(folder: Path, ceilings: dict[str, list[tuple[int, float]]], contexts: str) -> str:
    """Write ``ceilings.json`` (world -> [[seed, ceiling], ...]) and ``ceilings.md`` to ``folder``.

    Returns the Markdown table (:func:`ceiling_table`).
    """
    write_json(folder / "ceilings.json", ceilings)
    text = ceiling_table(ceilings, contexts)
    (folder / "ceilings.md").write_text(text)
    return text


def ceiling_table(ceilings: dict[str, list[tuple[int, float]]], contexts: str) -> str:
    """Markdown table of each world's mean ceiling over seeds, from ``(seed, ceiling)`` pairs."""
    rows = [
        f"| world | seeds | ceiling (mean over seeds; {contexts}) | lowest seed |",
        "|---|---|---|---|",
    ]
    for world, pairs in ceilings.items():
        seeds = [s for s, _ in pairs]
        values = np.asarray([c for _, c in pairs])
        low = int(np.argmin(values))
        span = f"{min(seeds)}-{max(seeds)}" if len(seeds) > 1 else str(seeds[0])
        rows.append(
            f"| {world} | {span} | {values.mean():.4f} | {values[low]:.4f} (seed {seeds[low]}) |"
        )
    return "\n".join(rows) + "\n"
