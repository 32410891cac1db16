"""Open the built documentation site in headless Chromium and check every page.

For every HTML page of the built site (``docs/_build/html`` by default) the browser loads the
page from disk and reports its title, the images it could not display, its links and its
element ids. The check fails when a page does not load, raises a JavaScript error, shows a
broken image, links to a page or an anchor inside the site that does not exist, asks for
anything outside the site (the site must work offline: MathJax is served with it), or leaves
math that MathJax did not typeset. A screenshot of the home page's headline section (its table)
is saved (``docs/figures/home.png`` by default).

The browser is driven with Playwright (the ``playwright`` package of the ``dev`` extra) and is
the system's Chromium: Playwright's own browser download is never used. Install it with::

    apt-get update && apt-get install -y chromium     # Debian / Ubuntu; or set $CHROMIUM

Usage::

    sphinx-build -W --keep-going -b html docs docs/_build/html
    python docs/check_site.py [--site docs/_build/html] [--screenshot docs/figures/home.png]

Exit status 0 when every check passes, 1 when one fails, 2 when Chromium or Playwright is
missing.
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import urllib.parse
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

INSTALL = "install it with: apt-get update && apt-get install -y chromium (or set $CHROMIUM)"

#: Chromium flags for a container or CI runner (no sandbox, no GPU, no network chatter).
ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--hide-scrollbars",
]

#: Evaluated in each page once it has loaded: what the browser made of it.
PROBE = """() => ({
  title: document.title,
  text: document.body ? document.body.innerText.length : 0,
  brokenImages: Array.from(document.images)
      .filter(i => !i.complete || i.naturalWidth === 0).map(i => i.getAttribute('src')),
  images: document.images.length,
  links: Array.from(document.querySelectorAll('a[href]')).map(a => a.href),
  ids: Array.from(document.querySelectorAll('[id]')).map(e => e.id),
  math: document.querySelectorAll('.math').length,
  typeset: document.querySelectorAll('mjx-container').length,
})"""

#: Waits, in a page, for MathJax (served with the site) to typeset its math.
TYPESET = """() => window.MathJax && MathJax.startup && MathJax.startup.promise
  ? MathJax.startup.promise.then(() => true) : true"""


def find_chromium() -> str | None:
    """The Chromium executable: ``$CHROMIUM`` or the first of the usual names on ``PATH``."""
    env = os.environ.get("CHROMIUM")
    if env:
        return env if shutil.which(env) or Path(env).is_file() else None
    for name in ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable"):
        path = shutil.which(name)
        if path:
            return path
    return None


@contextmanager
def launch(executable: str) -> Iterator[Any]:
    """A headless Playwright ``Browser`` running the Chromium at ``executable``."""
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=executable, headless=True, args=ARGS)
        try:
            yield browser
        finally:
            browser.close()


def pages_of(site: Path) -> list[Path]:
    """Every HTML page of the site (not the copied sources or static files)."""
    skip = {"_static", "_sources", "_images", "_modules"}
    return sorted(p for p in site.rglob("*.html") if not skip & set(p.relative_to(site).parts[:-1]))


def _visit(page: Any, url: str) -> tuple[bool, dict[str, Any], list[str]]:
    """Load ``url``; return (loaded, what the probe saw, JavaScript errors)."""
    errors: list[str] = []
    page.on("pageerror", lambda exc: errors.append(str(exc)))
    try:
        response = page.goto(url, wait_until="load", timeout=30_000)
    except Exception as exc:  # noqa: BLE001 - a page that does not load is a finding
        return False, {}, [str(exc)]
    loaded = response is None or response.ok
    page.evaluate(TYPESET)
    seen = page.evaluate(PROBE)
    if seen["math"] > seen["typeset"]:
        errors.append(f"only {seen['typeset']} of {seen['math']} formulas typeset (MathJax)")
    return loaded, seen, errors


def check(site: Path, screenshot: Path | None, executable: str) -> list[str]:
    """Visit every page; return the problems found (empty when all is well)."""
    site = site.resolve()
    pages = pages_of(site)
    if not pages:
        return [f"no HTML pages under {site}: build the site first"]
    problems: list[str] = []
    ids: dict[Path, set[str]] = {}
    links: dict[Path, list[str]] = {}
    with launch(executable) as browser:
        context = browser.new_context(viewport={"width": 1280, "height": 900})
        # The site must work offline: every request outside it fails the check.
        outside: list[str] = []
        context.route(
            lambda url: not url.startswith("file:"),
            lambda route: outside.append(route.request.url) or route.abort(),
        )
        for path in pages:
            rel = path.relative_to(site)
            page = context.new_page()
            loaded, seen, errors = _visit(page, path.as_uri())
            page.close()
            if not loaded or not seen.get("title") or not seen.get("text"):
                problems.append(f"{rel}: did not load (title {seen.get('title')!r})")
            for err in errors:
                problems.append(f"{rel}: JavaScript error: {err}")
            for src in seen.get("brokenImages", []):
                problems.append(f"{rel}: missing image {src}")
            ids[path] = set(seen.get("ids", []))
            links[path] = seen.get("links", [])
            print(
                f"  ok  {rel}: {seen.get('images', 0)} images, {len(links[path])} links"
                if loaded
                else f"  !!  {rel}",
                flush=True,
            )
        if screenshot is not None:
            page = context.new_page()
            page.goto((site / "index.html").as_uri(), wait_until="load")
            page.wait_for_timeout(500)  # let web fonts and the theme settle
            screenshot.parent.mkdir(parents=True, exist_ok=True)
            # The headline section where there is one: the table the home page leads with (and
            # no frame of its GIF); otherwise the top of the page.
            headline = page.locator("#the-headline")
            shoot = headline if headline.count() else page
            shoot.screenshot(path=str(screenshot))
            print(f"screenshot of the home page: {screenshot}")
        context.close()
    problems += [f"the site asked the network for {url}" for url in dict.fromkeys(outside)]
    checked = 0
    for path, hrefs in links.items():
        rel = path.relative_to(site)
        for href in hrefs:
            parts = urllib.parse.urlparse(href)
            if parts.scheme != "file":
                continue
            target = Path(urllib.parse.unquote(parts.path))
            checked += 1
            if target.is_dir():
                target = target / "index.html"
            if not target.exists():
                problems.append(f"{rel}: broken link {href}")
            elif parts.fragment and target in ids:
                if urllib.parse.unquote(parts.fragment) not in ids[target]:
                    problems.append(f"{rel}: link to a missing anchor {href}")
    print(f"{len(pages)} pages, {checked} internal links checked")
    return problems


def main(argv: Sequence[str] | None = None) -> int:
    here = Path(__file__).resolve().parent
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0] if __doc__ else None)
    parser.add_argument("--site", type=Path, default=here / "_build" / "html", help="built site")
    parser.add_argument(
        "--screenshot",
        default=str(here / "figures" / "home.png"),
        help="where to save the home page's screenshot ('' for none)",
    )
    args = parser.parse_args(argv)
    executable = find_chromium()
    if executable is None:
        print(f"check_site: Chromium not found; {INSTALL}", file=sys.stderr)
        return 2
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        print("check_site: Playwright not installed: pip install -e '.[dev]'", file=sys.stderr)
        return 2
    shot = Path(args.screenshot) if args.screenshot else None
    problems = check(args.site, shot, executable)
    for p in problems:
        print(f"FAIL {p}", file=sys.stderr)
    if problems:
        print(f"check_site: {len(problems)} problems", file=sys.stderr)
        return 1
    print("check_site: every page loads; no broken internal link or missing image")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
