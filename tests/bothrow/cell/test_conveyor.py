from __future__ import annotations

import io
import json
import socket

import numpy as np
import pytest

from bothrow.cell.conveyor import (
    ConveyorEnded,
    ConveyorTimeout,
    ReplayConveyor,
    TcpConveyor,
    UdpConveyor,
    format_message,
    open_conveyor,
    parse_message,
)
from bothrow.errors import InvalidInput, ProtocolError
from bothrow.space import paper_space

CONTEXT = paper_space().context


def test_message_round_trip():
    obj = parse_message(format_message(7, 0.125, 1.5), CONTEXT)
    assert obj.id == 7 and obj.time == 1.5 and np.array_equal(obj.context, [0.125])


@pytest.mark.parametrize(
    "msg",
    [
        '{"id": 1, "s": 0.1}',
        "[1, 2]",
        "not json",
        '{"id": true, "s": 0.1, "t": 0}',
        '{"id": 1, "s": "0.1", "t": 0}',
        '{"id": 1, "s": 0.1, "t": NaN}',
        '{"id": 1, "s": [], "t": 0}',
    ],
)
def test_malformed_messages(msg):
    with pytest.raises(ProtocolError):
        parse_message(msg, CONTEXT)


def test_out_of_bounds_context_is_invalid():
    with pytest.raises(InvalidInput, match="outside"):
        parse_message('{"id": 1, "s": 0.7, "t": 0}', CONTEXT)


def test_replay_skips_bad_lines_and_ends():
    text = "\n".join(
        [
            format_message(1, 0.1, 0.0).strip(),
            "garbage",
            '{"id": 2, "s": 9, "t": 0}',
            "",
            format_message("b-3", -0.05, 2.0).strip(),
        ]
    )
    feed = ReplayConveyor(io.StringIO(text))
    assert [feed.next().id, feed.next().id] == [1, "b-3"]
    assert feed.rejected == 2
    with pytest.raises(ConveyorEnded):
        feed.next()


def test_replay_file_spec(tmp_path):
    path = tmp_path / "objects.jsonl"
    path.write_text(format_message(5, 0.0, 0.0))
    with open_conveyor(f"file:{path}", CONTEXT) as feed:
        assert feed.next().id == 5
    with pytest.raises(InvalidInput):
        open_conveyor("serial:/dev/ttyS0")


def test_udp_feed():
    with UdpConveyor("127.0.0.1", 0, CONTEXT) as feed:
        tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            for data in [b"\xff\xfe", json.dumps({"id": 9, "s": 0.2, "t": 3.0}).encode()]:
                tx.sendto(data, (feed.host, feed.port))
            obj = feed.next(timeout=2.0)
        finally:
            tx.close()
        assert obj.id == 9 and feed.rejected == 1
        with pytest.raises(ConveyorTimeout):
            feed.next(timeout=0.05)


def test_tcp_feed_from_emulator(emulator):
    with TcpConveyor("127.0.0.1", emulator.conveyor_port, CONTEXT) as feed:
        objs = [feed.next(timeout=2.0) for _ in range(5)]
    ids = [o.id for o in objs]
    assert ids == sorted(ids) and len(set(ids)) == 5
    published = dict(emulator.published)
    assert all(published[o.id] == pytest.approx(float(o.context[0]), abs=1e-12) for o in objs)
