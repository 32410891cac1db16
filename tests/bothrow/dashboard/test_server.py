"""The dashboard's server without a browser: addresses, security, what it serves."""

from __future__ import annotations

import json
import urllib.error
import urllib.request
from pathlib import Path

import pytest

from bothrow.cli import main
from bothrow.dashboard import Dashboard, parse_bind
from bothrow.errors import InvalidInput, StoreError

from .conftest import static_log as _log

PNG = bytes.fromhex(
    "89504e470d0a1a0a0000000d4948445200000001000000010806000000"
    "1f15c4890000000d49444154789c6360f8cfc0f01f0005000201e5270ede0000000049454e44ae426082"
)


def _get(
    url: str, headers: dict[str, str] | None = None, method: str = "GET"
) -> tuple[int, bytes, dict]:
    req = urllib.request.Request(url, headers=headers or {}, method=method)
    try:
        with urllib.request.urlopen(req, timeout=30) as r:
            return r.status, r.read(), dict(r.headers)
    except urllib.error.HTTPError as exc:
        return exc.code, exc.read(), dict(exc.headers)


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("8050", ("127.0.0.1", 8050)),
        ("0", ("127.0.0.1", 0)),
        ("localhost:9000", ("localhost", 9000)),
        ("0.0.0.0:80", ("0.0.0.0", 80)),
        ("[::1]:8051", ("::1", 8051)),
        ("[::1]", ("::1", 8050)),
        ("myhost", ("myhost", 8050)),
    ],
)
def test_parse_bind(text: str, expected: tuple[str, int]) -> None:
    assert parse_bind(text) == expected


@pytest.mark.parametrize("text", ["", "70000", "host:port", "::1:80", "[::1]x", "-1", "a:b:c"])
def test_parse_bind_names_a_bad_address(text: str) -> None:
    with pytest.raises(InvalidInput, match="is not \\[HOST:\\]PORT"):
        parse_bind(text)


def test_the_page_and_its_state_are_served_read_only(tmp_path: Path) -> None:
    db = tmp_path / "t.db"
    run = _log(db)
    before = db.read_bytes()
    with Dashboard(db, port=0, map_interval=None) as dash:
        assert dash.url == f"http://127.0.0.1:{dash.port}/"
        status, body, headers = _get(dash.url)
        assert status == 200 and b"bothrow dashboard" in body
        assert "script-src 'self'" in headers["Content-Security-Policy"]
        status, body, _ = _get(dash.url + "api/state")
        state = json.loads(body)
        assert (state["run"]["id"], state["throws"], state["misses"]) == (run, 6, 3)
        assert state["success_recent"] == {"window": 50, "n": 6, "successes": 3, "rate": 0.5}
        assert state["throw_rate_per_min"] == pytest.approx(60 * 5 / 10)
        assert state["drift"] == []
        assert state["cycle"] == {
            "known": 0,
            "window": 50,
            "mean_ms": None,
            "sorted_per_min": None,
            "sorted_per_min_recent": None,
        }
        for method in ("POST", "PUT", "DELETE"):
            assert _get(dash.url + "api/state", method=method)[0] == 405
        assert _get(dash.url + "nothing-here")[0] == 404
        assert _get(dash.url + "static/../../store.py")[0] == 404
    assert db.read_bytes() == before


def test_a_loopback_dashboard_refuses_other_host_names(tmp_path: Path) -> None:
    _log(tmp_path / "t.db")
    with Dashboard(tmp_path / "t.db", port=0, map_interval=None) as dash:
        assert _get(dash.url, {"Host": f"localhost:{dash.port}"})[0] == 200
        status, body, _ = _get(dash.url, {"Host": f"attacker.example:{dash.port}"})
        assert status == 403 and b"attacker.example" in body


def test_a_remote_bind_needs_the_flag_and_then_a_token(tmp_path: Path) -> None:
    _log(tmp_path / "t.db")
    with pytest.raises(InvalidInput, match="--allow-remote"):
        Dashboard(tmp_path / "t.db", host="0.0.0.0", port=0)
    with pytest.raises(InvalidInput, match="at least 16"):
        Dashboard(tmp_path / "t.db", host="0.0.0.0", port=0, allow_remote=True, token="short")
    with Dashboard(
        tmp_path / "t.db", host="0.0.0.0", port=0, allow_remote=True, map_interval=None
    ) as dash:
        token = dash.token
        assert token and dash.url.endswith(f"?token={token}")
        base = f"http://127.0.0.1:{dash.port}/"
        assert _get(base)[0] == 401
        assert _get(base + "api/state")[0] == 401
        assert _get(base + "api/state?token=" + "x" * len(token))[0] == 401
        status, _, headers = _get(base + f"?token={token}")
        assert status == 200 and f"bothrow_token={token}" in headers["Set-Cookie"]
        assert "SameSite=Strict" in headers["Set-Cookie"]
        assert _get(base + "api/state", {"Cookie": f"bothrow_token={token}"})[0] == 200
        assert _get(base + "fig/map.svg", {"Authorization": f"Bearer {token}"})[0] == 200


def test_only_evidence_images_the_log_names_are_served(tmp_path: Path) -> None:
    (tmp_path / "ev").mkdir()
    (tmp_path / "ev" / "throw-1.png").write_bytes(PNG)
    (tmp_path / "secret.txt").write_text("not for the page")
    evidence = {1: str(tmp_path / "ev" / "throw-1.png"), 2: str(tmp_path / "secret.txt")}
    _log(tmp_path / "t.db", evidence=evidence)
    with Dashboard(tmp_path / "t.db", port=0, map_interval=None) as dash:
        status, body, headers = _get(dash.url + "evidence/1.png")
        assert status == 200 and body == PNG and headers["Content-Type"] == "image/png"
        assert _get(dash.url + "evidence/2.png")[0] == 404  # not a PNG
        assert _get(dash.url + "evidence/3.png")[0] == 404  # none recorded
        assert _get(dash.url + "evidence/..%2Fsecret.txt.png")[0] == 404
        rows = json.loads(_get(dash.url + "api/state")[1])["last_throws"]
        assert {r["seq"]: r["evidence"] for r in rows}[1] is True
        assert not any(r["evidence"] for r in rows if r["seq"] != 1)


def test_a_missing_log_is_an_error_and_is_not_created(tmp_path: Path) -> None:
    with pytest.raises(StoreError, match="no throw log"):
        Dashboard(tmp_path / "nothing.db", port=0)
    assert not (tmp_path / "nothing.db").exists()


def test_the_commands_refuse_a_remote_bind_without_the_flag(tmp_path: Path, capsys) -> None:
    _log(tmp_path / "t.db")
    assert main(["dashboard", "--store", str(tmp_path / "t.db"), "--bind", "0.0.0.0:0"]) == 1
    assert "--allow-remote" in capsys.readouterr().err
    new = str(tmp_path / "new.db")
    assert main(["learn", "--store", new, "--throws", "2", "--dashboard", "0.0.0.0:0"]) == 1
    assert "--dashboard-allow-remote" in capsys.readouterr().err
    assert main(["learn", "--store", new, "--dashboard", "nonsense:port"]) == 1
    assert "'nonsense:port' is not [HOST:]PORT" in capsys.readouterr().err
    assert not (tmp_path / "new.db").exists()
