from __future__ import annotations

import re
from importlib.resources import files

from bothrow.cell.protocol import MAX_SEQ, PROTOCOL_VERSION
from bothrow.space import paper_space


def _module() -> str:
    return (files("bothrow.cell") / "rapid" / "BothrowThrow.mod").read_text()


def _const(text: str, name: str) -> float:
    m = re.search(rf"CONST num {name} := ([-0-9.]+);", text)
    assert m, name
    return float(m.group(1))


def test_rapid_module_ships_and_checks_the_paper_bounds():
    text = _module()
    space = paper_space()
    names = space.context.names + space.action.names
    lower = space.context.lower + space.action.lower
    upper = space.context.upper + space.action.upper
    for n, lo, hi in zip(names, lower, upper, strict=True):
        assert _const(text, f"{n.upper()}_MIN") == lo
        assert _const(text, f"{n.upper()}_MAX") == hi
    assert _const(text, "PROTOCOL_VERSION") == PROTOCOL_VERSION
    assert _const(text, "MAX_SEQ") == MAX_SEQ
    # Every reply kind of the protocol is sent by the module.
    for kind in ("HELLO ", "PONG ", "ACK ", "NAK ", "DONE ", "FAIL ", "ERR "):
        assert f'"{kind}' in text, kind
    assert text.count("MODULE") == 2 and text.strip().endswith("ENDMODULE")
