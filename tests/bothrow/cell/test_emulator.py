"""The emulator serves the RAPID module's state machine: each failure gets the module's reply."""

from __future__ import annotations

import socket
import time

import pytest

from bothrow.cell import rapid
from bothrow.cell.emulator import Emulator, Faults
from bothrow.cell.robot import AbbRobot, ThrowFailed, ThrowRejected
from bothrow.errors import InvalidInput

GOOD = "0.050000 0.085000 0.070000 0.060000"


class _Raw:
    """A bare TCP client speaking lines to the emulator's robot port."""

    def __init__(self, emu: Emulator) -> None:
        self.sock = socket.create_connection(("127.0.0.1", emu.robot_port), timeout=10.0)
        self.buf = b""

    def send(self, data: str | bytes) -> None:
        self.sock.sendall(data.encode("ascii") if isinstance(data, str) else data)

    def reply(self) -> str:
        while b"\n" not in self.buf:
            chunk = self.sock.recv(4096)
            if not chunk:
                return "<closed>"
            self.buf += chunk
        line, _, self.buf = self.buf.partition(b"\n")
        return line.decode("ascii")

    def ask(self, *lines: str) -> list[str]:
        out = []
        for line in lines:
            self.send(line + "\n")
            out.append(self.reply())
        return out

    def close(self) -> None:
        self.sock.close()


@pytest.fixture
def raw(emulator):
    client = _Raw(emulator)
    yield client
    client.close()


def test_throw_before_hello_is_refused_and_nothing_moves(emulator, raw):
    assert raw.ask(f"THROW 1 {GOOD}") == ["ERR no-hello"]
    assert raw.ask("PING 4", "HELLO 1") == ["PONG 4", "HELLO 1 bothrow-emulator"]
    assert raw.ask(f"THROW 2 {GOOD}") == ["ACK 2"] and raw.reply() == "DONE 2"
    assert [t.seq for t in emulator.throws] == [2]


def test_short_lines_are_answered_at_once(raw):
    # The module reads what has arrived: a 7-byte HELLO needs no further bytes.
    raw.send("HELLO 1\n")
    assert raw.reply() == "HELLO 1 bothrow-emulator"
    raw.send("PI")
    raw.send("NG 9\r\n")  # split across packets, CRLF
    assert raw.reply() == "PONG 9"


@pytest.mark.parametrize(
    "chunks",
    [
        ["X" * 81 + f" THROW 1 {GOOD}\n"],
        ["X" * 60, "Y" * 60, f" THROW 1 {GOOD}\n"],
        ["X" * 400, f"THROW 1 {GOOD}\n"],
        ["P" * rapid.MAX_LINE + "\r\n"],  # the CR counts
    ],
    ids=["one-packet", "three-packets", "no-newline-for-400-bytes", "80-plus-cr"],
)
def test_over_long_line_is_discarded_to_its_newline(emulator, raw, chunks):
    raw.ask("HELLO 1")
    for chunk in chunks:
        raw.send(chunk)
    assert raw.reply() == "ERR line-too-long"
    # The tail was not executed: the next reply answers the next line.
    assert raw.ask("PING 3") == ["PONG 3"]
    assert len(emulator.throws) == 0


def test_line_of_exactly_max_line_is_a_line(raw):
    line = "PING " + "0" * (rapid.MAX_LINE - 5)
    assert len(line) == rapid.MAX_LINE
    assert raw.ask(line) == ["ERR bad-request"]  # a line, parsed: the token has 75 digits


@pytest.mark.parametrize(
    ("values", "reply"),
    [
        ("nan 0.085 0.07 0.06", "NAK 1 bad-number s"),
        ("0.0 inf 0.07 0.06", "NAK 1 bad-number t"),
        ("0.0 1E99 0.07 0.06", "NAK 1 bad-number t"),
        ("0.0 0.085 8.5e-2 0.06", "NAK 1 bad-number y"),
        ("0.0 0.085 0.07 0.0600000000001", "NAK 1 bad-number z"),
        ("0.0 0.085 0.07 --1", "NAK 1 bad-number z"),
        ("0.0 0.085 1.2.3 0.06", "NAK 1 bad-number y"),
        ("0.0 0.2 0.07 0.06", "NAK 1 bounds t"),
        ("-0.200001 0.085 0.07 0.06", "NAK 1 bounds s"),
        ("0.0 0.085 0.07", "ERR bad-request"),
        ("0.0 0.085 0.07 0.06 0.1", "ERR bad-request"),
    ],
    ids=lambda v: v.replace(" ", "_"),
)
def test_bad_values_get_the_modules_reply_and_nothing_moves(emulator, raw, values, reply):
    raw.ask("HELLO 1")
    assert raw.ask(f"THROW 1 {values}") == [reply]
    assert len(emulator.throws) == 0


@pytest.mark.parametrize(
    ("line", "reply"),
    [
        ("THROW 0 " + GOOD, "ERR bad-request"),
        ("THROW 8388608 " + GOOD, "ERR bad-request"),
        ("THROW  1 " + GOOD, "ERR bad-request"),
        ("PING -1", "ERR bad-request"),
        ("PING", "ERR bad-request"),
        ("BYE now", "ERR bad-request"),
        ("", "ERR bad-request"),
        ("hello 1", "ERR bad-request"),
    ],
    ids=[
        "seq-0",
        "seq-too-big",
        "double-space",
        "negative-token",
        "ping-alone",
        "bye-arg",
        "empty",
        "lower-case",
    ],
)
def test_malformed_requests_are_bad_requests(raw, line, reply):
    raw.ask("HELLO 1")
    assert raw.ask(line) == [reply]
    assert raw.ask("PING 1") == ["PONG 1"]


def test_wrong_version_is_refused_and_the_server_accepts_again(emulator, raw):
    assert raw.ask("HELLO 3") == ["ERR unsupported-version"]
    assert raw.reply() == "<closed>"
    again = _Raw(emulator)
    assert again.ask("HELLO 1") == ["HELLO 1 bothrow-emulator"]
    again.close()


def test_client_drop_without_bye_returns_to_accept(emulator):
    first = _Raw(emulator)
    first.ask("HELLO 1")
    first.send("THRO")  # half a line, then the link breaks
    first.close()
    second = _Raw(emulator)
    assert second.ask("HELLO 1", f"THROW 5 {GOOD}") == ["HELLO 1 bothrow-emulator", "ACK 5"]
    assert second.reply() == "DONE 5"
    second.close()
    assert emulator.sessions == 2 and [t.seq for t in emulator.throws] == [5]


def test_silent_client_is_dropped_and_the_next_one_served():
    with Emulator("projectile", seed=0, move_time=0.0, fps=2.0, idle_timeout=0.3) as emu:
        quiet = _Raw(emu)
        quiet.ask("HELLO 1")
        assert quiet.reply() == "<closed>"  # blocks until the idle time-out closes the link
        quiet.close()
        nxt = _Raw(emu)
        assert nxt.ask("HELLO 1") == ["HELLO 1 bothrow-emulator"]
        nxt.close()


def test_throw_timeout_is_a_fail_reply_and_the_session_goes_on():
    with Emulator("projectile", seed=0, move_time=0.0, fps=2.0, throw_timeout=0.2) as emu:
        raw = _Raw(emu)
        raw.ask("HELLO 1")
        emu.faults.overrun = 1.0
        assert raw.ask(f"THROW 1 {GOOD}") == ["ACK 1"]
        assert raw.reply() == "FAIL 1 timeout"
        assert raw.ask("PING 2") == ["PONG 2"]
        raw.close()
        assert emu.aborted == 1 and len(emu.throws) == 0
        with AbbRobot("127.0.0.1", emu.robot_port, done_timeout=3.0) as robot:
            with pytest.raises(ThrowFailed, match="timeout") as err:
                robot.throw(0.05, [0.085, 0.07, 0.06])
            assert err.value.seq == 1
            emu.faults.overrun = 0.0
            robot.throw(0.05, [0.085, 0.07, 0.06])
        assert len(emu.throws) == 1 and emu.sessions == 2


def test_changed_cell_data_refuses_every_throw(emulator, raw):
    emulator.faults.cell_data = True
    raw.ask("HELLO 1")
    assert raw.ask(f"THROW 1 {GOOD}") == ["NAK 1 cell-data"]
    raw.send("BYE\n")  # one client at a time, as the module serves them
    assert raw.reply() == "<closed>"
    with AbbRobot("127.0.0.1", emulator.robot_port) as robot:
        with pytest.raises(ThrowRejected, match="cell-data"):
            robot.throw(0.05, [0.085, 0.07, 0.06])
    assert len(emulator.throws) == 0


@pytest.mark.parametrize("keepalive", [True, False], ids=["keepalive", "no-keepalive"])
def test_idle_client_keeps_its_link_only_with_keepalive(keepalive):
    with Emulator("projectile", seed=0, move_time=0.0, fps=2.0, idle_timeout=0.5) as emu:
        with AbbRobot("127.0.0.1", emu.robot_port, heartbeat=0.05, keepalive=keepalive) as robot:
            robot.connect()
            time.sleep(2.0)  # four idle time-outs with nothing to throw
            robot.throw(0.05, [0.085, 0.07, 0.06])  # the pre-throw ping reconnects if needed
        assert emu.sessions == (1 if keepalive else 2)
        assert len(emu.throws) == 1


def test_fault_words_include_the_module_faults():
    assert Faults.parse(["overrun:0.5", "cell-data"]) == Faults(overrun=0.5, cell_data=True)


@pytest.mark.parametrize(
    ("apron", "match"), [(2.0, "apron=2.0 must be"), (True, "apron=True"), (0.02, "cannot show")]
)
def test_a_bad_apron_is_refused_at_construction(apron, match):
    with pytest.raises(InvalidInput, match=match):
        Emulator("projectile", apron=apron)


def test_protocol_2_done_carries_the_simulated_cycle_time(emulator, raw):
    assert raw.ask("HELLO 2") == ["HELLO 2 bothrow-emulator"]
    assert raw.ask(f"THROW 3 {GOOD}") == ["ACK 3"]
    kind, seq, cycle = raw.reply().split(" ")
    assert (kind, seq) == ("DONE", "3")
    expected = emulator.throws[-1].outcome.cycle_time
    assert expected is not None and float(cycle) == pytest.approx(expected, abs=1e-6)


def test_protocol_1_client_gets_done_without_a_cycle_time(emulator, raw):
    assert raw.ask("HELLO 1", f"THROW 1 {GOOD}") == ["HELLO 1 bothrow-emulator", "ACK 1"]
    assert raw.reply() == "DONE 1"


@pytest.mark.parametrize(("module", "has_cycle"), [(1, False), (2, True)], ids=["v1", "v2"])
def test_client_negotiates_the_modules_version(module, has_cycle):
    emu = Emulator("projectile", seed=0, move_time=0.0, fps=5.0, protocol=module)
    emu.start()
    try:
        with AbbRobot("127.0.0.1", emu.robot_port, keepalive=False) as robot:
            report = robot.throw(0.05, [0.085, 0.07, 0.06])
            assert robot.protocol_version == module
        expected = emu.throws[-1].outcome.cycle_time
        if has_cycle:
            assert report.cycle_seconds == pytest.approx(expected, abs=1e-6)
        else:
            assert report.cycle_seconds is None
        # The old module refused the newer greeting once; the client then spoke version 1.
        assert emu.received.count("HELLO 2") == 1
    finally:
        emu.stop()


def test_a_protocol_outside_the_supported_range_is_refused():
    with pytest.raises(InvalidInput, match="protocol=3"):
        Emulator("projectile", protocol=3)
