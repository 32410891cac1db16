"""The robot adapter: a client for the RAPID throw server shipped in ``bothrow/cell/rapid/``.

The client is the first of two bound checks (the RAPID module is the second): every context and
action is validated against the spaces *before* a byte is sent, and the values the robot will
parse are validated again after formatting. A throw is reported only once the robot has
acknowledged (``ACK``) and completed (``DONE``) it; anything else raises a
:class:`RobotError` subclass (or :class:`ThrowGarbled`), so the caller never records it as thrown.
Every error raised once a ``THROW`` line was sent names the throw's sequence number (``seq``)
and says whether the robot may have thrown: it did not after a ``NAK`` (``executed = False``);
after anything else nobody knows (``executed = None``), and the message says so.

The client asks for protocol version 2, in which ``DONE`` carries the cycle time the robot's
clock measured (:attr:`ThrowReport.cycle_seconds`); a module that speaks only version 1 refuses
the greeting and closes, and the client connects again speaking version 1 (its throws then have
no cycle time). A cycle time that is not a positive number is logged as missing, with a
warning: the throw itself was done and is reported.
"""

from __future__ import annotations

import logging
import socket
import threading
import time
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np

from bothrow.cell import rapid
from bothrow.cell._net import LineSocket, check_port
from bothrow.cell.protocol import (
    MAX_SEQ,
    MIN_PROTOCOL_VERSION,
    PROTOCOL_VERSION,
    Reply,
    Request,
    parse_reply,
    parse_request,
)
from bothrow.errors import HardwareError, InvalidInput, ProtocolError
from bothrow.space import Space, paper_space

__all__ = [
    "AbbRobot",
    "Robot",
    "RobotError",
    "RobotUnavailable",
    "ThrowFailed",
    "ThrowGarbled",
    "ThrowRejected",
    "ThrowReport",
    "ThrowUnconfirmed",
]

log = logging.getLogger(__name__)

#: Ends the message of every error raised once a throw's line may have reached the robot.
_MAY_HAVE_THROWN = "the robot may have thrown (the throw is not recorded)"


class RobotError(HardwareError):
    """The robot did not execute a throw as asked (base of the robot's errors).

    Attributes:
        seq: The sequence number of the throw concerned (``None`` when no throw was sent).
        executed: ``False`` when the robot certainly did not throw, ``None`` when nobody knows.
    """

    executed: bool | None = None

    def __init__(self, message: str, seq: int | None = None) -> None:
        super().__init__(message)
        self.seq = seq


class RobotUnavailable(RobotError):
    """No connection to the robot could be made (after the configured retries)."""

    executed = False


class ThrowRejected(RobotError):
    """The robot refused the throw (``NAK``): it did not move."""

    executed = False


class ThrowFailed(RobotError):
    """The robot accepted the throw but reported a failure (``FAIL``); it returned to safe pose."""


class ThrowUnconfirmed(RobotError):
    """No ``ACK`` or ``DONE`` arrived in time, or the connection broke mid-throw.

    The object may or may not have been thrown; the throw must not be recorded.
    """


class ThrowGarbled(ProtocolError):
    """The robot answered a sent throw out of protocol: it may or may not have thrown.

    Attributes:
        seq: The throw's sequence number.
        executed: Always ``None``: nobody knows; the throw must not be recorded.
    """

    executed: bool | None = None

    def __init__(self, message: str, seq: int) -> None:
        super().__init__(message)
        self.seq = seq


@dataclass(frozen=True)
class ThrowReport:
    """A throw the robot acknowledged and completed.

    Args:
        seq: Its sequence number.
        values: The values the robot received (context then action), SI units.
        ack_seconds: Time from sending to ``ACK``, s.
        done_seconds: Time from sending to ``DONE``, s.
        cycle_seconds: The cycle time the robot measured (trigger to ready for the next
            pick), s; None under protocol version 1.
    """

    seq: int
    values: tuple[float, ...]
    ack_seconds: float
    done_seconds: float
    cycle_seconds: float | None = None


@runtime_checkable
class Robot(Protocol):
    """What a cell needs from a robot: execute one validated throw, or raise."""

    def throw(self, context: Any, action: Any) -> ThrowReport:
        """Execute one throw; raise :class:`RobotError` unless it was acknowledged and done."""
        ...

    def close(self) -> None:
        """Release the connection."""
        ...


class AbbRobot:
    """Client of the bothrow RAPID throw server on an ABB IRC5 controller (or the emulator).

    Args:
        host: The controller's address.
        port: Its throw server's TCP port.
        space: Context and action spaces every throw is validated against (paper preset).
        connect_timeout: Seconds to wait for a TCP connection and the ``HELLO`` answer.
        ack_timeout: Seconds to wait for ``ACK``/``NAK`` after sending a throw.
        done_timeout: Seconds to wait for ``DONE``/``FAIL`` after the ``ACK``; longer than the
            module's ``THROW_TIMEOUT`` by default, so its ``FAIL <seq> timeout`` (sent after
            the return to the safe pose) arrives before the client gives up.
        ping_timeout: Seconds to wait for ``PONG``.
        retries: Connection attempts before :class:`RobotUnavailable` is raised.
        backoff: First wait between attempts, s; it doubles up to ``max_backoff``.
        max_backoff: Longest wait between attempts, s.
        heartbeat: A link idle for this many seconds is pinged: in the background while the
            client waits (the module drops a client silent for ``IDLE_TIMEOUT``, 30 s), and
            before a throw (a dead link is then re-opened before the throw is sent, not after).
        keepalive: Ping an idle link in a background thread every ``heartbeat`` seconds.

    Example:
        >>> robot = AbbRobot("127.0.0.1", 5500)  # connects lazily, on the first call
        >>> robot.throw(0.3, [0.08, 0.07, 0.06])
        Traceback (most recent call last):
        ...
        bothrow.errors.InvalidInput: context s=0.3 m is outside its bounds [-0.2, 0.2] m
    """

    def __init__(
        self,
        host: str,
        port: int,
        space: Space | None = None,
        *,
        connect_timeout: float = 2.0,
        ack_timeout: float = 1.0,
        done_timeout: float = rapid.THROW_TIMEOUT + 5.0,
        ping_timeout: float = 1.0,
        retries: int = 3,
        backoff: float = 0.1,
        max_backoff: float = 2.0,
        heartbeat: float = 5.0,
        keepalive: bool = True,
    ) -> None:
        self.host = str(host)
        self.port = check_port(port, "robot port")
        self.space = space or paper_space()
        for name, v in (
            ("connect_timeout", connect_timeout),
            ("ack_timeout", ack_timeout),
            ("done_timeout", done_timeout),
            ("ping_timeout", ping_timeout),
            ("max_backoff", max_backoff),
            ("heartbeat", heartbeat),
        ):
            if not (isinstance(v, (int, float)) and np.isfinite(v) and v > 0):
                raise InvalidInput(f"{name}={v!r} must be a positive number of seconds")
        if not (isinstance(backoff, (int, float)) and np.isfinite(backoff) and backoff >= 0):
            raise InvalidInput(f"backoff={backoff!r} must be a number of seconds >= 0")
        if isinstance(retries, bool) or not isinstance(retries, int) or retries < 1:
            raise InvalidInput(f"retries={retries!r} must be an integer >= 1")
        self.connect_timeout = float(connect_timeout)
        self.ack_timeout = float(ack_timeout)
        self.done_timeout = float(done_timeout)
        self.ping_timeout = float(ping_timeout)
        self.retries = retries
        self.backoff = float(backoff)
        self.max_backoff = float(max_backoff)
        self.heartbeat = float(heartbeat)
        self.keepalive = bool(keepalive)
        self.robot_name: str | None = None
        #: Protocol version of the open connection (None before the first).
        self.protocol_version: int | None = None
        self._link: LineSocket | None = None
        # One exchange on the link at a time: a throw, a ping, or the keep-alive's ping.
        self._lock = threading.RLock()
        self._link_closed = threading.Event()
        self._last_io = 0.0
        self._seq = 0
        self._token = 0

    # -- connection ---------------------------------------------------------------------------

    @property
    def connected(self) -> bool:
        """Whether a connection is open (it may still turn out dead)."""
        return self._link is not None

    def connect(self) -> None:
        """Open the connection and shake hands, retrying with exponential back-off.

        Raises:
            RobotUnavailable: If every attempt failed.
            ProtocolError: If the robot speaks another protocol version.
        """
        with self._lock:
            self._connect()

    def _connect(self) -> None:
        if self._link is not None:
            return
        wait = self.backoff
        last: Exception | None = None
        for attempt in range(1, self.retries + 1):
            try:
                self._open()
                return
            except ProtocolError:
                raise
            except (OSError, TimeoutError, ConnectionError) as exc:
                last = exc
                log.info("robot %s:%d attempt %d failed: %s", self.host, self.port, attempt, exc)
                if attempt < self.retries:
                    time.sleep(wait)
                    wait = min(2.0 * wait, self.max_backoff) if wait > 0 else 0.0
        raise RobotUnavailable(
            f"robot at {self.host}:{self.port} unreachable after {self.retries} attempts: {last}"
        )

    def _open(self) -> None:
        # Newest version first: an older module answers ERR unsupported-version and closes.
        for version in range(PROTOCOL_VERSION, MIN_PROTOCOL_VERSION - 1, -1):
            sock = socket.create_connection((self.host, self.port), timeout=self.connect_timeout)
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            link = LineSocket(sock)
            try:
                link.send(Request("HELLO", version).line(), self.connect_timeout)
                reply = parse_reply(link.readline(self.connect_timeout))
            except BaseException:
                link.close()
                raise
            if reply.kind == "HELLO" and reply.seq == version:
                break
            link.close()
            if reply.kind == "ERR" and reply.text == "unsupported-version":
                log.info("robot at %s:%d does not speak protocol %d", self.host, self.port, version)
                continue
            raise ProtocolError(
                f"robot at {self.host}:{self.port} answered {reply.line().strip()!r} to "
                f"HELLO {version}: protocol version {version} not supported"
            )
        else:
            raise ProtocolError(
                f"robot at {self.host}:{self.port} speaks none of the protocol versions "
                f"{MIN_PROTOCOL_VERSION}..{PROTOCOL_VERSION}"
            )
        self.robot_name = reply.text
        self.protocol_version = version
        self._link = link
        self._last_io = time.monotonic()
        log.info("connected to robot %r at %s:%d", reply.text, self.host, self.port)
        if self.keepalive:
            self._link_closed = threading.Event()
            threading.Thread(
                target=self._keep_alive,
                args=(link, self._link_closed),
                name=f"robot-keepalive-{self.port}",
                daemon=True,
            ).start()

    def _keep_alive(self, link: LineSocket, closed: threading.Event) -> None:
        """Ping ``link`` whenever it has been idle for ``heartbeat`` s, until it is dropped."""
        while not closed.wait(self.heartbeat / 4):
            if time.monotonic() - self._last_io < self.heartbeat:
                continue
            if not self._lock.acquire(blocking=False):
                continue  # a throw or ping is using the link: it is not idle
            try:
                if self._link is not link:
                    return
                self._ping_link()
            except (RobotError, ProtocolError) as exc:
                log.info("keep-alive: robot link lost (%s); the next call reconnects", exc)
                return
            finally:
                self._lock.release()

    def close(self) -> None:
        """Say ``BYE`` and close the connection (never raises)."""
        with self._lock:
            if self._link is None:
                return
            try:
                self._link.send(Request("BYE").line(), 0.5)
            except OSError:
                pass
            self._drop()

    def _drop(self) -> None:
        self._link_closed.set()
        if self._link is not None:
            self._link.close()
            self._link = None

    def __enter__(self) -> AbbRobot:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- messages -----------------------------------------------------------------------------

    def _read(self, timeout: float) -> Reply:
        assert self._link is not None
        reply = parse_reply(self._link.readline(timeout))
        self._last_io = time.monotonic()
        return reply

    def ping(self) -> float:
        """Send a heartbeat and wait for its ``PONG``; returns the round trip, s.

        Raises:
            RobotUnavailable: If no connection can be made.
            RobotError: If no ``PONG`` arrives in time (the connection is then closed).
            ProtocolError: If the robot answers something else.
        """
        with self._lock:
            self._connect()
            return self._ping_link()

    def _ping_link(self) -> float:
        assert self._link is not None
        self._token = self._token % MAX_SEQ + 1
        t0 = time.monotonic()
        try:
            self._link.send(Request("PING", self._token).line(), self.ping_timeout)
            reply = self._read(self.ping_timeout)
        except (OSError, TimeoutError, ConnectionError) as exc:
            self._drop()
            raise RobotError(f"no PONG from robot within {self.ping_timeout} s: {exc}") from exc
        except ProtocolError:
            self._drop()
            raise
        if reply.kind != "PONG" or reply.seq != self._token:
            self._drop()
            raise ProtocolError(f"robot answered {reply.line().strip()!r} to PING {self._token}")
        return time.monotonic() - t0

    def encode(self, context: Any, action: Any) -> Request:
        """Validate a throw and build its request, without sending anything.

        The formatted values are parsed back and validated again, so what leaves the client is
        exactly what was checked.

        Raises:
            InvalidInput: If the context or action is outside its box, NaN, infinite, of the
                wrong shape or not numeric.
        """
        s = self.space.context.validate(context)
        a = self.space.action.validate(action)
        probe = Request("THROW", 1, tuple(float(v) for v in np.concatenate([s, a])))
        try:
            sent = parse_request(probe.line()).values
        except ProtocolError as exc:  # pragma: no cover - validated values always format
            raise InvalidInput(f"throw {probe.values} cannot be written: {exc}") from exc
        d = self.space.context.dim
        self.space.context.validate(sent[:d])
        self.space.action.validate(sent[d:])
        return Request("THROW", 0, sent)

    def throw(self, context: Any, action: Any) -> ThrowReport:
        """Execute one throw and wait until the robot reports it done.

        Args:
            context: The object's context ``s`` (its lateral position, m).
            action: ``(t, y, z)``: s, m, m.

        Returns:
            The robot's report of the completed throw.

        Raises:
            InvalidInput: Before anything is sent, for an invalid context or action.
            RobotUnavailable: If the robot cannot be reached (nothing was sent).
            ThrowRejected: On ``NAK`` (the robot did not move).
            ThrowFailed: On ``FAIL``.
            ThrowUnconfirmed: If ``ACK`` or ``DONE`` did not arrive in time or the link broke.
            ThrowGarbled: If the robot answered the sent throw out of protocol (it may have
                thrown; the link is re-opened on the next call).
            ProtocolError: If the handshake or the pre-throw ping went out of protocol
                (nothing was thrown).
        """
        probe = self.encode(context, action)
        with self._lock:
            return self._throw(probe)

    def _throw(self, probe: Request) -> ThrowReport:
        self._connect()
        if time.monotonic() - self._last_io > self.heartbeat:
            try:
                self._ping_link()
            except RobotError:
                log.info("robot link was dead; reconnecting before the throw")
                self._connect()
        assert self._link is not None
        self._seq = self._seq % MAX_SEQ + 1
        seq = self._seq
        t0 = time.monotonic()
        try:
            self._link.send(Request("THROW", seq, probe.values).line(), self.ack_timeout)
        except OSError as exc:
            self._drop()
            raise ThrowUnconfirmed(
                f"throw {seq}: sending failed ({exc}): part of it may have arrived, so "
                + _MAY_HAVE_THROWN,
                seq,
            ) from exc
        ack = self._expect(seq, ("ACK", "NAK"), self.ack_timeout, "ACK")
        t_ack = time.monotonic() - t0
        if ack.kind == "NAK":
            raise ThrowRejected(f"robot refused throw {seq}: {ack.text} (it did not move)", seq)
        done = self._expect(seq, ("DONE", "FAIL"), self.done_timeout, "DONE")
        if done.kind == "FAIL":
            raise ThrowFailed(
                f"robot failed throw {seq}: {done.text}; it returned to its safe pose, and "
                + _MAY_HAVE_THROWN,
                seq,
            )
        cycle = done.value
        if cycle is not None and not cycle > 0:
            log.warning("throw %d: robot reported cycle time %r s; logged as missing", seq, cycle)
            cycle = None
        return ThrowReport(seq, probe.values, t_ack, time.monotonic() - t0, cycle)

    def _expect(self, seq: int, kinds: tuple[str, ...], timeout: float, what: str) -> Reply:
        deadline = time.monotonic() + timeout
        while True:
            try:
                reply = self._read(max(deadline - time.monotonic(), 1e-3))
            except (TimeoutError, ConnectionError, OSError) as exc:
                self._drop()
                raise ThrowUnconfirmed(
                    f"throw {seq}: no {what} ({exc}), so " + _MAY_HAVE_THROWN, seq
                ) from exc
            except ProtocolError as exc:
                self._drop()
                raise ThrowGarbled(
                    f"throw {seq}: robot sent garbage awaiting {what} ({exc}), so "
                    + _MAY_HAVE_THROWN,
                    seq,
                ) from exc
            if reply.kind == "PONG":
                continue  # a late heartbeat answer
            if reply.kind in kinds and reply.seq == seq:
                return reply
            self._drop()
            raise ThrowGarbled(
                f"throw {seq}: robot answered {reply.line().strip()!r} awaiting {what}, so "
                + _MAY_HAVE_THROWN,
                seq,
            )
