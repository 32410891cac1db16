from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bothrow.cell.protocol import (
    MAX_LINE,
    MAX_SEQ,
    Reply,
    Request,
    format_number,
    parse_reply,
    parse_request,
)
from bothrow.errors import ProtocolError


def test_throw_round_trip():
    req = Request("THROW", 12, (-0.1, 0.085, 0.07, 0.06))
    line = req.line()
    assert line == "THROW 12 -0.100000 0.085000 0.070000 0.060000\n"
    assert parse_request(line) == req


@pytest.mark.parametrize(
    "reply",
    [
        Reply("ACK", 3),
        Reply("NAK", 3, "bounds t"),
        Reply("DONE", MAX_SEQ),
        Reply("FAIL", 1, "safe-pose timeout"),
        Reply("PONG", 0),
        Reply("HELLO", 1, "bothrow-rapid IRB340"),
        Reply("ERR", 0, "bad-request"),
    ],
    ids=lambda r: r.kind,
)
def test_reply_round_trip(reply):
    assert parse_reply(reply.line()) == reply
    assert parse_reply(reply.line().encode("ascii")) == reply


@pytest.mark.parametrize(
    "line",
    [
        "THROW 1 nan 0.08 0.07 0.06",
        "THROW 1 0.1 inf 0.07 0.06",
        "THROW 1 0.1 Infinity 0.07 0.06",
        "THROW 0 0.1 0.08 0.07 0.06",
        f"THROW {MAX_SEQ + 1} 0.1 0.08 0.07 0.06",
        "THROW 1 0.1 0x10 0.07 0.06",
        "THROW 1 0.1 1_0 0.07 0.06",
        "THROW 1  0.1 0.08 0.07 0.06",
        "THROW 1",
        "THROW -1 0.1 0.08 0.07 0.06",
        "throw 1 0.1 0.08 0.07 0.06",
        "PING",
        "PING x",
        "HELLO 1 2",
        "BYE now",
        "",
        "THROW 1 0.1 0.08 0.07 0.0\x00",
        "THROW 1 " + "1" * MAX_LINE,
    ],
)
def test_request_parser_rejects(line):
    with pytest.raises(ProtocolError):
        parse_request(line)


def test_non_ascii_and_long_lines_are_protocol_errors():
    with pytest.raises(ProtocolError, match="ASCII"):
        parse_reply(b"ACK \xff")
    with pytest.raises(ProtocolError, match="exceeds"):
        parse_reply("NAK 1 " + "x" * MAX_LINE)


def test_writers_refuse_what_the_parsers_would_reject():
    with pytest.raises(ProtocolError):
        Request("THROW", 1, (math.nan, 0.1)).line()
    with pytest.raises(ProtocolError):
        Request("THROW", 0, (0.1,)).line()
    with pytest.raises(ProtocolError):
        Reply("NAK", 1, "").line()
    with pytest.raises(ProtocolError):
        format_number("0.1")  # type: ignore[arg-type]
    assert format_number(-1e-9) == "0.000000"


_ascii_lines = st.text(alphabet=st.characters(min_codepoint=0, max_codepoint=127), max_size=100)
_tokens = st.sampled_from(
    [
        "THROW",
        "ACK",
        "NAK",
        "DONE",
        "FAIL",
        "PING",
        "PONG",
        "HELLO",
        "BYE",
        "ERR",
        "nan",
        "-0",
        "1",
        "0.5",
        "1e5",
        "8388607",
        "8388608",
        " ",
        "",
        "\r",
        "\t",
        "+.5",
        "1.",
        ".",
    ]
)
_structured = st.lists(_tokens, max_size=8).map(" ".join)


def _fuzz_both(line):
    for parse in (parse_request, parse_reply):
        for data in (line, line.encode("utf-8", "surrogatepass")):
            try:
                msg = parse(data)
            except ProtocolError:
                continue
            # Whatever parses is well formed: writing it back parses to the same message.
            assert parse(msg.line()) == msg
            if isinstance(msg, Request):
                assert all(math.isfinite(v) for v in msg.values)


@settings(max_examples=300, deadline=None, derandomize=True)
@given(
    st.one_of(_ascii_lines, _structured, st.binary(max_size=100).map(lambda b: b.decode("latin-1")))
)
def test_parsers_survive_fuzzed_input(line):
    _fuzz_both(line)


@pytest.mark.slow
@settings(max_examples=20_000, deadline=None, derandomize=True)
@given(
    st.one_of(_ascii_lines, _structured, st.binary(max_size=100).map(lambda b: b.decode("latin-1")))
)
def test_parsers_survive_fuzzed_input_thousands(line):
    _fuzz_both(line)


@settings(max_examples=300, deadline=None, derandomize=True)
@given(
    st.integers(1, MAX_SEQ),
    st.lists(st.floats(-1e6, 1e6, allow_nan=False), min_size=1, max_size=8),
)
def test_throw_values_survive_formatting(seq, values):
    try:
        line = Request("THROW", seq, tuple(values)).line()
    except ProtocolError:
        return  # too long for one line
    parsed = parse_request(line)
    assert parsed.seq == seq
    assert all(abs(p - v) <= 5e-7 for p, v in zip(parsed.values, values, strict=True))


def test_done_carries_a_cycle_time_in_protocol_2():
    reply = Reply("DONE", 9, value=0.4125)
    assert reply.line() == "DONE 9 0.412500\n"
    assert parse_reply(reply.line()) == Reply("DONE", 9, value=0.4125)
    assert parse_reply("DONE 9") == Reply("DONE", 9)


@pytest.mark.parametrize("line", ["DONE 9 nan", "DONE 9 1e400", "DONE 9 0.4 1", "DONE 9 x"])
def test_a_malformed_cycle_time_is_a_protocol_error(line):
    with pytest.raises(ProtocolError):
        parse_reply(line)


def test_only_done_carries_a_value():
    with pytest.raises(ProtocolError, match="carries no value"):
        Reply("ACK", 9, value=0.4).line()
