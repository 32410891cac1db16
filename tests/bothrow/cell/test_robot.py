from __future__ import annotations

import math
import socket
import threading

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bothrow.cell.emulator import Emulator, Faults
from bothrow.cell.protocol import parse_request
from bothrow.cell.robot import (
    AbbRobot,
    RobotError,
    RobotUnavailable,
    ThrowFailed,
    ThrowGarbled,
    ThrowRejected,
    ThrowUnconfirmed,
)
from bothrow.errors import HardwareError, InvalidInput, ProtocolError
from bothrow.space import paper_space

SPACE = paper_space()
GOOD = (0.05, [0.085, 0.07, 0.06])


def _robot(emu: Emulator, **kw) -> AbbRobot:
    kw = {
        "connect_timeout": 3.0,
        "ack_timeout": 2.0,
        "done_timeout": 3.0,
        "retries": 3,
        "backoff": 0.02,
        **kw,
    }
    return AbbRobot("127.0.0.1", emu.robot_port, **kw)


def _throws(emu):
    return [line for line in emu.received if line.startswith("THROW")]


def test_throw_is_acknowledged_done_and_matches_the_simulator(emulator):
    with _robot(emulator) as robot:
        report = robot.throw(*GOOD)
        assert robot.robot_name == "bothrow-emulator"
        assert report.values == (0.05, 0.085, 0.07, 0.06)
        assert report.done_seconds >= report.ack_seconds > 0
        assert robot.ping() > 0
    (done,) = emulator.throws
    assert done.reported and done.seq == report.seq and done.values == report.values


def test_invalid_actions_raise_and_send_nothing(emulator):
    with _robot(emulator) as robot:
        robot.throw(*GOOD)
        for context, action in [
            (0.05, [0.2, 0.07, 0.06]),
            (0.05, [math.nan, 0.07, 0.06]),
            (0.05, [0.08, math.inf, 0.06]),
            (0.05, [0.08, 0.07]),
            (0.05, "0.08 0.07 0.06"),
            (0.05, [0.08, 0.07, None]),
            (0.5, [0.08, 0.07, 0.06]),
            (math.nan, [0.08, 0.07, 0.06]),
        ]:
            with pytest.raises(InvalidInput):
                robot.throw(context, action)
    assert len(_throws(emulator)) == 1


def test_robot_refuses_out_of_bounds_on_its_own_side():
    # A client whose space is wider than the robot's bounds: the robot's own check NAKs.
    from bothrow.space import ActionSpace, Space

    wide = Space(
        SPACE.context,
        ActionSpace(("t", "y", "z"), (0.0, 0.0, 0.0), (1.0, 1.0, 1.0), ("s", "m", "m")),
    )
    with Emulator("projectile", seed=0, move_time=0.0, fps=2.0) as emu:
        with _robot(emu, space=wide) as robot:
            with pytest.raises(ThrowRejected, match="bounds t") as err:
                robot.throw(0.0, [0.5, 0.07, 0.06])
            assert err.value.executed is False
            robot.throw(*GOOD)  # the link survives a NAK
        assert len(emu.throws) == 1


_floats = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(-1.0, 1.0),
    st.sampled_from([0.06, 0.11, 0.04, 0.10, 0.09, 0.1100001, 0.0599999, -0.2, 0.2, 0.2000001]),
)
_valid = st.tuples(st.floats(0.06, 0.11), st.floats(0.04, 0.10), st.floats(0.04, 0.09))
_eps = 1e-6
_near = st.tuples(
    st.floats(0.06 - _eps, 0.11 + _eps),
    st.floats(0.04 - _eps, 0.10 + _eps),
    st.floats(0.04 - _eps, 0.09 + _eps),
)
_actions = st.one_of(
    _valid,
    _near,
    st.lists(_floats, min_size=3, max_size=3),
    st.lists(_floats, max_size=5),
    st.tuples(st.text(max_size=5), _floats, _floats),
    st.none(),
)


@pytest.fixture(scope="module")
def tally():
    counts = {"cases": 0, "sent": 0}
    yield counts
    print(f"\nbounds property: {counts['cases']} throw attempts, {counts['sent']} valid and sent")


def _property_run(emulator, data, tally):
    sent = 0
    tally["cases"] += len(data)
    with _robot(emulator) as robot:
        for context, action in data:
            try:
                robot.throw(context, action)
                sent += 1
            except InvalidInput:
                pass
    lines = _throws(emulator)
    assert len(lines) == sent == len(emulator.throws)
    lo = np.array(SPACE.context.lower + SPACE.action.lower)
    hi = np.array(SPACE.context.upper + SPACE.action.upper)
    for line in lines:  # what arrived on the emulator's side of the socket
        values = np.array(parse_request(line).values)
        assert values.shape == (4,) and np.all(np.isfinite(values))
        assert np.all(values >= lo) and np.all(values <= hi), line
    tally["sent"] += sent
    return sent


_throw_batches = st.lists(
    st.tuples(
        st.one_of(_floats, st.floats(-0.2, 0.2), st.floats(-0.2 - _eps, 0.2 + _eps)), _actions
    ),
    min_size=1,
    max_size=10,
)


@settings(
    max_examples=100,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.function_scoped_fixture],
)
@given(_throw_batches)
def test_nothing_out_of_bounds_ever_leaves_the_client(emulator, tally, data):
    emulator.received.clear()
    emulator.throws.clear()
    _property_run(emulator, data, tally)


@pytest.mark.slow
@settings(
    max_examples=1_000,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.function_scoped_fixture],
)
@given(_throw_batches)
def test_nothing_out_of_bounds_ever_leaves_the_client_thousands(emulator, tally, data):
    emulator.received.clear()
    emulator.throws.clear()
    _property_run(emulator, data, tally)


def test_nak_fault_raises_and_link_recovers(emulator):
    with _robot(emulator) as robot:
        emulator.faults.nak = 1.0
        with pytest.raises(ThrowRejected, match="fault-injected"):
            robot.throw(*GOOD)
        emulator.faults.nak = 0.0
        robot.throw(*GOOD)
    assert len(emulator.throws) == 1


def test_drop_mid_throw_is_unconfirmed_and_next_throw_reconnects(emulator):
    with _robot(emulator) as robot:
        emulator.faults.drop = 1.0
        with pytest.raises(ThrowUnconfirmed) as err:
            robot.throw(*GOOD)
        assert err.value.executed is None
        assert not robot.connected
        emulator.faults.drop = 0.0
        report = robot.throw(*GOOD)
    dropped, done = emulator.throws
    assert not dropped.reported and done.reported and done.seq == report.seq


def test_garbage_is_a_protocol_error_and_next_throw_reconnects(emulator):
    with _robot(emulator) as robot:
        emulator.faults.garbage = 1.0
        with pytest.raises(ProtocolError):
            robot.throw(*GOOD)
        emulator.faults.garbage = 0.0
        robot.throw(*GOOD)
    assert [t.reported for t in emulator.throws] == [False, True]


def test_late_ack_is_unconfirmed_and_client_recovers(emulator):
    with _robot(emulator, ack_timeout=0.1, connect_timeout=3.0) as robot:
        emulator.faults.delay_ack = 0.4
        with pytest.raises(ThrowUnconfirmed, match="no ACK"):
            robot.throw(*GOOD)
        emulator.faults.delay_ack = 0.0
        report = robot.throw(*GOOD)  # reconnects once the robot serves again
    # The robot did throw the late one, but the client never reported it.
    assert len(emulator.throws) == 2 and emulator.throws[-1].seq == report.seq


def test_unreachable_robot_raises_after_retries():
    sock = socket.socket()
    sock.bind(("127.0.0.1", 0))
    port = sock.getsockname()[1]
    sock.close()  # nothing listens there now
    robot = AbbRobot("127.0.0.1", port, retries=3, backoff=0.01, connect_timeout=0.2)
    with pytest.raises(RobotUnavailable, match="3 attempts"):
        robot.throw(*GOOD)


def test_wrong_version_and_garbage_handshake_are_protocol_errors():
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(2)
    answers = [b"HELLO 3 future-robot\n", b"\x00\x01garbage\n"]

    def serve():
        for answer in answers:
            conn, _ = srv.accept()
            conn.recv(100)
            conn.sendall(answer)
            conn.close()

    t = threading.Thread(target=serve, daemon=True)
    t.start()
    try:
        for _ in answers:
            robot = AbbRobot("127.0.0.1", srv.getsockname()[1], connect_timeout=1.0, retries=1)
            with pytest.raises(ProtocolError):
                robot.connect()
            assert not robot.connected
    finally:
        t.join(timeout=2.0)
        srv.close()


def test_robot_errors_are_hardware_errors():
    assert issubclass(ThrowRejected, HardwareError) and issubclass(ThrowUnconfirmed, HardwareError)


def test_bad_settings_raise():
    with pytest.raises(InvalidInput, match="ack_timeout"):
        AbbRobot("127.0.0.1", 1, ack_timeout=0)
    with pytest.raises(InvalidInput, match="port"):
        AbbRobot("127.0.0.1", 70000)


def test_emulator_refuses_non_loopback_unless_asked():
    with pytest.raises(InvalidInput, match="allow_remote"):
        Emulator("projectile", host="0.0.0.0")
    with pytest.raises(InvalidInput, match="unknown fault"):
        Faults.parse(["explode"])
    assert Faults.parse(["nak:0.25", "delay-ack:1", "freeze"]) == Faults(
        nak=0.25, delay_ack=1.0, freeze=True
    )


@pytest.mark.parametrize(
    ("fault", "value", "error", "what"),
    [
        ("drop", 1.0, ThrowUnconfirmed, "no DONE"),
        ("garbage", 1.0, ThrowGarbled, "garbage awaiting ACK"),
        ("delay_ack", 0.4, ThrowUnconfirmed, "no ACK"),
        ("overrun", 1.0, ThrowFailed, "timeout"),
    ],
    ids=["link-dropped", "garbled-reply", "late-ack", "fail-reply"],
)
def test_every_error_after_a_sent_throw_names_its_seq_and_that_it_may_have_thrown(
    fault, value, error, what
):
    emu = Emulator("projectile", seed=0, move_time=0.0, fps=5.0, throw_timeout=0.05)
    emu.start()
    try:
        with _robot(emu, ack_timeout=0.2, done_timeout=1.0) as robot:
            robot.throw(*GOOD)  # seq 1
            setattr(emu.faults, fault, value)
            with pytest.raises(error) as err:
                robot.throw(*GOOD)
    finally:
        emu.stop()
    assert isinstance(err.value, (RobotError, ProtocolError))
    assert err.value.seq == 2 and err.value.executed is None
    message = str(err.value)
    assert message.startswith(("throw 2: ", "robot failed throw 2: ")) and what in message
    assert message.endswith("the robot may have thrown (the throw is not recorded)")


def test_a_refused_throw_names_its_seq_and_that_it_did_not_move(emulator):
    with _robot(emulator) as robot:
        emulator.faults.nak = 1.0
        with pytest.raises(ThrowRejected) as err:
            robot.throw(*GOOD)
    assert err.value.seq == 1 and err.value.executed is False
    assert str(err.value) == "robot refused throw 1: fault-injected (it did not move)"
