from __future__ import annotations

from collections.abc import Iterator

import pytest

from bothrow.cell.emulator import Emulator


@pytest.fixture
def emulator() -> Iterator[Emulator]:
    """A fast emulator of the projectile cell on loopback (no move time, slow camera)."""
    emu = Emulator("projectile", seed=0, move_time=0.0, fps=5.0, object_period=0.01)
    emu.start()
    try:
        yield emu
    finally:
        emu.stop()
