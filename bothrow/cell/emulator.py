"""The cell emulator: the robot protocol, the bucket camera and the conveyor feed, over sockets.

A simulator (found by name through :func:`bothrow.cell.registry.load_sim`) decides each throw's
outcome and draws the bucket; the emulator serves

- the robot protocol of :mod:`bothrow.cell.protocol` on ``port``, checking every value
  against its own bounds as the RAPID module does;
- the bucket camera as an MJPEG stream, ``http://HOST:PORT+1/bucket.mjpg`` (a single frame
  at ``/bucket.jpg``), which :class:`cv2.VideoCapture` opens; frames carry fresh sensor noise
  and a slow lighting drift;
- the conveyor feed of :mod:`bothrow.cell.conveyor` on ``port + 2`` (JSON lines).

Everything listens on 127.0.0.1 unless another host is asked for. Faults are injected with the
switches of :class:`Faults`, at start-up or while it runs.
"""

from __future__ import annotations

import logging
import re
import socket
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np

from bothrow.cell import rapid
from bothrow.cell._net import LineSocket, check_port, is_loopback
from bothrow.cell.conveyor import format_message
from bothrow.cell.protocol import MIN_PROTOCOL_VERSION, PROTOCOL_VERSION, format_number
from bothrow.errors import InvalidInput, ProtocolError
from bothrow.space import Space, paper_space
from bothrow.types import Outcome

__all__ = ["EmulatedThrow", "Emulator", "Faults"]

log = logging.getLogger(__name__)

FAULTS = ("drop", "delay_ack", "garbage", "nak", "overrun", "cell_data", "freeze", "stall")
#: Entries kept in each of the emulator's logs (throws, received lines, published objects).
LOG_SIZE = 100_000
#: Most conveyor listeners served at once; a further one is closed at once.
MAX_FEED_CLIENTS = 16
#: Most camera clients served at once; a further one is answered 503 and closed.
MAX_CAMERA_CLIENTS = 16
# A number field as the module's IsDecimal accepts it: sign, digits, one point, no exponent.
_DECIMAL = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)")


@dataclass
class Faults:
    """Fault-injection switches; change them at any time (each read is atomic).

    Args:
        drop: Probability that the robot closes the connection mid-throw (after ``ACK``,
            before ``DONE``; the throw is executed).
        delay_ack: Seconds the robot waits before each ``ACK``.
        garbage: Probability that the robot answers a throw with a garbage line instead of
            ``ACK`` (the throw is executed).
        nak: Probability that the robot refuses a throw (``NAK``; nothing moves).
        overrun: Probability that a throw's move outlasts the module's throw time-out: after
            ``ACK`` the robot waits ``throw_timeout`` and answers ``FAIL <seq> timeout``
            (aborted before the release: nothing is thrown).
        cell_data: The tool or work object differs from its commissioned value: every throw
            is answered ``NAK <seq> cell-data``.
        freeze: The camera repeats its last frame bit for bit.
        stall: The camera stops sending frames (the stream stays open).
    """

    drop: float = 0.0
    delay_ack: float = 0.0
    garbage: float = 0.0
    nak: float = 0.0
    overrun: float = 0.0
    cell_data: bool = False
    freeze: bool = False
    stall: bool = False

    def __post_init__(self) -> None:
        for name in ("drop", "garbage", "nak", "overrun"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and 0.0 <= v <= 1.0):
                raise InvalidInput(f"fault {name}={v!r} must be a probability in [0, 1]")
        if not (isinstance(self.delay_ack, (int, float)) and 0.0 <= self.delay_ack <= 60.0):
            raise InvalidInput(f"fault delay_ack={self.delay_ack!r} must be in [0, 60] s")

    @classmethod
    def parse(cls, specs: list[str]) -> Faults:
        """Faults from command-line words: ``nak``, ``nak:0.2``, ``delay_ack:1.5``, ``freeze``.

        Raises:
            InvalidInput: For an unknown fault or a bad value.
        """
        kw: dict[str, Any] = {}
        for spec in specs:
            name, _, value = spec.replace("-", "_").partition(":")
            if name not in FAULTS:
                raise InvalidInput(f"unknown fault {spec!r}; known: {', '.join(FAULTS)}")
            if name in ("freeze", "stall", "cell_data"):
                kw[name] = True
                continue
            try:
                kw[name] = float(value) if value else (1.0 if name != "delay_ack" else 2.0)
            except ValueError as exc:
                raise InvalidInput(f"fault {spec!r}: {value!r} is not a number") from exc
        return cls(**kw)


@dataclass(frozen=True)
class EmulatedThrow:
    """A throw the emulated robot executed.

    Args:
        seq: Its sequence number.
        values: Context then action, as received.
        outcome: The simulator's outcome.
        reported: Whether ``DONE`` was sent for it (False under ``drop`` or ``garbage``).
    """

    seq: int
    values: tuple[float, ...]
    outcome: Outcome
    reported: bool


@dataclass
class _Server:
    sock: socket.socket
    thread: threading.Thread | None = None
    clients: set[socket.socket] = field(default_factory=set)


class Emulator:
    """Serve a simulated cell over the real cell's three interfaces.

    Args:
        sim: A simulator name (``"projectile"``, ``"rim"``) or a simulator instance with
            ``space``, ``throw``, ``bucket_view`` and ``empty_bucket``.
        host: Address to listen on; anything but loopback needs ``allow_remote=True``.
        port: Robot port; the camera and conveyor default to ``port + 1`` and ``port + 2``.
            ``0`` picks three free consecutive ports.
        camera_port: Camera port (overrides ``port + 1``).
        conveyor_port: Conveyor port (overrides ``port + 2``).
        seed: Seed of the simulator, the conveyor, the camera noise and the faults.
        fps: Camera frame rate, frames/s.
        object_period: Seconds between objects on the conveyor feed.
        move_time: Seconds the emulated move takes between ``ACK`` and ``DONE``.
        limits: The robot's own bounds (the simulator's space by default).
        faults: Fault switches (all off by default).
        noise_std: Camera sensor noise, grey levels (> 0: a real sensor never repeats a frame).
        drift: Amplitude of the slow lighting drift (relative gain).
        drift_period: Period of the lighting drift, s.
        idle_timeout: Seconds of silence after which the robot drops its client (the RAPID
            module's ``IDLE_TIMEOUT``).
        throw_timeout: Seconds a throw may take before it is aborted with ``FAIL <seq>
            timeout`` (the module's ``THROW_TIMEOUT``); a ``move_time`` this long or longer
            aborts every throw.
        empty_every: Empty the simulated bucket after this many throws (0: never), as an
            operator would, so a long run does not slow down with a full bucket.
        apron: Width of the cell's floor the camera also sees in front of and beyond the
            bucket, m (0: the bucket only). With it, the frames show stones that missed short
            or long resting there (the simulator's ``bucket_view(apron=...)``), for a detector
            calibrated with zones on those strips.
        allow_remote: Permit a non-loopback ``host``.
        name: The robot name sent in the handshake.
        protocol: The newest protocol version the emulated module speaks (it speaks every
            version from :data:`~bothrow.cell.protocol.MIN_PROTOCOL_VERSION` up to it): 2, the
            shipped module, whose ``DONE`` carries the simulated cycle time (the simulator's
            outcome's ``cycle_time``; ``move_time`` for a simulator without one), or 1, a module
            that predates cycle times.
    """

    def __init__(
        self,
        sim: str | Any = "projectile",
        *,
        host: str = "127.0.0.1",
        port: int = 0,
        camera_port: int | None = None,
        conveyor_port: int | None = None,
        seed: int = 0,
        fps: float = 30.0,
        object_period: float = 1.0,
        move_time: float = 0.3,
        limits: Space | None = None,
        faults: Faults | None = None,
        noise_std: float = 2.0,
        drift: float = 0.03,
        drift_period: float = 60.0,
        idle_timeout: float = rapid.IDLE_TIMEOUT,
        throw_timeout: float = rapid.THROW_TIMEOUT,
        empty_every: int = 100,
        apron: float = 0.0,
        allow_remote: bool = False,
        name: str = "bothrow-emulator",
        protocol: int = PROTOCOL_VERSION,
    ) -> None:
        if not is_loopback(host) and not allow_remote:
            raise InvalidInput(
                f"host {host!r} is not loopback; pass allow_remote=True (--allow-remote) to "
                "serve a robot protocol on another interface"
            )
        check_port(port, "port")
        for what, v, lo in (
            ("fps", fps, 1e-3),
            ("object_period", object_period, 1e-3),
            ("noise_std", noise_std, 0.5),
            ("drift_period", drift_period, 1e-3),
            ("idle_timeout", idle_timeout, 1e-3),
            ("throw_timeout", throw_timeout, 1e-3),
        ):
            if not (isinstance(v, (int, float)) and np.isfinite(v) and v >= lo):
                raise InvalidInput(f"{what}={v!r} must be a number >= {lo}")
        if protocol not in range(MIN_PROTOCOL_VERSION, PROTOCOL_VERSION + 1):
            raise InvalidInput(
                f"protocol={protocol!r} is not a version in "
                f"{MIN_PROTOCOL_VERSION}..{PROTOCOL_VERSION}"
            )
        if not (isinstance(move_time, (int, float)) and 0 <= move_time <= 60):
            raise InvalidInput(f"move_time={move_time!r} must be in [0, 60] s")
        if not (isinstance(drift, (int, float)) and 0 <= drift < 1):
            raise InvalidInput(f"drift={drift!r} must be in [0, 1)")
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise InvalidInput(f"seed={seed!r} must be an integer >= 0")
        if isinstance(empty_every, bool) or not isinstance(empty_every, int) or empty_every < 0:
            raise InvalidInput(f"empty_every={empty_every!r} must be an integer >= 0")
        if isinstance(apron, bool) or not (
            isinstance(apron, (int, float)) and np.isfinite(apron) and 0 <= apron <= 1
        ):
            raise InvalidInput(f"apron={apron!r} must be a number in [0, 1] m")
        self.host = host
        self.seed = int(seed)
        if isinstance(sim, str):
            from bothrow.cell.registry import load_sim

            factory = load_sim(sim)
            self.sim = factory(seed=self.seed)
            self._feed_sim: Any = factory(seed=self.seed + 1)
            self.sim_name = sim
        else:
            self.sim = sim
            self._feed_sim = None
            self.sim_name = getattr(sim, "name", type(sim).__name__)
        self.apron = float(apron)
        if self.apron:
            try:  # refuse an apron the simulator cannot draw now, not in the camera thread
                self.sim.bucket_view(rng=np.random.default_rng(0), apron=self.apron)
            except (TypeError, ValueError) as exc:
                raise InvalidInput(
                    f"simulator {self.sim_name!r} cannot show apron={apron!r}: {exc}"
                ) from exc
        self.limits = limits or getattr(self.sim, "space", None) or paper_space()
        self.faults = faults or Faults()
        self.fps = float(fps)
        self.object_period = float(object_period)
        self.move_time = float(move_time)
        self.noise_std = float(noise_std)
        self.drift = float(drift)
        self.drift_period = float(drift_period)
        self.idle_timeout = float(idle_timeout)
        self.throw_timeout = float(throw_timeout)
        self.empty_every = empty_every
        self.name = name
        self.protocol = int(protocol)
        #: Robot sessions accepted, and throws aborted by the throw time-out.
        self.sessions = 0
        self.aborted = 0
        self._in_bucket = 0
        self._ports = (port, camera_port, conveyor_port)
        root = np.random.SeedSequence(self.seed)
        r_feed, r_cam, r_fault = (np.random.default_rng(s) for s in root.spawn(3))
        self._feed_rng, self._cam_rng, self._fault_rng = r_feed, r_cam, r_fault
        # Logs for tests and inspection, bounded so a long-running emulator does not grow.
        self.throws: deque[EmulatedThrow] = deque(maxlen=LOG_SIZE)
        self.received: deque[str] = deque(maxlen=LOG_SIZE)
        self.published: deque[tuple[int, float]] = deque(maxlen=LOG_SIZE)
        self._sim_lock = threading.Lock()
        self._stop = threading.Event()
        self._frame_cond = threading.Condition()
        self._jpeg: bytes | None = None
        self._frame_no = 0
        self._scene_version = 0
        self._servers: dict[str, _Server] = {}
        self._base = np.zeros((1, 1, 3), np.float32)
        self._bank: np.ndarray | None = None
        self._stale = False
        self._threads: list[threading.Thread] = []
        self._started = False

    # -- life cycle ---------------------------------------------------------------------------

    @property
    def robot_port(self) -> int:
        """The robot protocol's port."""
        return self._servers["robot"].sock.getsockname()[1]

    @property
    def camera_port(self) -> int:
        """The camera stream's port."""
        return self._servers["camera"].sock.getsockname()[1]

    @property
    def conveyor_port(self) -> int:
        """The conveyor feed's port."""
        return self._servers["conveyor"].sock.getsockname()[1]

    @property
    def camera_url(self) -> str:
        """URL of the MJPEG stream, for :class:`~bothrow.cell.camera.BucketCamera`."""
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"http://{host}:{self.camera_port}/bucket.mjpg"

    @property
    def spec(self) -> str:
        """The ``open_cell`` spec of this emulator (``emulator:HOST:PORT``)."""
        return f"emulator:{self.host}:{self.robot_port}"

    def _bind(self, port: int) -> socket.socket:
        family = socket.AF_INET6 if ":" in self.host else socket.AF_INET
        sock = socket.socket(family, socket.SOCK_STREAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            sock.bind((self.host, port))
        except OSError:
            sock.close()
            raise
        sock.listen(8)
        sock.settimeout(0.1)
        return sock

    def _bind_all(self) -> list[socket.socket]:
        port, cam, conv = self._ports
        if port:
            socks = [self._bind(port)]
            try:
                socks.append(self._bind(port + 1 if cam is None else cam))
                socks.append(self._bind(port + 2 if conv is None else conv))
            except OSError:
                for s in socks:
                    s.close()
                raise
            return socks
        for _ in range(64):  # three free consecutive ports, so PORT+1 / PORT+2 hold
            first = self._bind(0)
            base = first.getsockname()[1]
            socks = [first]
            try:
                socks.append(self._bind(base + 1 if cam is None else cam))
                socks.append(self._bind(base + 2 if conv is None else conv))
                return socks
            except OSError:
                for s in socks:
                    s.close()
        raise OSError("no three free consecutive ports found")

    def start(self) -> Emulator:
        """Bind the three ports and start serving; returns ``self``.

        Raises:
            OSError: If a port cannot be bound.
        """
        if self._started:
            return self
        socks = self._bind_all()
        loops = (self._robot_loop, self._camera_loop, self._conveyor_loop)
        for name, sock, loop in zip(("robot", "camera", "conveyor"), socks, loops, strict=True):
            server = _Server(sock)
            self._servers[name] = server
            server.thread = threading.Thread(target=loop, name=f"emulator-{name}", daemon=True)
        self._render()
        for extra in (self._frame_loop, self._feed_loop):
            t = threading.Thread(target=extra, name=f"emulator-{extra.__name__}", daemon=True)
            self._threads.append(t)
        for server in self._servers.values():
            assert server.thread is not None
            server.thread.start()
        for t in self._threads:
            t.start()
        self._started = True
        log.info(
            "emulating %s: robot %s:%d, camera %s, conveyor %s:%d",
            self.sim_name,
            self.host,
            self.robot_port,
            self.camera_url,
            self.host,
            self.conveyor_port,
        )
        return self

    def stop(self) -> None:
        """Stop every thread and close every socket (idempotent)."""
        self._stop.set()
        with self._frame_cond:
            self._frame_cond.notify_all()
        for server in self._servers.values():
            for c in list(server.clients):
                _close(c)
        for server in self._servers.values():
            if server.thread is not None:
                server.thread.join(timeout=5.0)
            server.sock.close()
        for t in self._threads:
            t.join(timeout=5.0)
        self._threads.clear()

    def __enter__(self) -> Emulator:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _accept(self, server: _Server) -> socket.socket | None:
        try:
            conn, _ = server.sock.accept()
        except TimeoutError:
            return None
        except OSError as exc:
            # Out of file descriptors (EMFILE) and the like fail at once: wait instead of
            # spinning, so the other ports keep their share of the CPU.
            log.warning("accept failed: %s", exc)
            self._stop.wait(0.1)
            return None
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        server.clients.add(conn)
        return conn

    def _spawn(self, target: Any, *args: Any) -> None:
        self._threads = [t for t in self._threads if t.is_alive()]
        t = threading.Thread(target=target, args=args, daemon=True)
        self._threads.append(t)
        t.start()

    # -- robot --------------------------------------------------------------------------------

    def _robot_loop(self) -> None:
        server = self._servers["robot"]
        while not self._stop.is_set():
            conn = self._accept(server)
            if conn is None:
                continue
            self.sessions += 1
            try:
                self._robot_session(conn)
            except (OSError, ConnectionError) as exc:
                # The module's ServeClient handler: a link error ends the session, and the
                # server goes back to accepting.
                log.info("robot client gone: %s", exc)
            finally:
                server.clients.discard(conn)
                _close(conn)

    def _robot_session(self, conn: socket.socket) -> None:
        """Serve one client as ``BothrowThrow.mod``'s ``Serve`` does, reply for reply."""
        lines = _ModuleLines(conn, rapid.MAX_LINE, self.idle_timeout, self._stop)
        greeted = False
        version = self.protocol
        dim = self.limits.context.dim + self.limits.action.dim
        while not self._stop.is_set():
            try:
                raw = lines.read()
            except TimeoutError:
                log.info("robot client silent for %.3g s: dropped", self.idle_timeout)
                return
            if raw is None:
                self._send(conn, "ERR line-too-long")
                continue
            text = raw.decode("latin-1")
            self.received.append(text)
            fields = text.split(" ") if text else []
            kind, n = (fields[0] if fields else ""), len(fields)
            if kind == "BYE" and n == 1:
                return
            if kind == "PING" and n == 2:
                token = _int_field(fields[1], 0)
                self._send(conn, "ERR bad-request" if token is None else f"PONG {token}")
            elif kind == "HELLO" and n == 2:
                asked = _int_field(fields[1], 0)
                if asked is None or not MIN_PROTOCOL_VERSION <= asked <= self.protocol:
                    self._send(conn, "ERR unsupported-version")
                    return
                greeted, version = True, asked
                self._send(conn, f"HELLO {asked} {self.name}")
            elif kind == "THROW" and not greeted:
                self._send(conn, "ERR no-hello")
            elif kind == "THROW" and n == 2 + dim and _int_field(fields[1], 1) is not None:
                seq = int(fields[1])
                why, values = self._check_throw(fields[2:])
                if why is not None:
                    self._send(conn, f"NAK {seq} {why}")
                elif not self._throw(conn, seq, values, version):
                    return
            else:
                self._send(conn, "ERR bad-request")

    def _send(self, conn: socket.socket, text: str | bytes) -> None:
        data = text if isinstance(text, bytes) else (text + "\n").encode("ascii")
        conn.settimeout(2.0)
        conn.sendall(data)

    def _check_throw(self, fields: list[str]) -> tuple[str | None, tuple[float, ...]]:
        """The module's ``CheckThrow`` and ``CellDataOk``: a NAK reason, or None and the values."""
        c, a = self.limits.context, self.limits.action
        names = c.names + a.names
        lower, upper = c.lower + a.lower, c.upper + a.upper
        values = []
        for name, f, lo, hi in zip(names, fields, lower, upper, strict=True):
            if len(f) > rapid.MAX_NUMBER or not _DECIMAL.fullmatch(f):
                return f"bad-number {name}", ()
            v = float(f)
            if not lo <= v <= hi:
                return f"bounds {name}", ()
            values.append(v)
        if self.faults.cell_data:
            return "cell-data", ()
        return None, tuple(values)

    def _throw(
        self, conn: socket.socket, seq: int, values: tuple[float, ...], version: int
    ) -> bool:
        """Serve one checked THROW; returns False when the connection is to be dropped."""
        f = self.faults
        if f.nak and self._fault_rng.random() < f.nak:
            self._send(conn, f"NAK {seq} fault-injected")
            return True
        if f.delay_ack:
            self._stop.wait(f.delay_ack)
        garbage = bool(f.garbage) and self._fault_rng.random() < f.garbage
        if garbage:
            noise = self._fault_rng.integers(0, 256, int(self._fault_rng.integers(1, 60)))
            self._send(conn, bytes(noise.astype(np.uint8)).replace(b"\n", b"?") + b"\n")
        else:
            self._send(conn, f"ACK {seq}")
        overrun = bool(f.overrun) and self._fault_rng.random() < f.overrun
        if overrun or self.move_time >= self.throw_timeout:
            # The module's throw timer fires before the release: the move is cleared, the
            # robot returns to pSafe with the gripper open, and nothing was thrown.
            self._stop.wait(self.throw_timeout)
            self.aborted += 1
            if not garbage:
                self._send(conn, f"FAIL {seq} timeout")
            return True
        dropped = bool(f.drop) and self._fault_rng.random() < f.drop
        d = self.limits.context.dim
        try:
            with self._sim_lock:
                s = values[0] if d == 1 else np.asarray(values[:d])
                outcome = self.sim.throw(s, np.asarray(values[d:]))
                self._scene_version += 1
                self._in_bucket += 1
                if self.empty_every and self._in_bucket >= self.empty_every:
                    self.sim.empty_bucket()
                    self._in_bucket = 0
        except Exception as exc:  # the simulator refused: the module's error handler
            log.warning("simulator failed throw %d: %s", seq, exc)
            if not (dropped or garbage):
                self._send(conn, f"FAIL {seq} safe-pose")
            return not dropped
        self._scene_changed()
        reported = not (dropped or garbage)
        self.throws.append(EmulatedThrow(seq, values, outcome, reported))
        if dropped:
            return False
        self._stop.wait(self.move_time)
        if not garbage:
            if version >= 2:
                cycle = getattr(outcome, "cycle_time", None) or self.move_time
                self._send(conn, f"DONE {seq} {format_number(cycle)}")
            else:
                self._send(conn, f"DONE {seq}")
        return True

    def empty_bucket(self) -> None:
        """Empty the simulated bucket (an operator emptying the real one)."""
        with self._sim_lock:
            self.sim.empty_bucket()
            self._scene_version += 1
        self._scene_changed()

    def _scene_changed(self) -> None:
        """Draw the bucket again now if a camera client watches, else on the next request."""
        camera = self._servers.get("camera")
        if camera is not None and camera.clients:
            self._render()
        else:
            self._stale = True

    # -- camera -------------------------------------------------------------------------------

    def _render(self) -> None:
        self._stale = False
        with self._sim_lock:
            if self.apron:
                base = self.sim.bucket_view(rng=self._cam_rng, apron=self.apron)
            else:
                base = self.sim.bucket_view(rng=self._cam_rng)
        self._base = np.asarray(base, dtype=np.float32)
        h, w = self._base.shape[:2]
        if self._bank is None or self._bank.shape[:2] != (h + 64, w + 64):
            bank_rng = np.random.default_rng(self.seed + 0xCA)
            self._bank = bank_rng.standard_normal((h + 64, w + 64, 3), dtype=np.float32)

    def _frame(self, t: float) -> bytes:
        base, bank = self._base, self._bank
        assert bank is not None
        h, w = base.shape[:2]
        oy, ox = (int(v) for v in self._cam_rng.integers(0, 64, 2))
        gain = 1.0 + self.drift * np.sin(2.0 * np.pi * t / self.drift_period)
        img = base * np.float32(gain) + bank[oy : oy + h, ox : ox + w] * np.float32(self.noise_std)
        ok, buf = cv2.imencode(
            ".jpg", np.clip(img, 0, 255).astype(np.uint8), [cv2.IMWRITE_JPEG_QUALITY, 92]
        )
        if not ok:  # pragma: no cover
            raise RuntimeError("JPEG encoding failed")
        return buf.tobytes()

    def _frame_loop(self) -> None:
        period = 1.0 / self.fps
        t0 = time.monotonic()
        next_t = t0
        while not self._stop.is_set():
            f = self.faults
            if not f.stall:
                jpeg = (
                    self._jpeg
                    if (f.freeze and self._jpeg is not None)
                    else self._frame(time.monotonic() - t0)
                )
                with self._frame_cond:
                    self._jpeg = jpeg
                    self._frame_no += 1
                    self._frame_cond.notify_all()
            next_t = max(next_t + period, time.monotonic() - period)  # no bursts after a lag
            self._stop.wait(max(next_t - time.monotonic(), 0.0))

    def _camera_loop(self) -> None:
        server = self._servers["camera"]
        while not self._stop.is_set():
            conn = self._accept(server)
            if conn is None:
                continue
            if self._stale:
                self._render()
            if len(server.clients) > MAX_CAMERA_CLIENTS:
                try:
                    conn.settimeout(0.5)
                    conn.sendall(b"HTTP/1.0 503 Service Unavailable\r\nContent-Length: 0\r\n\r\n")
                except OSError:
                    pass
                server.clients.discard(conn)
                _close(conn)
                continue
            self._spawn(self._camera_client, server, conn)

    def _camera_client(self, server: _Server, conn: socket.socket) -> None:
        try:
            link = LineSocket(conn, 8192)
            request = link.readline(2.0).decode("latin-1").split()
            while link.readline(2.0).strip():  # headers
                pass
            path = request[1] if len(request) >= 2 and request[0] == "GET" else ""
            if path.startswith("/bucket.mjpg"):
                conn.sendall(
                    b"HTTP/1.0 200 OK\r\nCache-Control: no-cache\r\nConnection: close\r\n"
                    b"Content-Type: multipart/x-mixed-replace; boundary=frame\r\n\r\n"
                )
                seen = 0
                while not self._stop.is_set():
                    with self._frame_cond:
                        while self._frame_no == seen and not self._stop.is_set():
                            self._frame_cond.wait(0.5)
                        seen, jpeg = self._frame_no, self._jpeg
                    if self._stop.is_set() or jpeg is None:
                        break
                    conn.settimeout(2.0)
                    conn.sendall(
                        b"--frame\r\nContent-Type: image/jpeg\r\nContent-Length: %d\r\n\r\n"
                        % len(jpeg)
                        + jpeg
                        + b"\r\n"
                    )
            elif path.startswith("/bucket.jpg"):
                with self._frame_cond:
                    jpeg = self._jpeg or b""
                conn.sendall(
                    b"HTTP/1.0 200 OK\r\nContent-Type: image/jpeg\r\nContent-Length: %d\r\n\r\n"
                    % len(jpeg)
                    + jpeg
                )
            else:
                conn.sendall(b"HTTP/1.0 404 Not Found\r\nContent-Length: 0\r\n\r\n")
        except (OSError, ConnectionError, TimeoutError, ProtocolError) as exc:
            log.debug("camera client gone: %s", exc)
        finally:
            server.clients.discard(conn)
            _close(conn)

    # -- conveyor -----------------------------------------------------------------------------

    def _conveyor_loop(self) -> None:
        server = self._servers["conveyor"]
        while not self._stop.is_set():
            conn = self._accept(server)
            if conn is not None and len(server.clients) > MAX_FEED_CLIENTS:
                log.info("conveyor listener refused: %d already", MAX_FEED_CLIENTS)
                server.clients.discard(conn)
                _close(conn)

    def _next_context(self) -> Any:
        if self._feed_sim is not None:
            return self._feed_sim.next_object()
        return self.limits.context.sample(self._feed_rng)

    def _feed_loop(self) -> None:
        server = self._servers["conveyor"]
        oid = 0
        next_t = time.monotonic() + self.object_period
        while not self._stop.wait(max(next_t - time.monotonic(), 0.0)):
            next_t += self.object_period
            if not server.clients:
                continue  # objects pass unseen while nobody listens
            oid += 1
            s = self._next_context()
            line = format_message(oid, s, time.time()).encode("ascii")
            self.published.append((oid, float(np.atleast_1d(s)[0])))
            for c in list(server.clients):
                try:
                    c.settimeout(1.0)
                    c.sendall(line)
                except OSError:
                    server.clients.discard(c)
                    _close(c)


def _close(sock: socket.socket) -> None:
    try:
        sock.shutdown(socket.SHUT_RDWR)
    except OSError:
        pass
    sock.close()


def _int_field(field: str, lo: int) -> int | None:
    """The module's ``IntField``: one to seven digits, in ``[lo, MAX_SEQ]``; else None."""
    if not 1 <= len(field) <= 7 or not field.isascii() or not field.isdigit():
        return None
    value = int(field)
    return value if lo <= value <= rapid.MAX_SEQ else None


class _ModuleLines:
    r"""The module's ``ReadLine``: what has arrived, split on the newline.

    A line longer than ``max_line`` characters before its newline (a ``\r`` counts) is
    discarded up to that newline and reported once, as None; its tail is never a command.
    ``timeout`` seconds without a byte raise :class:`TimeoutError` (``SocketReceive \Time``).
    """

    def __init__(
        self, sock: socket.socket, max_line: int, timeout: float, stop: threading.Event
    ) -> None:
        self.sock, self.max_line, self.timeout, self.stop = sock, max_line, timeout, stop
        self._buf = bytearray()
        self._discarding = False

    def read(self) -> bytes | None:
        idle = 0.0
        while True:
            nl = self._buf.find(b"\n")
            if nl >= 0:
                line = bytes(self._buf[:nl])
                del self._buf[: nl + 1]
                too_long, self._discarding = self._discarding or nl > self.max_line, False
                if too_long:
                    return None
                return line[:-1] if line.endswith(b"\r") else line
            if len(self._buf) > self.max_line:
                self._discarding = True
                self._buf.clear()
            if self.stop.is_set():
                raise ConnectionError("emulator stopping")
            step = min(0.1, self.timeout - idle)
            if step <= 0:
                raise TimeoutError(f"no byte within {self.timeout:.3g} s")
            self.sock.settimeout(step)
            try:
                chunk = self.sock.recv(4096)
            except TimeoutError:
                idle += step
                continue
            if not chunk:
                raise ConnectionError("connection closed by peer")
            self._buf += chunk
            idle = 0.0
