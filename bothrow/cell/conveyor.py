r"""The conveyor feed: where contexts come from on the real line.

The line's sensor system reports each object once, as one JSON object per message::

    {"id": 1042, "s": 0.0731, "t": 1765572812.418}

- ``id``: the object's identifier (integer or string), unique along the line;
- ``s``: its context: the lateral position on the belt, m, from the centre line (a number), or
  a list of numbers for a richer context space (``[s, mass, ...]`` in the space's order);
- ``t``: when it was measured, UNIX time in seconds (float);
- other keys are ignored (room for the material class, the mass, ...).

Over TCP (:class:`TcpConveyor`, the feed is the server, one message per line, ``\n``-terminated)
or UDP (:class:`UdpConveyor`, one message per datagram); :class:`ReplayConveyor` reads the same
lines from a file or stdin. A message that is malformed or whose context lies outside the context
space is logged and skipped (the object cannot be thrown), and counted in ``rejected``.
"""

from __future__ import annotations

import io
import json
import logging
import math
import socket
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any, Protocol, runtime_checkable

import numpy as np

from bothrow.cell._net import LineSocket, check_port
from bothrow.errors import HardwareError, InvalidInput, ProtocolError
from bothrow.space import ContextSpace, paper_space

__all__ = [
    "Conveyor",
    "ConveyorEnded",
    "ConveyorObject",
    "ConveyorTimeout",
    "ReplayConveyor",
    "TcpConveyor",
    "UdpConveyor",
    "format_message",
    "open_conveyor",
    "parse_message",
]

log = logging.getLogger(__name__)

MAX_MESSAGE = 4096


class ConveyorTimeout(HardwareError):
    """No object arrived within the time-out."""


class ConveyorEnded(HardwareError):
    """The feed ended (a replay file is exhausted, or the feed cannot be reached)."""


@dataclass(frozen=True)
class ConveyorObject:
    """One object reported by the line's sensors.

    Args:
        id: Its identifier along the line.
        context: Its context, shape ``d_s``, SI units.
        time: When it was measured, UNIX seconds.
    """

    id: int | str
    context: np.ndarray
    time: float


def parse_message(data: str | bytes, space: ContextSpace) -> ConveyorObject:
    """Parse and validate one conveyor message.

    Raises:
        ProtocolError: If it is not a JSON object with ``id``, ``s`` and ``t`` of the right types.
        InvalidInput: If the context is outside the context space.

    Example:
        >>> from bothrow.space import paper_space
        >>> parse_message('{"id": 3, "s": 0.05, "t": 0.0}', paper_space().context).context
        array([0.05])
    """
    if isinstance(data, bytes):
        try:
            data = data.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise ProtocolError(f"conveyor message {data[:40]!r} is not UTF-8") from exc
    if len(data) > MAX_MESSAGE:
        raise ProtocolError(f"conveyor message of {len(data)} characters is too long")
    try:
        msg = json.loads(data)
    except ValueError as exc:
        raise ProtocolError(f"conveyor message {data[:60]!r} is not JSON: {exc}") from exc
    if not isinstance(msg, dict) or not {"id", "s", "t"} <= set(msg):
        raise ProtocolError(f"conveyor message {data[:60]!r} lacks id, s or t")
    oid, s, t = msg["id"], msg["s"], msg["t"]
    if isinstance(oid, bool) or not isinstance(oid, (int, str)):
        raise ProtocolError(f"conveyor object id {oid!r} is not an integer or string")
    if isinstance(t, bool) or not isinstance(t, (int, float)) or not math.isfinite(t):
        raise ProtocolError(f"conveyor time {t!r} is not a finite number")
    values = s if isinstance(s, list) else [s]
    if not values or any(isinstance(v, bool) or not isinstance(v, (int, float)) for v in values):
        raise ProtocolError(f"conveyor context {s!r} is not a number or a list of numbers")
    return ConveyorObject(oid, space.validate(values), float(t))


def format_message(oid: int | str, context: Any, t: float) -> str:
    """One conveyor message as a JSON line (newline included)."""
    arr = np.atleast_1d(np.asarray(context, dtype=np.float64))
    s: float | list[float] = float(arr[0]) if arr.size == 1 else [float(v) for v in arr]
    return json.dumps({"id": oid, "s": s, "t": float(t)}) + "\n"


@runtime_checkable
class Conveyor(Protocol):
    """A source of objects: ``next(timeout)`` blocks for the next valid one."""

    def next(self, timeout: float | None = None) -> ConveyorObject:
        """Return the next valid object, or raise :class:`ConveyorTimeout`."""
        ...

    def close(self) -> None:
        """Release the feed."""
        ...


class _Feed:
    def __init__(self, space: ContextSpace | None) -> None:
        self.space = space or paper_space().context
        self.rejected = 0

    def _accept(self, data: bytes | str) -> ConveyorObject | None:
        try:
            return parse_message(data, self.space)
        except (ProtocolError, InvalidInput) as exc:
            self.rejected += 1
            log.warning("conveyor message skipped: %s", exc)
            return None

    def __enter__(self) -> Any:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()  # type: ignore[attr-defined]


class TcpConveyor(_Feed):
    """Objects from the line's sensor system over TCP (JSON lines); reconnects when dropped.

    Args:
        host: The feed server's address.
        port: Its port.
        space: The context space messages are validated against (paper preset).
        connect_timeout: Seconds per connection attempt.
        retries: Connection attempts before :class:`ConveyorEnded`.
    """

    def __init__(
        self,
        host: str,
        port: int,
        space: ContextSpace | None = None,
        *,
        connect_timeout: float = 2.0,
        retries: int = 3,
    ) -> None:
        super().__init__(space)
        self.host, self.port = str(host), check_port(port, "conveyor port")
        self.connect_timeout = float(connect_timeout)
        self.retries = int(retries)
        self._link: LineSocket | None = None

    def _connect(self) -> LineSocket:
        if self._link is None:
            wait, last = 0.05, None
            for _ in range(self.retries):
                try:
                    sock = socket.create_connection((self.host, self.port), self.connect_timeout)
                    self._link = LineSocket(sock, MAX_MESSAGE)
                    break
                except OSError as exc:
                    last = exc
                    time.sleep(wait)
                    wait *= 2
            else:
                raise ConveyorEnded(f"conveyor feed {self.host}:{self.port} unreachable: {last}")
        return self._link

    def next(self, timeout: float | None = None) -> ConveyorObject:
        """The next valid object.

        Raises:
            ConveyorTimeout: If none arrives within ``timeout`` seconds.
            ConveyorEnded: If the feed cannot be reached.
        """
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            link = self._connect()
            left = None if deadline is None else max(deadline - time.monotonic(), 0.0)
            if left == 0.0:
                raise ConveyorTimeout(f"no object from the conveyor within {timeout} s")
            try:
                line = link.readline(left)
            except TimeoutError as exc:
                raise ConveyorTimeout(f"no object from the conveyor within {timeout} s") from exc
            except ProtocolError as exc:
                self.rejected += 1
                log.warning("conveyor message skipped: %s", exc)
                continue
            except OSError as exc:
                log.warning("conveyor feed dropped (%s); reconnecting", exc)
                self.close()
                continue
            obj = self._accept(line)
            if obj is not None:
                return obj

    def close(self) -> None:
        """Close the connection."""
        if self._link is not None:
            self._link.close()
            self._link = None


class UdpConveyor(_Feed):
    """Objects from the line's sensor system as UDP datagrams (one JSON message each).

    Args:
        host: Local address to listen on (``127.0.0.1``, or the interface facing the line).
        port: Local port (0: any; see :attr:`port`).
        space: The context space messages are validated against.
    """

    def __init__(self, host: str = "127.0.0.1", port: int = 0, space: ContextSpace | None = None):
        super().__init__(space)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((host, check_port(port, "conveyor port")))
        self.host, self.port = self.sock.getsockname()[:2]

    def next(self, timeout: float | None = None) -> ConveyorObject:
        """The next valid object.

        Raises:
            ConveyorTimeout: If none arrives within ``timeout`` seconds.
        """
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            left = None if deadline is None else deadline - time.monotonic()
            if left is not None and left <= 0:
                raise ConveyorTimeout(f"no object from the conveyor within {timeout} s")
            self.sock.settimeout(left)
            try:
                data = self.sock.recv(MAX_MESSAGE + 1)
            except TimeoutError as exc:
                raise ConveyorTimeout(f"no object from the conveyor within {timeout} s") from exc
            obj = self._accept(data)
            if obj is not None:
                return obj

    def close(self) -> None:
        """Close the socket."""
        self.sock.close()


class ReplayConveyor(_Feed):
    """Objects replayed from a file of conveyor messages (one JSON line each), or stdin.

    Args:
        source: A path, ``"-"`` for stdin, or an open text stream.
        space: The context space messages are validated against.
    """

    def __init__(self, source: str | Path | IO[str], space: ContextSpace | None = None) -> None:
        super().__init__(space)
        self._own = False
        if isinstance(source, io.TextIOBase) or hasattr(source, "readline"):
            self._stream: IO[str] = source  # type: ignore[assignment]
        elif str(source) == "-":
            self._stream = sys.stdin
        else:
            try:
                self._stream = open(source, encoding="utf-8")  # noqa: SIM115
            except OSError as exc:
                raise InvalidInput(f"cannot open conveyor replay {str(source)!r}: {exc}") from exc
            self._own = True

    def next(self, timeout: float | None = None) -> ConveyorObject:
        """The next valid object in the file.

        Raises:
            ConveyorEnded: At the end of the file.
        """
        while True:
            line = self._stream.readline()
            if not line:
                raise ConveyorEnded("conveyor replay ended")
            if line.strip():
                obj = self._accept(line)
                if obj is not None:
                    return obj

    def close(self) -> None:
        """Close the file (not stdin or a stream passed in)."""
        if self._own:
            self._stream.close()


def open_conveyor(spec: str, space: ContextSpace | None = None) -> Conveyor:
    """Open a feed from a spec: ``tcp:HOST:PORT``, ``udp:HOST:PORT``, ``file:PATH`` or ``-``.

    Raises:
        InvalidInput: For a malformed spec.
    """
    if spec == "-":
        return ReplayConveyor("-", space)
    kind, _, rest = spec.partition(":")
    if kind == "file" and rest:
        return ReplayConveyor(rest, space)
    if kind in ("tcp", "udp"):
        host, _, port = rest.rpartition(":")
        if host and port.isdigit():
            if kind == "tcp":
                return TcpConveyor(host, int(port), space)
            return UdpConveyor(host, int(port), space)
    raise InvalidInput(
        f"conveyor spec {spec!r} is not tcp:HOST:PORT, udp:HOST:PORT, file:PATH or -"
    )
