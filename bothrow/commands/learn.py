"""``bothrow learn``: run the online learning loop on a cell, logging every throw.

Examples::

    bothrow learn --cell sim:rim --preset gp-ucb --store throws.db --throws 500
    bothrow learn --store throws.db --resume          # continue the latest run after a crash
    bothrow learn --cell emulator:127.0.0.1:5000 --camera tcp://127.0.0.1:5001 --store line.db

The loop tests every throw's outcome against the model's prediction for a change of the cell
(``--adapt``, see :mod:`bothrow.drift`); a detection is logged in the store and shown in the
progress line, and by default the model then learns how the changed cell differs from the old.

``--throws N`` is the length of the *run*: a resumed run continues until it holds ``N`` throws.
A resumed run keeps its configuration (cell, preset, seed, schedule) and its sequence numbers,
and its controller is re-trained from the stored throws before the first decision.

Refits run in the background; a decision never uses a model more than ``--max-staleness`` known
outcomes behind the log (the loop waits for the refit in flight at the bound, and counts it), and
a decision made while the model is behind folds the outcomes it lacks into it first
(``--no-catch-up`` turns that off). The progress line shows the backlog and the waits, and a
second line splits the time per throw into decision, robot, detection, commit, refit and table
build.
"""

from __future__ import annotations

import argparse
import logging
import sys
import time
from typing import Any

__all__ = ["DEFAULT_PRESET", "default_preset", "register", "remove_new_store", "status"]

log = logging.getLogger(__name__)

#: The preset ``learn`` uses when none is given, if it is registered (else ``"paper"``).
DEFAULT_PRESET = "gp-ucb"


def default_preset() -> str:
    """:data:`DEFAULT_PRESET` when it is registered, else ``"paper"``."""
    from bothrow.presets import PRESETS

    return DEFAULT_PRESET if DEFAULT_PRESET in PRESETS else "paper"


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``learn`` subcommand."""
    from bothrow._defaults import MAX_STALENESS, STALENESS_FRACTION
    from bothrow.commands._common import add_preset_argument

    p = sub.add_parser(
        "learn",
        help="learn online on a cell, logging every throw",
        description="Run the online learning loop on a cell, logging every throw; "
        "--resume continues the store's latest run after a stop.",
    )
    p.add_argument(
        "--cell",
        default=None,
        help="sim:projectile (default), sim:rim, emulator:HOST:PORT, abb:HOST:PORT, ...",
    )
    p.add_argument(
        "--camera", default=None, help="camera source for a real or emulated cell (default none)"
    )
    p.add_argument(
        "--conveyor", default=None, help="conveyor feed spec for a real cell (default none)"
    )
    p.add_argument(
        "--detector", default=None, help="camera calibration file for a real cell (default none)"
    )
    add_preset_argument(p, f"{DEFAULT_PRESET}; a resumed run keeps its own")
    p.add_argument(
        "--space",
        default=None,
        help="a simulator's action box: paper (default) or wide (see bothrow.space.SPACES)",
    )
    p.add_argument("--store", default="throws.db", help="throw log (SQLite file)")
    p.add_argument("--throws", type=int, default=None, help="length of the run (default: forever)")
    p.add_argument("--resume", action="store_true", help="continue the store's latest run")
    p.add_argument("--seed", type=int, default=0, help="seed of the cell and the controller")
    p.add_argument("--refit-every", type=int, default=1, help="refit after K known outcomes")
    p.add_argument(
        "--refit",
        choices=("background", "sync"),
        default="background",
        help="refit in the background (default) or wait for each refit (deterministic)",
    )
    p.add_argument(
        "--max-staleness",
        type=_staleness,
        default=argparse.SUPPRESS,
        metavar="K",
        help=(
            "a decision uses a model at most K known outcomes behind the log; at the bound the "
            f"loop waits for the refit in flight (default {MAX_STALENESS}; 'none': never wait)"
        ),
    )
    p.add_argument(
        "--staleness-fraction",
        type=_fraction,
        default=argparse.SUPPRESS,
        metavar="F",
        help=(
            "and a model fitted on n outcomes lags at most max(1, F*n) of them (e.g. 1/32; "
            f"default {STALENESS_FRACTION or 'none'}: the absolute bound alone)"
        ),
    )
    p.add_argument(
        "--adapt",
        choices=("transfer", "window", "none", "off"),
        default="transfer",
        help=(
            "after a detected change of the cell: learn the difference from the old model "
            "(transfer, default), learn afresh from the change (window), only log it (none); "
            "off: do not test for changes"
        ),
    )
    p.add_argument("--no-table", action="store_true", help="never tabulate decisions")
    p.add_argument(
        "--no-catch-up",
        action="store_true",
        help=(
            "decide with the model as fitted while a refit runs (default: with background "
            "refits, fold the outcomes it lacks into it first)"
        ),
    )
    p.add_argument(
        "--table-size", type=_table_size, default=101, help="contexts in a decision table (>= 3)"
    )
    p.add_argument(
        "--pace", type=float, default=0.0, help="seconds between objects (0: as fast as possible)"
    )
    p.add_argument(
        "--warm-start",
        type=int,
        default=None,
        metavar="RUN",
        help="first learn from stored RUN (default none)",
    )
    p.add_argument(
        "--print-throws",
        action="store_true",
        help="print 'throw RUN SEQ OUTCOME' on stdout once each throw is committed",
    )
    p.add_argument(
        "--quiet",
        action="store_true",
        help="no progress display (a progress bar on a terminal, else a status line every 2 s)",
    )
    p.add_argument(
        "--dashboard",
        default=None,
        metavar="[HOST:]PORT",
        help="serve a live read-only web page of the run (loopback: e.g. 8050; see "
        "'bothrow dashboard'; default: none)",
    )
    p.add_argument(
        "--dashboard-allow-remote",
        action="store_true",
        help="let --dashboard bind a non-loopback address (clients then need a token)",
    )
    p.add_argument(
        "--evidence",
        default=None,
        metavar="DIR",
        help="save each throw's camera evidence image in DIR (real or emulated cell; default "
        "with --dashboard: STORE-evidence/ beside the store)",
    )
    p.set_defaults(func=_run, torch=True)


def _default_staleness() -> int:
    from bothrow._defaults import MAX_STALENESS

    return MAX_STALENESS


def _default_fraction() -> float | None:
    from bothrow._defaults import STALENESS_FRACTION

    return STALENESS_FRACTION


def _fraction(text: str) -> float | None:
    if text.strip().lower() == "none":
        return None
    try:
        num, _, den = text.partition("/")
        f = float(num) / float(den) if den else float(num)
    except (ValueError, ZeroDivisionError):
        raise argparse.ArgumentTypeError(
            f"--staleness-fraction {text!r} is not a number in (0, 1] (e.g. 0.05 or 1/32) or 'none'"
        ) from None
    if not 0.0 < f <= 1.0:
        raise argparse.ArgumentTypeError(
            f"--staleness-fraction {text!r} must be in (0, 1] (or 'none')"
        )
    return f


def _staleness(text: str) -> int | None:
    if text.strip().lower() == "none":
        return None
    try:
        k = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"--max-staleness {text!r} is not an integer >= 0 or 'none'"
        ) from None
    if k < 0:
        raise argparse.ArgumentTypeError(f"--max-staleness {text!r} must be >= 0 (or 'none')")
    return k


def _table_size(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--table-size {text!r} is not an integer") from None
    if n < 3:
        raise argparse.ArgumentTypeError(f"--table-size {text!r} must be >= 3")
    return n


def _derived_seed(*parts: int) -> int:
    import numpy as np

    return int(np.random.SeedSequence([int(p) & 0xFFFFFFFF for p in parts]).generate_state(1)[0])


def open_cell(spec: str, seed: int, **parts: Any) -> Any:
    """Open a cell from its spec; ``camera``, ``conveyor``, ``detector`` go on when given."""
    from bothrow.cell.registry import open_cell as _open

    options = {k: v for k, v in parts.items() if v is not None}
    return _open(spec, seed=seed, **options)


def _config(args: argparse.Namespace, preset: str) -> dict[str, Any]:
    return {
        "cell": args.cell or "sim:projectile",
        "camera": args.camera,
        "conveyor": args.conveyor,
        "detector": args.detector,
        "preset": preset,
        "space": args.space,
        "seed": args.seed,
        "throws": args.throws,
        "refit_every": args.refit_every,
        "refit": args.refit,
        "table": not args.no_table,
        "catch_up": not args.no_catch_up,
        "table_size": args.table_size,
        "max_staleness": getattr(args, "max_staleness", _default_staleness()),
        "staleness_fraction": getattr(args, "staleness_fraction", _default_fraction()),
        "adapt": args.adapt,
        "pace": args.pace,
        "warm_start": args.warm_start,
        "evidence": _evidence_dir(args),
    }


def status(stats: Any) -> str:
    """The short status right of a progress bar: success rate, misses, refits, backlog."""
    import math

    rate = stats.running_success_rate
    bound = "" if stats.lag_bound is None else f"/{stats.lag_bound}"
    return (
        f"success {'-' if math.isnan(rate) else f'{100 * rate:.0f}%'} (last {stats.window}), "
        f"misses {stats.misses}, refits {stats.refits}, backlog {stats.backlog}{bound}"
    )


def _evidence_dir(args: argparse.Namespace) -> str | None:
    """Where a real or emulated cell saves its evidence images (absolute; None: nowhere)."""
    from pathlib import Path

    cell = args.cell or "sim:projectile"
    if cell.startswith("sim:"):
        if args.evidence is not None:
            from bothrow.errors import InvalidInput

            raise InvalidInput(
                f"--evidence {args.evidence!r}: cell {cell!r} has no camera (a real or "
                "emulated cell saves evidence images)"
            )
        return None
    if args.evidence is not None:
        return str(Path(args.evidence).resolve())
    if args.dashboard is not None:
        store = Path(args.store).resolve()
        return str(store.with_name(store.name + "-evidence"))
    return None


class _Progress:
    """Called after each committed throw: ``--print-throws``, then the bar or a status line."""

    def __init__(self, total: int | None, print_throws: bool, quiet: bool) -> None:
        from bothrow.progress import ProgressBar, wants_bar

        self.total = total
        self.print_throws = print_throws
        self.bar = ProgressBar(total, "learning", unit="throws", enabled=wants_bar(quiet))
        self.lines = not quiet and not self.bar.enabled
        self._last = 0.0

    def __call__(self, stats: Any, rec: Any) -> None:
        if self.print_throws:
            print(f"throw {rec.run_id} {rec.seq} {rec.result.name}", flush=True)
        if self.bar.enabled:
            self.bar.update(stats.last_seq, description=f"run {stats.run_id}", status=status(stats))
            return
        now = time.monotonic()
        if self.lines and (now - self._last >= 2.0 or stats.last_seq == self.total):
            self._last = now
            print(stats.line(self.total), file=sys.stderr, flush=True)
            print(stats.split_line(), file=sys.stderr, flush=True)


def remove_new_store(path: str) -> None:
    """Remove a throw log this command created and left without a run (it failed first)."""
    from pathlib import Path

    for suffix in ("", "-wal", "-shm"):
        Path(path + suffix).unlink(missing_ok=True)


def _run(args: argparse.Namespace) -> int:
    import threading
    from pathlib import Path

    from bothrow.commands._common import existing_store
    from bothrow.controller import Controller
    from bothrow.errors import InvalidInput, StoreError
    from bothrow.loop import Paced, interrupt_after_throw, resume_adaptation, run
    from bothrow.space import named_space, paper_space
    from bothrow.store import Store

    if args.throws is not None and args.throws < 0:
        raise InvalidInput(f"--throws {args.throws} must be >= 0")
    if args.dashboard is not None:
        from bothrow.dashboard.process import check_bind

        check_bind(args.dashboard, args.dashboard_allow_remote)
    if args.space is not None:
        named_space(args.space)  # an unknown name is a usage error before anything opens
    if args.resume:
        store = existing_store(args.store)
        try:
            info = store.run(None)
        except StoreError as exc:
            store.close()
            raise StoreError(f"nothing to resume: {exc}") from exc
        try:
            # Leased before the cell opens, so a second learner on the run never throws; read
            # again under the lease, as the previous holder may have committed since.
            store.lease_run(info.id)
            info = store.run(info.id)
        except BaseException:
            store.close()
            raise
        config = dict(info.config)
        if "preset" not in config or "cell" not in config:
            store.close()
            raise StoreError(f"run {info.id} was not started by 'bothrow learn': cannot resume")
        if args.throws is not None:
            config["throws"] = args.throws
        if hasattr(args, "max_staleness"):
            config["max_staleness"] = args.max_staleness
        if hasattr(args, "staleness_fraction"):
            config["staleness_fraction"] = args.staleness_fraction
        run_id: int | None = info.id
        first = info.last_seq + 1
    else:
        config = _config(args, args.preset or default_preset())
        run_id, first, store = None, 1, None
    total = config.get("throws")
    seed = int(config.get("seed") or 0)
    if total is not None and first - 1 >= int(total):
        if run_id is None:
            print("--throws 0 asks for no throws: nothing to do", file=sys.stderr)
        else:
            print(f"run {run_id} already holds {total} throws: nothing to do", file=sys.stderr)
        if store is not None:
            store.close()
        return 0
    try:
        cell = open_cell(
            config["cell"],
            _derived_seed(seed, run_id or 0, first, 2),
            camera=config.get("camera"),
            conveyor=config.get("conveyor"),
            detector=config.get("detector"),
            evidence_dir=config.get("evidence"),
            space=named_space(config["space"]) if config.get("space") else None,
        )
    except BaseException:
        if store is not None:
            store.close()
        raise
    created = False
    dashboard = None
    try:
        cell_space = getattr(cell, "space", None) or paper_space()
        if store is not None and store.space is not None:
            if store.space.describe() != cell_space.describe():
                raise StoreError(
                    f"cell {config['cell']!r} works in another space than run {run_id}: "
                    f"{cell_space.describe()} != {store.space.describe()}"
                )
        # Built before a new throw log is created: a bad preset option leaves no file behind.
        ctrl = Controller.preset(
            config["preset"],
            seed=_derived_seed(seed, run_id or 0, first, 1),
            space=cell_space,
            refit_every=int(config.get("refit_every", 1)),
        )
        if store is None:
            created = not Path(args.store).exists()
            store = Store(args.store, space=cell_space)
        warm = config.get("warm_start")
        if warm is not None:
            store.warm_start(ctrl, int(warm), refit=False)
        offset = ctrl.n_observations
        fed = store.warm_start(ctrl, run_id, refit=False) if run_id is not None else 0
        if run_id is not None:
            resume_adaptation(ctrl, store, run_id, offset)
            advance = getattr(cell, "advance", None)
            if callable(advance):  # a drifting simulator goes on from the run's throw count
                advance(first - 1)
        if ctrl.n_observations:
            ctrl.refit()
        if run_id is not None:
            print(
                f"resumed run {run_id} at seq {first}: re-trained on {ctrl.n_observations} "
                f"known throws ({fed} stored, {ctrl.n_unknown} unknown)",
                file=sys.stderr,
                flush=True,
            )
        else:
            run_id = store.start_run(config, ctrl.space)
            created = False
            store.lease_run(run_id)
            print(
                f"run {run_id}: {config['preset']} on {config['cell']}, store {args.store}",
                file=sys.stderr,
                flush=True,
            )
        remaining = None if total is None else int(total) - (first - 1)
        adapt = str(config.get("adapt", "transfer"))
        if config.get("pace"):
            cell = Paced(cell, float(config["pace"]))
        if args.dashboard is not None:
            from bothrow.dashboard.process import DashboardProcess

            dashboard = DashboardProcess(
                args.store, run_id, args.dashboard, args.dashboard_allow_remote
            )
        stop = threading.Event()
        progress = _Progress(total, args.print_throws, args.quiet)
        with interrupt_after_throw(stop), progress.bar:
            stats = run(
                cell,
                ctrl,
                store,
                remaining,
                run_id=run_id,
                background=config.get("refit", "background") == "background",
                table=bool(config.get("table", True)),
                table_size=int(config.get("table_size", 101)),
                seed=_derived_seed(seed, run_id, first, 3),
                max_staleness=config.get("max_staleness", _default_staleness()),
                staleness_fraction=config.get("staleness_fraction", _default_fraction()),
                adapt=None if adapt == "off" else adapt,
                catch_up=None if config.get("catch_up", True) else False,
                stop=stop,
                progress=progress,
            )
        print(stats.line(total) + f" [{stats.stopped}]", file=sys.stderr, flush=True)
        print(stats.split_line(), file=sys.stderr, flush=True)
        return 130 if stats.stopped == "interrupted" else 0
    finally:
        if dashboard is not None:
            dashboard.close()
        close = getattr(cell, "close", None)
        if callable(close):
            close()
        if store is not None:
            store.close()
            if created:
                remove_new_store(args.store)
