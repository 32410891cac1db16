"""Progress bars for long work on the command line (rich), silent where nobody watches.

A :class:`ProgressBar` draws on standard error when it is a terminal and the caller did not ask
for quiet; otherwise it draws nothing and does not even import rich, so a command piped into a
file, a service's journal or a test sees only its own output lines.

The bar never redraws from a thread of its own: it redraws in the caller's thread, inside
:meth:`ProgressBar.advance` and :meth:`ProgressBar.update`, at most :attr:`ProgressBar.fps`
times a second. The learning loop calls it after a throw is committed and before it asks for
the next object, so drawing takes no time from a decision and competes with no decision for
the interpreter lock.

Example:
    >>> with ProgressBar(3, "fitting", enabled=False) as bar:
    ...     for _ in range(3):
    ...         bar.advance(status="ok")
    >>> bar.completed
    3
"""

from __future__ import annotations

import sys
import time
from types import TracebackType
from typing import IO, Any

__all__ = ["ProgressBar", "wants_bar"]


def wants_bar(quiet: bool = False, stream: IO[str] | None = None) -> bool:
    """Whether a bar should be drawn: not ``quiet`` and ``stream`` (stderr) is a terminal."""
    if quiet:
        return False
    stream = sys.stderr if stream is None else stream
    isatty = getattr(stream, "isatty", None)
    return bool(callable(isatty) and isatty())


class ProgressBar:
    """A progress bar with a status text, drawn on a terminal only.

    Args:
        total: Steps of the work (None: unknown; the bar then counts without a percentage).
        description: What is being done, shown left of the bar.
        enabled: Draw it (default: :func:`wants_bar` on ``stream``).
        unit: What a step is, shown after the count ("throws", "contexts", "runs").
        stream: Where to draw (default standard error).
        fps: Most redraws per second.
    """

    def __init__(
        self,
        total: int | None,
        description: str,
        *,
        enabled: bool | None = None,
        unit: str = "",
        stream: IO[str] | None = None,
        fps: float = 4.0,
    ) -> None:
        self.total = total
        self.description = description
        self.unit = unit
        self.stream = sys.stderr if stream is None else stream
        self.enabled = wants_bar(stream=self.stream) if enabled is None else bool(enabled)
        self.fps = float(fps)
        self.completed = 0
        self.status = ""
        self._progress: Any = None
        self._task: Any = None
        self._drawn = 0.0

    def __enter__(self) -> ProgressBar:
        if self.enabled:
            from rich.console import Console
            from rich.progress import (
                BarColumn,
                MofNCompleteColumn,
                Progress,
                TextColumn,
                TimeElapsedColumn,
                TimeRemainingColumn,
            )

            console = Console(file=self.stream)
            self._progress = Progress(
                TextColumn("{task.description}"),
                BarColumn(bar_width=30),
                MofNCompleteColumn(),
                TextColumn(self.unit),
                TimeElapsedColumn(),
                TextColumn("eta"),
                TimeRemainingColumn(),
                TextColumn("{task.fields[status]}"),
                console=console,
                auto_refresh=False,
                transient=False,
                # Lines printed meanwhile go above the bar; standard output only when it is the
                # same terminal (``learn --print-throws`` into a pipe must stay on stdout).
                redirect_stdout=wants_bar(stream=sys.stdout),
            )
            self._progress.start()
            self._task = self._progress.add_task(self.description, total=self.total, status="")
            self._draw(force=True)
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if self._progress is not None:
            self._draw(force=True)
            self._progress.stop()
            self._progress = None

    def advance(self, steps: int = 1, status: str | None = None) -> None:
        """Count ``steps`` more done; ``status`` replaces the text right of the bar."""
        self.update(completed=self.completed + steps, status=status)

    def update(
        self,
        completed: int | None = None,
        *,
        total: int | None = None,
        description: str | None = None,
        status: str | None = None,
    ) -> None:
        """Set the count, the total, the description or the status, and redraw if due."""
        if completed is not None:
            self.completed = int(completed)
        if total is not None:
            self.total = int(total)
        if description is not None:
            self.description = description
        if status is not None:
            self.status = status
        self._draw()

    def print(self, text: str) -> None:
        """Print a line above the bar (or plainly on the stream when no bar is drawn)."""
        if self._progress is not None:
            self._progress.console.print(text, markup=False, highlight=False)
            self._draw(force=True)
        else:
            print(text, file=self.stream, flush=True)

    def _draw(self, force: bool = False) -> None:
        if self._progress is None:
            return
        now = time.monotonic()
        if not force and now - self._drawn < 1.0 / self.fps:
            return
        self._drawn = now
        self._progress.update(
            self._task,
            completed=self.completed,
            total=self.total,
            description=self.description,
            status=self.status,
        )
        self._progress.refresh()
