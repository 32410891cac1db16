"""Small socket helpers shared by the robot client, the conveyor feed and the emulator."""

from __future__ import annotations

import ipaddress
import socket
import time

from bothrow.errors import InvalidInput, ProtocolError

__all__ = ["LineSocket", "check_port", "is_loopback"]


class LineSocket:
    """Read newline-terminated lines from a connected socket with a bounded buffer.

    Args:
        sock: A connected socket; its time-out is managed here.
        max_line: Longest line accepted, in bytes, newline included; a longer one raises.
    """

    def __init__(self, sock: socket.socket, max_line: int = 256) -> None:
        self.sock = sock
        self.max_line = max_line
        self._buf = bytearray()

    def readline(self, timeout: float | None) -> bytes:
        """The next line (newline stripped).

        Args:
            timeout: Seconds to wait for a whole line (None: forever).

        Raises:
            TimeoutError: If no whole line arrived in time.
            ConnectionError: If the peer closed the connection.
            ProtocolError: If a line exceeds ``max_line`` bytes.
        """
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            nl = self._buf.find(b"\n")
            if nl >= 0:
                line = bytes(self._buf[:nl])
                del self._buf[: nl + 1]
                if len(line) + 1 > self.max_line:
                    raise ProtocolError(f"line of {len(line) + 1} bytes exceeds {self.max_line}")
                return line
            if len(self._buf) >= self.max_line:
                head = bytes(self._buf[:40])
                self._buf.clear()
                raise ProtocolError(f"no newline within {self.max_line} bytes: {head!r}...")
            if deadline is None:
                self.sock.settimeout(None)
            else:
                left = deadline - time.monotonic()
                if left <= 0:
                    raise TimeoutError(f"no complete line within {timeout:.3g} s")
                self.sock.settimeout(left)
            try:
                chunk = self.sock.recv(4096)
            except TimeoutError as exc:
                raise TimeoutError(f"no complete line within {timeout:.3g} s") from exc
            if not chunk:
                raise ConnectionError("connection closed by peer")
            self._buf += chunk

    def send(self, data: str | bytes, timeout: float = 2.0) -> None:
        """Send all of ``data`` (a ``str`` is ASCII-encoded) within ``timeout`` seconds."""
        self.sock.settimeout(timeout)
        self.sock.sendall(data.encode("ascii") if isinstance(data, str) else data)

    def close(self) -> None:
        """Close the socket (never raises)."""
        try:
            self.sock.shutdown(socket.SHUT_RDWR)
        except OSError:
            pass
        self.sock.close()


def is_loopback(host: str) -> bool:
    """Whether ``host`` names the loopback interface only."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def check_port(port: object, what: str = "port") -> int:
    """Validate a TCP/UDP port number (0 asks the system for a free one).

    Raises:
        InvalidInput: If ``port`` is not an integer in [0, 65535].
    """
    if isinstance(port, bool) or not isinstance(port, int) or not 0 <= port <= 65535:
        raise InvalidInput(f"{what} {port!r} is not an integer in [0, 65535]")
    return port
