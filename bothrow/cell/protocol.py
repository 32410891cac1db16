r"""The robot line protocol: message types, formatting and strict parsing for both sides.

One message per line, ASCII, terminated by ``\n`` (a ``\r`` before it is accepted), at most
:data:`MAX_LINE` characters (a RAPID ``string`` holds 80). Fields are separated by single spaces.
Numbers are SI units (seconds, metres) written as plain decimals (``0.085000``); ``nan``,
``inf`` and anything else :func:`float` would accept but RAPID's ``StrToVal`` would not are
rejected. Sequence numbers are integers in ``[1, MAX_SEQ]`` (exact in RAPID's single-precision
``num``).

Client to robot (:class:`Request`)::

    HELLO <version>                       -> HELLO <version> <name>  |  ERR <reason>
    PING <token>                          -> PONG <token>
    THROW <seq> <s> <t> <y> <z>           -> ACK <seq>  |  NAK <seq> <reason>
                                             then DONE <seq> <cycle_s>  |  FAIL <seq> <reason>
    BYE                                   -> (the robot closes the connection)

Versions: the client asks for the newest it speaks (:data:`PROTOCOL_VERSION`, 2); a module
that speaks it answers ``HELLO 2 <name>``, one that does not answers ``ERR
unsupported-version`` and closes, and the client then connects again with ``HELLO 1``. In
version 2 ``DONE`` carries the throw's cycle time measured by the robot's clock, from the
trigger to the robot ready for the next pick, s; in version 1 ``DONE <seq>`` carries nothing
(no cycle time is logged, rather than a guess).

A line the robot cannot parse is answered ``ERR <reason>``. Both parsers raise
:class:`~bothrow.errors.ProtocolError` on anything malformed and never anything else.
"""

from __future__ import annotations

import math
import numbers
import re
from dataclasses import dataclass

from bothrow.cell import rapid
from bothrow.errors import ProtocolError

__all__ = [
    "MAX_LINE",
    "MAX_SEQ",
    "MIN_PROTOCOL_VERSION",
    "PROTOCOL_VERSION",
    "Reply",
    "Request",
    "format_number",
    "parse_reply",
    "parse_request",
]

#: Newest version spoken by this client and the shipped RAPID module.
PROTOCOL_VERSION = rapid.PROTOCOL_VERSION
#: Oldest version they still speak.
MIN_PROTOCOL_VERSION = rapid.MIN_PROTOCOL_VERSION
#: Longest line, newline excluded (RAPID strings hold 80 characters).
MAX_LINE = rapid.MAX_LINE
#: Largest sequence number (integers up to 2**23 are exact in RAPID's ``num``).
MAX_SEQ = rapid.MAX_SEQ
#: Most values a THROW may carry (context and action together).
MAX_VALUES = 8

_NUMBER = re.compile(r"[+-]?(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][+-]?\d{1,2})?")
_INT = re.compile(r"\d{1,7}")
_REASON = re.compile(r"[!-~][ -~]*")

REQUEST_KINDS = ("HELLO", "PING", "THROW", "BYE")
REPLY_KINDS = ("HELLO", "PONG", "ACK", "NAK", "DONE", "FAIL", "ERR")


@dataclass(frozen=True)
class Request:
    """A message from the client to the robot.

    Args:
        kind: One of ``HELLO``, ``PING``, ``THROW``, ``BYE``.
        seq: The THROW sequence number, the PING token or the HELLO version (0 for ``BYE``).
        values: THROW only: context then action values, SI units.
    """

    kind: str
    seq: int = 0
    values: tuple[float, ...] = ()

    def line(self) -> str:
        """The message as one line, newline included.

        Raises:
            ProtocolError: If the message cannot be written within the protocol's limits.
        """
        if self.kind not in REQUEST_KINDS:
            raise ProtocolError(f"unknown request kind {self.kind!r}")
        if self.kind == "BYE":
            text = "BYE"
        elif self.kind == "THROW":
            if not 1 <= len(self.values) <= MAX_VALUES:
                raise ProtocolError(f"THROW carries 1..{MAX_VALUES} values, not {self.values!r}")
            nums = " ".join(format_number(v) for v in self.values)
            text = f"THROW {_check_seq(self.seq)} {nums}"
        else:
            text = f"{self.kind} {_check_int(self.seq)}"
        return _finish(text)


@dataclass(frozen=True)
class Reply:
    """A message from the robot to the client.

    Args:
        kind: One of ``HELLO``, ``PONG``, ``ACK``, ``NAK``, ``DONE``, ``FAIL``, ``ERR``.
        seq: Sequence number (ACK/NAK/DONE/FAIL), token (PONG), version (HELLO); 0 for ERR.
        text: The reason (NAK/FAIL/ERR) or the robot's name (HELLO).
        value: DONE only (protocol 2): the throw's cycle time, s; None in protocol 1.
    """

    kind: str
    seq: int = 0
    text: str = ""
    value: float | None = None

    def line(self) -> str:
        """The message as one line, newline included.

        Raises:
            ProtocolError: If a field breaks the protocol's rules.
        """
        if self.kind not in REPLY_KINDS:
            raise ProtocolError(f"unknown reply kind {self.kind!r}")
        if self.kind in ("NAK", "FAIL", "ERR", "HELLO") and not _REASON.fullmatch(self.text):
            raise ProtocolError(f"{self.kind} needs printable ASCII text, got {self.text!r}")
        if self.kind == "ERR":
            return _finish(f"ERR {self.text}")
        if self.kind in ("ACK", "NAK", "DONE", "FAIL"):
            head = f"{self.kind} {_check_seq(self.seq)}"
        else:
            head = f"{self.kind} {_check_int(self.seq)}"
        if self.value is not None:
            if self.kind != "DONE":
                raise ProtocolError(f"{self.kind} carries no value, got {self.value!r}")
            return _finish(f"{head} {format_number(self.value)}")
        return _finish(f"{head} {self.text}" if self.kind in ("NAK", "FAIL", "HELLO") else head)


def format_number(value: float) -> str:
    """Write a finite number as the protocol does: fixed point, six decimals.

    Raises:
        ProtocolError: If ``value`` is not a finite number.

    Example:
        >>> format_number(0.085)
        '0.085000'
    """
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ProtocolError(f"{value!r} is not a number")
    value = float(value)
    if not math.isfinite(value):
        raise ProtocolError(f"{value!r} is not finite")
    text = f"{value:.6f}"
    return "0.000000" if text == "-0.000000" else text


def _check_seq(seq: int) -> int:
    if isinstance(seq, bool) or not isinstance(seq, int) or not 1 <= seq <= MAX_SEQ:
        raise ProtocolError(f"sequence number {seq!r} is not an integer in [1, {MAX_SEQ}]")
    return seq


def _check_int(value: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= MAX_SEQ:
        raise ProtocolError(f"field {value!r} is not an integer in [0, {MAX_SEQ}]")
    return value


def _finish(text: str) -> str:
    if len(text) > MAX_LINE:
        raise ProtocolError(f"line of {len(text)} characters exceeds {MAX_LINE}: {text[:40]!r}...")
    return text + "\n"


def _split(line: str | bytes) -> list[str]:
    if isinstance(line, bytes):
        try:
            line = line.decode("ascii")
        except UnicodeDecodeError as exc:
            raise ProtocolError(f"line {line[:40]!r} is not ASCII") from exc
    if line.endswith("\n"):
        line = line[:-1]
    if line.endswith("\r"):
        line = line[:-1]
    if len(line) > MAX_LINE:
        raise ProtocolError(f"line of {len(line)} characters exceeds {MAX_LINE}: {line[:40]!r}...")
    if not line or not all(" " <= c <= "~" for c in line):
        raise ProtocolError(f"line {line!r} is empty or holds non-printable characters")
    parts = line.split(" ")
    if "" in parts:
        raise ProtocolError(f"line {line!r} has empty fields (fields take single spaces)")
    return parts


def _int_field(field: str, line: list[str], what: str) -> int:
    if not _INT.fullmatch(field) or int(field) > MAX_SEQ:
        raise ProtocolError(
            f"{what} {field!r} in {' '.join(line)!r} is not an integer in [0, {MAX_SEQ}]"
        )
    return int(field)


def _seq_field(field: str, line: list[str]) -> int:
    seq = _int_field(field, line, "sequence number")
    if not 1 <= seq <= MAX_SEQ:
        raise ProtocolError(f"sequence number {seq} in {' '.join(line)!r} not in [1, {MAX_SEQ}]")
    return seq


def _number_field(field: str, line: list[str]) -> float:
    if not _NUMBER.fullmatch(field):
        raise ProtocolError(f"value {field!r} in {' '.join(line)!r} is not a decimal number")
    value = float(field)
    if not math.isfinite(value):
        raise ProtocolError(f"value {field!r} in {' '.join(line)!r} is not finite")
    return value


def parse_request(line: str | bytes) -> Request:
    r"""Parse a line the robot received (the robot's side of the protocol).

    Args:
        line: One line, with or without its newline.

    Returns:
        The request. A THROW's values are only checked to be finite numbers; bounds are the
        robot's business.

    Raises:
        ProtocolError: For anything that is not a well-formed request.

    Example:
        >>> parse_request("THROW 7 0.1 0.085 0.07 0.06\n").values
        (0.1, 0.085, 0.07, 0.06)
    """
    parts = _split(line)
    kind, args = parts[0], parts[1:]
    if kind == "BYE" and not args:
        return Request("BYE")
    if kind in ("HELLO", "PING") and len(args) == 1:
        return Request(kind, _int_field(args[0], parts, "field"))
    if kind == "THROW" and 2 <= len(args) <= MAX_VALUES + 1:
        seq = _seq_field(args[0], parts)
        return Request("THROW", seq, tuple(_number_field(f, parts) for f in args[1:]))
    raise ProtocolError(f"not a request: {' '.join(parts)[:60]!r}")


def parse_reply(line: str | bytes) -> Reply:
    r"""Parse a line the client received (the client's side of the protocol).

    Raises:
        ProtocolError: For anything that is not a well-formed reply.

    Example:
        >>> parse_reply("NAK 7 bounds t\n")
        Reply(kind='NAK', seq=7, text='bounds t', value=None)
        >>> parse_reply("DONE 7 0.412000").value
        0.412
    """
    parts = _split(line)
    kind, args = parts[0], parts[1:]
    if kind in ("ACK", "DONE") and len(args) == 1:
        return Reply(kind, _seq_field(args[0], parts))
    if kind == "DONE" and len(args) == 2:
        return Reply(kind, _seq_field(args[0], parts), value=_number_field(args[1], parts))
    if kind == "PONG" and len(args) == 1:
        return Reply(kind, _int_field(args[0], parts, "token"))
    if kind in ("NAK", "FAIL") and len(args) >= 2:
        return Reply(kind, _seq_field(args[0], parts), " ".join(args[1:]))
    if kind == "HELLO" and len(args) >= 2:
        return Reply(kind, _int_field(args[0], parts, "version"), " ".join(args[1:]))
    if kind == "ERR" and args:
        return Reply(kind, 0, " ".join(args))
    raise ProtocolError(f"not a reply: {' '.join(parts)[:60]!r}")
