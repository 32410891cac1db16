from __future__ import annotations

import json

from studies.maps import main


def test_maps_study_smoke(tmp_path) -> None:
    figures = tmp_path / "figures"
    argv = ["--cell", "projectile", "--preset", "paper", "--throws", "20", "30"]
    argv += ["--refit-every", "10", "--contexts", "5", "--heat-contexts", "2"]
    argv += ["--heat-actions", "2", "--out", str(tmp_path), "--figures", str(figures)]
    assert main(argv) == 0
    summary = json.loads((tmp_path / "maps-projectile" / "summary.json").read_text())
    assert [c["n_observations"] for c in summary["checkpoints"]] == [20, 30]
    assert all("calibration" in c for c in summary["checkpoints"])
    for n in (20, 30):
        for kind in ("map", "heat", "distance"):
            assert (figures / f"projectile-{n}-{kind}.png").exists()
        assert (tmp_path / "maps-projectile" / f"projectile-{n}" / "map.csv").exists()
