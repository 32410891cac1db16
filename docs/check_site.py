"""Open the built documentation site in headless Chromium and check every page.

For every HTML page of the built site (``docs/_build/html`` by default) the browser loads the
page from disk and reports its title, the images it could not display, its links and its
element ids. The check fails when a page does not load, raises a JavaScript error, shows a
broken image, or links to a page or an anchor inside the site that does not exist. A screenshot
of the home page is saved (``docs/figures/home.png`` by default).

Chromium is driven through the DevTools protocol over a WebSocket, with the standard library
only (no browser download, no Python dependency). Install the browser with::

    apt-get update && apt-get install -y chromium     # Debian / Ubuntu; or set $CHROMIUM

Usage::

    sphinx-build -W --keep-going -b html docs docs/_build/html
    python docs/check_site.py [--site docs/_build/html] [--screenshot docs/figures/home.png]

Exit status 0 when every check passes, 1 when one fails, 2 when Chromium is missing.
"""

from __future__ import annotations

import argparse
import base64
import json
import os
import shutil
import socket
import struct
import subprocess
import sys
import tempfile
import time
import urllib.parse
import urllib.request
from collections.abc import Sequence
from pathlib import Path
from typing import Any

FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--hide-scrollbars",
]

INSTALL = "install it with: apt-get update && apt-get install -y chromium (or set $CHROMIUM)"

#: Evaluated in each page once it has loaded: what the browser made of it.
PROBE = """JSON.stringify({
  title: document.title,
  text: document.body ? document.body.innerText.length : 0,
  brokenImages: Array.from(document.images)
      .filter(i => !i.complete || i.naturalWidth === 0).map(i => i.getAttribute('src')),
  images: document.images.length,
  links: Array.from(document.querySelectorAll('a[href]')).map(a => a.href),
  ids: Array.from(document.querySelectorAll('[id]')).map(e => e.id),
})"""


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


class WebSocket:
    """A minimal WebSocket client (RFC 6455): text frames, enough for the DevTools protocol."""

    def __init__(self, url: str, timeout: float = 30.0) -> None:
        parts = urllib.parse.urlparse(url)
        self.sock = socket.create_connection((parts.hostname, parts.port), timeout=timeout)
        key = base64.b64encode(os.urandom(16)).decode()
        request = (
            f"GET {parts.path} HTTP/1.1\r\nHost: {parts.hostname}:{parts.port}\r\n"
            "Upgrade: websocket\r\nConnection: Upgrade\r\n"
            f"Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n\r\n"
        )
        self.sock.sendall(request.encode())
        response = b""
        while b"\r\n\r\n" not in response:
            chunk = self.sock.recv(4096)
            if not chunk:
                raise ConnectionError("DevTools closed the connection during the handshake")
            response += chunk
        head, _, self._buffer = response.partition(b"\r\n\r\n")
        if b" 101 " not in head.split(b"\r\n")[0]:
            raise ConnectionError(f"WebSocket handshake failed: {head[:200]!r}")

    def send(self, text: str) -> None:
        """Send one masked text frame."""
        payload = text.encode()
        n = len(payload)
        header = bytes([0x81])
        if n < 126:
            header += bytes([0x80 | n])
        elif n < 1 << 16:
            header += bytes([0x80 | 126]) + struct.pack(">H", n)
        else:
            header += bytes([0x80 | 127]) + struct.pack(">Q", n)
        mask = os.urandom(4)
        masked = bytes(b ^ mask[i % 4] for i, b in enumerate(payload))
        self.sock.sendall(header + mask + masked)

    def _read(self, n: int) -> bytes:
        while len(self._buffer) < n:
            chunk = self.sock.recv(1 << 16)
            if not chunk:
                raise ConnectionError("DevTools closed the connection")
            self._buffer += chunk
        out, self._buffer = self._buffer[:n], self._buffer[n:]
        return out

    def recv(self) -> str:
        """Receive one message (reassembling fragments; control frames are skipped)."""
        message = b""
        while True:
            b0, b1 = self._read(2)
            n = b1 & 0x7F
            if n == 126:
                n = struct.unpack(">H", self._read(2))[0]
            elif n == 127:
                n = struct.unpack(">Q", self._read(8))[0]
            mask = self._read(4) if b1 & 0x80 else b""
            data = self._read(n)
            if mask:
                data = bytes(b ^ mask[i % 4] for i, b in enumerate(data))
            opcode = b0 & 0x0F
            if opcode == 0x8:
                raise ConnectionError("DevTools closed the WebSocket")
            if opcode in (0x9, 0xA):  # ping / pong
                continue
            message += data
            if b0 & 0x80:
                return message.decode()

    def close(self) -> None:
        """Close the socket."""
        self.sock.close()


class Browser:
    """Headless Chromium with one page, driven over the DevTools protocol."""

    def __init__(self, executable: str, width: int = 1280, height: int = 900) -> None:
        self.profile = tempfile.mkdtemp(prefix="bothrow-chromium-")
        self._log = open(Path(self.profile) / "chromium.log", "w")
        self.proc = subprocess.Popen(
            [
                executable,
                *FLAGS,
                f"--user-data-dir={self.profile}",
                "--remote-debugging-port=0",
                f"--window-size={width},{height}",
                "about:blank",
            ],
            stdout=subprocess.DEVNULL,
            stderr=self._log,
        )
        try:
            self._connect(width, height)
        except BaseException:
            self._stop()
            raise

    def _connect(self, width: int, height: int) -> None:
        port = self._port()
        deadline = time.time() + 30
        pages: list[dict[str, Any]] = []
        while time.time() < deadline and not pages:
            with urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=10) as r:
                pages = [t for t in json.load(r) if t.get("type") == "page"]
            if not pages:
                time.sleep(0.2)
        if not pages:
            raise RuntimeError("Chromium opened no page")
        self.ws = WebSocket(pages[0]["webSocketDebuggerUrl"])
        self._id = 0
        self.events: list[dict[str, Any]] = []
        self.call("Page.enable")
        self.call("Runtime.enable")
        self.call(
            "Emulation.setDeviceMetricsOverride",
            width=width,
            height=height,
            deviceScaleFactor=1,
            mobile=False,
        )

    def _port(self) -> int:
        # With port 0 Chromium picks a free port and writes it to DevToolsActivePort.
        active = Path(self.profile) / "DevToolsActivePort"
        deadline = time.time() + 60
        while time.time() < deadline and self.proc.poll() is None:
            if active.exists():
                first = active.read_text().splitlines()[:1]
                if first and first[0].isdigit():
                    return int(first[0])
            time.sleep(0.1)
        log = (Path(self.profile) / "chromium.log").read_text(errors="replace")
        raise RuntimeError("Chromium did not start its DevTools server:\n" + log[-2000:])

    def call(self, method: str, **params: Any) -> dict[str, Any]:
        """Send a command and wait for its result (events that arrive meanwhile are kept)."""
        self._id += 1
        self.ws.send(json.dumps({"id": self._id, "method": method, "params": params}))
        while True:
            msg = json.loads(self.ws.recv())
            if msg.get("id") == self._id:
                if "error" in msg:
                    raise RuntimeError(f"{method}: {msg['error']}")
                return msg.get("result", {})
            self.events.append(msg)

    def wait_event(self, method: str, timeout: float) -> dict[str, Any] | None:
        """Wait for an event (or return one that already arrived)."""
        for i, ev in enumerate(self.events):
            if ev.get("method") == method:
                return self.events.pop(i)
        self.ws.sock.settimeout(timeout)
        try:
            while True:
                msg = json.loads(self.ws.recv())
                if msg.get("method") == method:
                    return msg
                self.events.append(msg)
        except TimeoutError:
            return None
        finally:
            self.ws.sock.settimeout(30.0)

    def load(self, url: str, timeout: float = 30.0) -> tuple[bool, dict[str, Any], list[str]]:
        """Navigate to ``url``; return (loaded, what the probe saw, JavaScript errors)."""
        self.events.clear()
        result = self.call("Page.navigate", url=url)
        if result.get("errorText"):
            return False, {}, [result["errorText"]]
        loaded = self.wait_event("Page.loadEventFired", timeout) is not None
        value = self.call("Runtime.evaluate", expression=PROBE, returnByValue=True)
        seen = json.loads(value["result"]["value"])
        errors = [
            ev["params"]["exceptionDetails"].get("exception", {}).get("description")
            or ev["params"]["exceptionDetails"].get("text", "")
            for ev in self.events
            if ev.get("method") == "Runtime.exceptionThrown"
        ]
        return loaded, seen, errors

    def screenshot(self, path: Path) -> None:
        """Save a PNG of the current page's viewport."""
        data = self.call("Page.captureScreenshot", format="png")["data"]
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(base64.b64decode(data))

    def close(self) -> None:
        """Stop the browser and remove its profile."""
        self._stop()

    def _stop(self) -> None:
        ws = getattr(self, "ws", None)
        if ws is not None:
            ws.close()
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self._log.close()
        shutil.rmtree(self.profile, ignore_errors=True)


def pages_of(site: Path) -> list[Path]:
    """Every HTML page of the site (not the copied sources or static files)."""
    skip = {"_static", "_sources", "_images", "_modules"}
    return sorted(p for p in site.rglob("*.html") if not skip & set(p.relative_to(site).parts[:-1]))


def check(site: Path, screenshot: Path | None, executable: str) -> list[str]:
    """Visit every page; return the problems found (empty when all is well)."""
    site = site.resolve()
    pages = pages_of(site)
    if not pages:
        return [f"no HTML pages under {site}: build the site first"]
    problems: list[str] = []
    ids: dict[Path, set[str]] = {}
    links: dict[Path, list[str]] = {}
    browser = Browser(executable)
    try:
        for page in pages:
            rel = page.relative_to(site)
            loaded, seen, errors = browser.load(page.as_uri())
            if not loaded or not seen.get("title") or not seen.get("text"):
                problems.append(f"{rel}: did not load (title {seen.get('title')!r})")
            for err in errors:
                problems.append(f"{rel}: JavaScript error: {err}")
            for src in seen.get("brokenImages", []):
                problems.append(f"{rel}: missing image {src}")
            ids[page] = set(seen.get("ids", []))
            links[page] = seen.get("links", [])
            print(
                f"  ok  {rel}: {seen.get('images', 0)} images, {len(links[page])} links"
                if loaded
                else f"  !!  {rel}",
                flush=True,
            )
        if screenshot is not None:
            loaded, _, _ = browser.load((site / "index.html").as_uri())
            time.sleep(0.5)  # let web fonts and the theme settle
            browser.screenshot(screenshot)
            print(f"screenshot of the home page: {screenshot}")
    finally:
        browser.close()
    checked = 0
    for page, hrefs in links.items():
        rel = page.relative_to(site)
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
