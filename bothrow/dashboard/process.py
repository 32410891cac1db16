"""The dashboard of ``bothrow learn --dashboard``, in a child process.

As a process of its own it shares nothing with the loop (no interpreter lock, no CPU time of
the loop's process) but the log's file.

The child runs ``bothrow dashboard`` on the run, at a lower scheduling priority (``nice``), and
ends with its parent: :meth:`DashboardProcess.close` terminates it, and it stops by itself when
the parent dies.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

from bothrow.cell._net import is_loopback
from bothrow.commands.dashboard import NICE_ENV, PARENT_ENV
from bothrow.dashboard.server import parse_bind
from bothrow.errors import InvalidInput

__all__ = ["NICE", "DashboardProcess", "check_bind"]

#: Niceness added to the dashboard's process (19, the lowest priority): where the cores are
#: busy, the scheduler gives the learning loop the CPU first.
NICE = 19


def check_bind(bind: str, allow_remote: bool) -> tuple[str, int]:
    """Parse ``[HOST:]PORT`` and refuse a remote address without ``allow_remote``.

    Raises:
        InvalidInput: For a malformed address, or a remote one not allowed.
    """
    host, port = parse_bind(bind)
    if not is_loopback(host) and not allow_remote:
        raise InvalidInput(
            f"--dashboard {bind!r} is not a loopback address: add --dashboard-allow-remote "
            "(every client must then present a token)"
        )
    return host, port


class DashboardProcess:
    """``bothrow dashboard`` on one run of a log, in a child process.

    Args:
        store: The throw log.
        run_id: The run.
        bind: ``[HOST:]PORT``.
        allow_remote: Allow a non-loopback address (a token is then required).
        window: Throws in the recent figures.
    """

    def __init__(
        self, store: str, run_id: int, bind: str, allow_remote: bool = False, window: int = 50
    ) -> None:
        check_bind(bind, allow_remote)
        # Niced from its first instruction (its imports too), by nice(1) where there is one.
        nice = shutil.which("nice")
        cmd = [
            *([nice, "-n", str(NICE)] if nice else []),
            sys.executable,
            "-m",
            "bothrow.cli",
            "dashboard",
            "--store",
            str(Path(store).resolve()),
            "--run",
            str(int(run_id)),
            "--bind",
            bind,
            "--window",
            str(int(window)),
        ]
        if allow_remote:
            cmd.append("--allow-remote")
        env = {**os.environ, PARENT_ENV: str(os.getpid())}
        if not nice:
            env[NICE_ENV] = str(NICE)
        # Its URL line and its errors go to the learner's stderr.
        self.proc = subprocess.Popen(
            cmd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, env=env
        )

    def close(self, timeout: float = 10.0) -> None:
        """Stop the dashboard (idempotent)."""
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
