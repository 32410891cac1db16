"""The shipped RAPID module: its constants, its grammar, and the pitfalls it must avoid."""

from __future__ import annotations

import re
import warnings

import pytest

from bothrow.cell import protocol, rapid
from bothrow.cell.emulator import Emulator
from bothrow.cell.robot import AbbRobot
from bothrow.space import paper_space
from sims.motion import ThrowMove


def _rapidchecker(text: str) -> list:
    """rapidchecker's findings on ``text``; its pyparsing calls use deprecated names."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        from rapidchecker.cli import check_file

        return check_file(text)


def _module() -> str:
    return rapid.module_path().read_text()


def _code() -> str:
    """The module without its comment lines (RAPID comments start with ``!``)."""
    return "\n".join(ln for ln in _module().splitlines() if not ln.lstrip().startswith("!"))


def _const(text: str, name: str) -> float:
    """A ``CONST num NAME := value;`` of the module, parsed independently of bothrow.cell.rapid."""
    m = re.search(rf"^\s*CONST num {name} := ([-+0-9.E]+);", text, re.MULTILINE)
    assert m, f"CONST num {name} not found in the module"
    return float(m.group(1))


def _routine(text: str, kind: str, name: str) -> str:
    m = re.search(rf"^\s*{kind} (?:\w+ )?{name}\b.*?^\s*END{kind}", text, re.MULTILINE | re.DOTALL)
    assert m, f"{kind} {name} not found"
    return m.group(0)


@pytest.mark.parametrize(
    ("name", "value"),
    [
        ("PROTOCOL_VERSION", rapid.PROTOCOL_VERSION),
        ("MIN_PROTOCOL_VERSION", rapid.MIN_PROTOCOL_VERSION),
        ("IDLE_TIMEOUT", rapid.IDLE_TIMEOUT),
        ("THROW_TIMEOUT", rapid.THROW_TIMEOUT),
        ("MAX_LINE", rapid.MAX_LINE),
        ("MAX_NUMBER", rapid.MAX_NUMBER),
        ("MAX_SEQ", rapid.MAX_SEQ),
        ("MOVE_LATENCY", rapid.MOVE_LATENCY),
    ]
    + [(f"{n.upper()}_MIN", rapid.BOUNDS[n][0]) for n in rapid.NAMES]
    + [(f"{n.upper()}_MAX", rapid.BOUNDS[n][1]) for n in rapid.NAMES],
)
def test_python_constants_equal_the_modules(name, value):
    assert _const(_module(), name) == value


def test_client_emulator_and_protocol_read_the_same_constants():
    space = paper_space()
    names = space.context.names + space.action.names
    assert names == rapid.NAMES
    lower = space.context.lower + space.action.lower
    upper = space.context.upper + space.action.upper
    assert {n: (lo, hi) for n, lo, hi in zip(names, lower, upper, strict=True)} == rapid.BOUNDS
    assert protocol.MAX_LINE == rapid.MAX_LINE and protocol.MAX_SEQ == rapid.MAX_SEQ
    assert protocol.PROTOCOL_VERSION == rapid.PROTOCOL_VERSION
    emu = Emulator("projectile")
    assert emu.idle_timeout == rapid.IDLE_TIMEOUT and emu.throw_timeout == rapid.THROW_TIMEOUT
    robot = AbbRobot("127.0.0.1", 1)
    # The client outwaits the module's throw time-out (its FAIL comes after the safe pose)
    # and pings well within the module's idle time-out.
    assert robot.done_timeout > rapid.THROW_TIMEOUT
    assert robot.keepalive and robot.heartbeat <= rapid.IDLE_TIMEOUT / 3
    # t counts from a trigger MOVE_LATENCY before the move, as in the simulators.
    assert ThrowMove().latency == rapid.MOVE_LATENCY
    # A THROW as the client writes it fits the module's line and number limits.
    line = protocol.Request("THROW", protocol.MAX_SEQ, (-0.2, 0.11, 0.1, 0.09)).line()
    assert len(line) - 1 <= rapid.MAX_LINE
    assert all(len(f) <= rapid.MAX_NUMBER for f in line.split()[2:])


def test_rapidchecker_passes():
    assert _rapidchecker(_module()) == []


def test_rapidchecker_is_not_vacuous():
    broken = _module().replace("    IF NOT listening THEN", "    if NOT listening THEN", 1)
    assert broken != _module()
    assert _rapidchecker(broken)


def test_module_sends_every_reply_the_protocol_and_emulator_know():
    text = _module()
    for kind in ("HELLO ", "PONG ", "ACK ", "NAK ", "DONE ", "FAIL ", "ERR "):
        assert f'"{kind}' in text, kind
    for reply in (
        "ERR line-too-long",
        "ERR no-hello",
        "ERR bad-request",
        "ERR unsupported-version",
    ):
        assert f'"{reply}"' in text, reply
    for reason in ('"bad-number "', '"bounds "', '"cell-data"', '"timeout"', '"safe-pose"'):
        assert reason in text, reason
    assert text.count("MODULE") == 2 and text.strip().endswith("ENDMODULE")


def test_link_errors_return_to_accept_instead_of_retrying():
    text = _code()
    assert "RETRY" not in text
    handler = _routine(text, "PROC", "ServeClient").split("ERROR", 1)[1]
    assert "ERR_SOCK_CLOSED" in handler and "ERR_SOCK_TIMEOUT" in handler
    assert "RETURN;" in handler
    main = _routine(text, "PROC", "main")
    assert re.search(r"WHILE TRUE DO.*ServeClient;.*ENDWHILE", main, re.DOTALL)
    assert "SocketAccept" in _routine(text, "PROC", "ServeClient").split("ERROR", 1)[0]


def test_throw_timeout_is_recovered_in_the_moving_routine_not_raised_in_the_trap():
    text = _code()
    trap = _routine(text, "TRAP", "TrapThrowTimeout")
    assert "RAISE" not in trap and "ProcerrRecovery" in trap
    body, handler = _routine(text, "PROC", "DoThrow").split("ERROR", 1)
    assert "ERR_PATH_STOP" in handler and '"timeout"' in handler and "SafePose;" in handler
    assert "TriggL" in body and "TriggEquip" in body and "\\SDelay" not in text


def test_module_reads_what_arrived_and_avoids_rapid_pitfalls():
    text = _code()
    assert "ReadNoOfBytes" not in text
    # A FOR whose end is below its start counts down in RAPID: only fixed ranges are left.
    for m in re.finditer(r"FOR \w+ FROM (\S+) TO (\S+) DO", text):
        assert m.groups() == ("1", "4"), m.group(0)
    # No variable shadows a RAPID instruction (Stop).
    assert not re.search(r"VAR \w+ stop\b", text, re.IGNORECASE)
    # Range tests are written "inside", so a NaN fails them.
    assert re.search(r"IF NOT \(vals\{i\} >= lo\{i\} AND vals\{i\} <= hi\{i\}\)", text)
    # THROW needs the handshake; the cell data are checked at start and before each throw.
    assert "greeted" in _routine(text, "PROC", "Serve")
    assert "CellDataOk()" in _routine(text, "PROC", "main")
    assert "CellDataOk()" in _routine(text, "PROC", "Serve")
