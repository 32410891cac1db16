from __future__ import annotations

import json

from studies import bench_rim, rim_stats


def test_rim_stats_smoke(tmp_path, capsys):
    figs = tmp_path / "figs"
    args = ["--throws", "240", "--chunks", "2", "--workers", "1", "--out", str(tmp_path)]
    maps = ["--repeats", "2", "--map-contexts", "0.0", "0.2", "--map-points", "4", "5"]
    assert rim_stats.main([*args, "--figures", str(figs), *maps]) == 0
    summary = json.loads((tmp_path / "rim_stats" / "summary.json").read_text())
    assert summary["throws"] == 240
    assert sum(summary["reasons"].values()) == 240
    rim = summary["rim_contact"]["count"]
    assert summary["rim_contact_in"]["count"] + summary["rim_contact_out"]["count"] == rim
    assert 0.0 < summary["success"]["rate"] < 1.0
    assert "direct" in summary["figures"]
    for kind in summary["figures"]:
        assert (figs / f"{kind}.png").stat().st_size > 0
    assert (figs / "success-maps.png").stat().st_size > 0
    assert (figs / "bucket.png").stat().st_size > 0
    assert [m["s"] for m in summary["maps"]] == [0.0, 0.2]
    assert (tmp_path / "rim_stats" / "command.txt").exists()
    assert "touch the rim" in capsys.readouterr().out


def test_bench_rim_smoke(capsys):
    assert bench_rim.main(["--throws", "3", "--repeats", "1", "--workers", "1"]) == 0
    out = capsys.readouterr().out
    assert "throws/s" in out and "speed-up" in out
