from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
spec = importlib.util.spec_from_file_location("check_site", ROOT / "docs" / "check_site.py")
check_site = importlib.util.module_from_spec(spec)
spec.loader.exec_module(check_site)

chromium = check_site.find_chromium()
needs_chromium = pytest.mark.skipif(
    chromium is None, reason="Chromium not installed (apt-get install -y chromium)"
)

PNG = bytes.fromhex(
    "89504e470d0a1a0a0000000d4948445200000001000000010806000000"
    "1f15c4890000000d49444154789c6360f8cfc0f01f0005000201e5270ede0000000049454e44ae426082"
)


def _page(title: str, body: str) -> str:
    return f"<html><head><title>{title}</title></head><body><p>text</p>{body}</body></html>"


@needs_chromium
def test_a_sound_site_passes_and_is_photographed(tmp_path: Path) -> None:
    (tmp_path / "sub").mkdir()
    (tmp_path / "dot.png").write_bytes(PNG)
    (tmp_path / "index.html").write_text(
        _page(
            "home", '<img src="dot.png"><a href="sub/page.html#here">p</a><a href="#top">t</a>'
        ).replace("<p>", '<p id="top">')
    )
    (tmp_path / "sub" / "page.html").write_text(
        _page(
            "page",
            '<h1 id="here">h</h1><a href="../index.html">home</a>'
            '<a href="https://example.org/">out</a>',
        )
    )
    shot = tmp_path / "shot" / "home.png"
    assert check_site.check(tmp_path, shot, chromium) == []
    assert shot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@needs_chromium
def test_broken_links_images_and_errors_are_reported(tmp_path: Path) -> None:
    (tmp_path / "index.html").write_text(
        _page(
            "home",
            '<img src="missing.png"><a href="gone.html">a</a>'
            '<a href="other.html#nowhere">b</a><a href="other.html#here">c</a>',
        )
    )
    (tmp_path / "other.html").write_text(
        _page("other", '<p id="here">o</p><script>throw new Error("boom")</script>')
    )
    problems = check_site.check(tmp_path, None, chromium)
    assert any("missing image missing.png" in p for p in problems)
    assert any("broken link" in p and "gone.html" in p for p in problems)
    assert any("missing anchor" in p and "#nowhere" in p for p in problems)
    assert any("JavaScript error" in p and "boom" in p for p in problems)
    assert not any("#here" in p for p in problems)
    assert len(problems) == 4


def test_an_empty_site_is_a_problem(tmp_path: Path) -> None:
    assert "no HTML pages" in check_site.check(tmp_path, None, chromium or "chromium")[0]


@needs_chromium
def test_a_request_outside_the_site_and_untypeset_math_are_reported(tmp_path: Path) -> None:
    (tmp_path / "index.html").write_text(
        _page(
            "home",
            '<script src="https://cdn.example.invalid/mathjax.js"></script>'
            '<span class="math">\\(x^2\\)</span>',
        )
    )
    problems = check_site.check(tmp_path, None, chromium)
    assert "the site asked the network for https://cdn.example.invalid/mathjax.js" in problems
    assert any("only 0 of 1 formulas typeset" in p for p in problems)
