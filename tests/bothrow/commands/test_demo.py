import json
import math

import numpy as np

from bothrow.cli import main
from bothrow.commands.demo import running_rate
from bothrow.loop import LoopStats
from bothrow.store import Store
from bothrow.types import Outcome

TINY = ["--throws", "8", "--pace", "0", "--checkpoints", "1", "--eval-throws", "5"]
TINY += ["--preset", "paper", "--quiet"]


def _throws(folder):
    with Store(folder / "throws.db") as st:
        return [(r.context, r.action, r.outcome) for r in st.throws(1)]


def test_the_same_seed_gives_the_same_demo_written_to_the_home_folder(
    tmp_path, monkeypatch, capsys
):
    home, here = tmp_path / "home", tmp_path / "checkout"
    home.mkdir()
    here.mkdir()
    monkeypatch.setenv("HOME", str(home))
    monkeypatch.chdir(here)
    # With no --out the demo writes to ~/bothrow-demo, never into the current folder.
    assert main(["demo", "--seed", "4", *TINY]) == 0
    assert list(here.iterdir()) == []
    a = home / "bothrow-demo"
    assert {"throws.db", "learning.png", "demo.json"} <= {p.name for p in a.iterdir()}
    assert f"learning curve and misses: {a / 'learning.png'}" in capsys.readouterr().out
    # Refits run in the background, as on a line: the throws must not depend on their timing.
    b = tmp_path / "again"
    assert main(["demo", "--out", str(b), "--seed", "4", *TINY]) == 0
    assert _throws(a) == _throws(b)
    first, second = (json.loads((f / "demo.json").read_text()) for f in (a, b))
    assert first["checkpoints"] == second["checkpoints"] and first["map"] == second["map"]
    assert first["refits"] == 8 and first["seed"] == 4


def test_the_learning_curve_counts_the_consoles_window():
    rng = np.random.default_rng(0)
    codes = rng.choice([1, 0, -1], size=200, p=[0.6, 0.3, 0.1])
    stats = LoopStats(run_id=1, first_seq=1, window=50)
    curve = running_rate(codes, stats.window)
    for code, plotted in zip(codes, curve, strict=True):
        stats._add(Outcome.from_label(int(code)))
        console = stats.running_success_rate
        assert (math.isnan(console) and math.isnan(plotted)) or console == plotted
