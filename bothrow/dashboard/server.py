"""The dashboard's web server: the standard library's ``ThreadingHTTPServer``, read-only.

Three kinds of thread, none of them in the learning loop's process when ``bothrow learn
--dashboard`` runs (it starts the dashboard as a child process):

- a *watcher* polls the throw log through a read-only SQLite handle (WAL: it never blocks the
  writer) and folds each new throw into a :class:`~bothrow.dashboard.state.RunState`;
- a *mapper* (:class:`~bothrow.dashboard.mapper.MapWorker`) refits the run's preset on the
  stored throws and maps it along the conveyor width;
- the server's request threads answer from what those two left, drawing figures on demand
  (cached per update).

Security: the server answers ``GET`` and ``HEAD`` only and writes nothing. By default it binds
a loopback address and needs no login there; it then also refuses requests whose ``Host``
header names another host (a web page elsewhere cannot reach it through DNS rebinding). Binding
any other address needs ``allow_remote=True`` and a token (one is generated when none is
given): every request must then carry it, as ``?token=...`` (the page then keeps it in a
same-site cookie), or an ``Authorization: Bearer`` header.
"""

from __future__ import annotations

import hmac
import http.server
import json
import logging
import math
import os
import re
import secrets
import socket
import threading
import time
import urllib.parse
from importlib import resources
from pathlib import Path
from typing import Any

from bothrow.cell._net import is_loopback
from bothrow.dashboard.mapper import MapWorker
from bothrow.dashboard.state import PHASES, RunState
from bothrow.errors import InvalidInput
from bothrow.store import Store

__all__ = ["DEFAULT_PORT", "Dashboard", "open_dashboard", "parse_bind"]

log = logging.getLogger(__name__)

#: Port of ``--dashboard`` when only a host is given.
DEFAULT_PORT = 8050

#: Least seconds between two drawings of the figures (the page polls once a second).
RENDER_EVERY = 1.0

_STATIC = {
    "/": ("index.html", "text/html; charset=utf-8"),
    "/static/dashboard.js": ("dashboard.js", "text/javascript; charset=utf-8"),
    "/static/dashboard.css": ("dashboard.css", "text/css; charset=utf-8"),
    "/favicon.svg": ("favicon.svg", "image/svg+xml"),
}

_HEADERS = {
    "Content-Security-Policy": (
        "default-src 'none'; script-src 'self'; style-src 'self'; img-src 'self'; "
        "connect-src 'self'; frame-ancestors 'none'; base-uri 'none'; form-action 'none'"
    ),
    "X-Content-Type-Options": "nosniff",
    "Referrer-Policy": "no-referrer",
    "Cache-Control": "no-store",
}


def parse_bind(text: str) -> tuple[str, int]:
    """Read a dashboard address, ``[HOST:]PORT``.

    An IPv6 host is bracketed (``[::1]:8050``); the host defaults to 127.0.0.1, and a bare host
    gets :data:`DEFAULT_PORT`.

    Raises:
        InvalidInput: For a malformed value or a port outside 0-65535 (0: any free port).

    Example:
        >>> parse_bind("8060"), parse_bind("0.0.0.0:80"), parse_bind("[::1]:0")
        (('127.0.0.1', 8060), ('0.0.0.0', 80), ('::1', 0))
    """
    raw = str(text).strip()
    if raw.isdigit():
        host, port = "127.0.0.1", raw
    elif raw.startswith("["):
        host, _, rest = raw[1:].partition("]")
        port = rest[1:] if rest.startswith(":") else (str(DEFAULT_PORT) if not rest else "x")
    elif raw.count(":") == 1:
        host, _, port = raw.partition(":")
    elif raw and ":" not in raw:
        host, port = raw, str(DEFAULT_PORT)
    else:
        host, port = "", "x"
    name_ok = bool(re.fullmatch(r"[A-Za-z0-9]([A-Za-z0-9.-]*[A-Za-z0-9])?", host)) or (
        raw.startswith("[") and bool(re.fullmatch(r"[0-9A-Fa-f:.]+", host))
    )
    if not name_ok or not port.isdigit() or not 0 <= int(port) <= 65535:
        raise InvalidInput(
            f"dashboard address {text!r} is not [HOST:]PORT with a port in 0-65535 "
            "(e.g. 8050, 127.0.0.1:8050, [::1]:8050)"
        )
    return host, int(port)


class _Server(http.server.ThreadingHTTPServer):
    daemon_threads = True
    dashboard: Dashboard

    def __init__(self, address: tuple[str, int], dashboard: Dashboard) -> None:
        self.dashboard = dashboard
        if ":" in address[0]:
            self.address_family = socket.AF_INET6
        super().__init__(address, _Handler)

    def handle_error(self, request: Any, client_address: Any) -> None:
        import sys

        exc = sys.exc_info()[1]
        if isinstance(exc, (BrokenPipeError, ConnectionResetError)):
            return  # the browser dropped a request it no longer needed (a replaced figure)
        log.exception("dashboard request from %s failed", client_address)


class _Handler(http.server.BaseHTTPRequestHandler):
    server: _Server
    protocol_version = "HTTP/1.1"

    def log_message(self, format: str, *args: Any) -> None:  # noqa: A002 - the base's name
        log.debug("%s %s", self.address_string(), format % args)

    def _send(
        self, status: int, body: bytes, kind: str = "text/plain; charset=utf-8", **extra: str
    ) -> None:
        self.send_response(status)
        self.send_header("Content-Type", kind)
        self.send_header("Content-Length", str(len(body)))
        for k, v in {**_HEADERS, **extra}.items():
            self.send_header(k.replace("_", "-"), v)
        self.end_headers()
        if self.command != "HEAD":
            self.wfile.write(body)

    def _refuse_write(self) -> None:
        self._send(405, b"the dashboard is read-only: GET and HEAD only\n", Allow="GET, HEAD")

    do_POST = do_PUT = do_DELETE = do_PATCH = _refuse_write  # noqa: N815 - the base's names

    def do_HEAD(self) -> None:  # noqa: N802 - the base's name
        self.do_GET()

    def do_GET(self) -> None:  # noqa: N802 - the base's name
        dash = self.server.dashboard
        url = urllib.parse.urlsplit(self.path)
        query = urllib.parse.parse_qs(url.query)
        problem = dash.refusal(self.headers, query)
        if problem is not None:
            self._send(problem[0], (problem[1] + "\n").encode())
            return
        cookie = {}
        if dash.token is not None and url.path == "/" and "token" in query:
            cookie = {"Set_Cookie": f"bothrow_token={dash.token}; HttpOnly; SameSite=Strict"}
        try:
            found = dash.resource(url.path)
        except Exception:  # noqa: BLE001 - a request must never take the server down
            log.exception("dashboard request %s failed", url.path)
            self._send(500, b"internal error: see the dashboard's log\n")
            return
        if found is None and url.path == "/favicon.ico":
            self._send(204, b"")
            return
        if found is None:
            self._send(404, b"not found\n")
            return
        body, kind = found
        self._send(200, body, kind, **cookie)


class Dashboard:
    """A live, read-only web page of one run of a throw log.

    Args:
        store: The throw log (it must exist; it is opened read-only).
        run_id: The run (the latest by default).
        host: Address to bind (loopback by default).
        port: Port (0: any free port; see :attr:`url`).
        allow_remote: Allow a non-loopback ``host`` (then a token is required).
        token: The token a remote client must present (generated when None and remote).
        window: Throws in the recent figures (success rate, throw rate, time split).
        poll: Seconds between two reads of the log.
        map_interval: Least seconds between two refits and maps of the dashboard's model
            (None: no uncertainty map, and no model is fitted).
        parent_pid: Stop when this process is no longer the parent (``bothrow learn`` ended).

    Raises:
        InvalidInput: For a non-loopback host without ``allow_remote``, or a bad argument.
        StoreError: If the log does not exist, is not a bothrow log, or lacks the run.
    """

    def __init__(
        self,
        store: str | os.PathLike[str],
        run_id: int | None = None,
        host: str = "127.0.0.1",
        port: int = DEFAULT_PORT,
        *,
        allow_remote: bool = False,
        token: str | None = None,
        window: int = 50,
        poll: float = 0.5,
        map_interval: float | None = 5.0,
        parent_pid: int | None = None,
    ) -> None:
        self.remote = not is_loopback(host)
        if self.remote and not allow_remote:
            raise InvalidInput(
                f"the dashboard binds loopback addresses only; {host!r} is not one: add "
                "--allow-remote (a token is then required of every client)"
            )
        if not (isinstance(window, int) and window >= 1):
            raise InvalidInput(f"window={window!r} must be an integer >= 1")
        if token is not None and len(token) < 16:
            raise InvalidInput("the dashboard token must be at least 16 characters")
        self.token = (
            token if token is not None else (secrets.token_urlsafe(24) if self.remote else None)
        )
        self.store_path = str(store)
        self.window = window
        self.poll = float(poll)
        self.parent_pid = parent_pid
        self._lock = threading.Lock()
        self._render_wake = threading.Event()
        self._figures_version = ""
        self._version = 0
        self._drift: list[dict[str, Any]] = []
        self._figures: dict[str, bytes] = {}
        self._stop = threading.Event()
        self._read_error: str | None = None
        # Each thread reads through a handle of its own (an SQLite connection is one thread's).
        with Store(self.store_path, read_only=True) as handle:
            self.info = handle.run(run_id)
            self.state = RunState(self.info, window, Path(self.store_path).resolve().parent)
            self.mapper = MapWorker(self.store_path, self.info, interval=map_interval)
            self._read(handle)  # the page has the log's throws from its first request
        try:
            self._server = _Server((host, int(port)), self)
        except OSError as exc:
            raise InvalidInput(f"cannot serve the dashboard on {host}:{port}: {exc}") from exc
        self.host, self.port = host, int(self._server.server_address[1])
        self._threads: list[threading.Thread] = []

    # -- the address ---------------------------------------------------------------------------

    @property
    def url(self) -> str:
        """The page's address (with the token, for a remote bind)."""
        host = f"[{self.host}]" if ":" in self.host else self.host
        if host in ("0.0.0.0", "[::]"):
            host = socket.gethostname()
        tail = "" if self.token is None else f"?token={self.token}"
        return f"http://{host}:{self.port}/{tail}"

    # -- running -------------------------------------------------------------------------------

    def start(self) -> Dashboard:
        """Serve in background threads (see :meth:`close`); returns itself."""
        self.mapper.start()
        self.mapper.poke()
        self._render_wake.set()
        for target, name in (
            (self._watch, "watch"),
            (self._render, "render"),
            (self._server.serve_forever, "serve"),
        ):
            t = threading.Thread(target=target, name=f"bothrow-dashboard-{name}", daemon=True)
            t.start()
            self._threads.append(t)
        return self

    def wait(self) -> None:
        """Block until :meth:`close` is called or the parent process has gone."""
        while not self._stop.wait(0.5):
            pass

    def close(self) -> None:
        """Stop serving and reading (idempotent)."""
        if self._stop.is_set() and not self._threads:
            return
        self._stop.set()
        self._server.shutdown()
        self._server.server_close()
        self.mapper.close()
        for t in self._threads:
            t.join(5.0)
        self._threads = []

    def __enter__(self) -> Dashboard:
        return self.start()

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def _watch(self) -> None:
        with Store(self.store_path, read_only=True) as store:
            while not self._stop.wait(self.poll):
                if self.parent_pid is not None and os.getppid() != self.parent_pid:
                    log.info("the learning process has ended: the dashboard stops")
                    self._stop.set()
                    threading.Thread(target=self._server.shutdown, daemon=True).start()
                    return
                self._read(store)

    def _read(self, store: Store) -> None:
        try:
            last = self.state.last_seq
            # The last throw again: its commit time is written with the next one.
            new = list(store.iter_throws(self.info.id, after=max(last - 1, 0)))
            if new and new[0].seq == last and new[0] == self.state.recent[-1]:
                new = new[1:]
            drift = store.detections(self.info.id)
            self._read_error = None
        except Exception as exc:  # noqa: BLE001 - the log may be mid-migration or gone
            self._read_error = f"{type(exc).__name__}: {exc}"
            return
        with self._lock:
            for rec in new:
                self.state.add(rec)
            changed = bool(new) or drift != self._drift
            self._drift = drift
            if changed:
                self._version += 1
        if new:
            self.mapper.poke()
        self._render_wake.set()

    # -- what the page reads ---------------------------------------------------------------------

    def snapshot(self) -> dict[str, Any]:
        """Everything the page shows, as plain data (``/api/state``)."""
        with self._lock:
            snap = self.state.snapshot()
            version = self._version
            drift = list(self._drift)
        m = self.mapper.latest()
        map_part = None
        if m is not None:
            map_part = {k: v for k, v in m.items() if k not in ("observed_s", "observed_outcomes")}
        snap.update(
            version=f"{version}.{self.mapper.maps}",
            figures_version=self._figures_version,
            store=self.store_path,
            window=self.window,
            drift=drift,
            esr=None
            if m is None
            else {
                "value": m["esr"],
                "lower": m["esr_lower"],
                "upper": m["esr_upper"],
                "seq": m["seq"],
                "n": m["n_observations"],
            },
            map=map_part,
            mapper=self.mapper.status(),
            read_error=self._read_error,
            remote=self.remote,
            now=time.time(),
        )
        return snap

    def _render(self) -> None:
        """Redraw the figures when the run or the map has changed.

        At most every :data:`RENDER_EVERY` seconds: the updates in between are drawn together.
        """
        from bothrow.dashboard import figures

        while not self._stop.wait(RENDER_EVERY):
            self._render_wake.wait(1.0)
            self._render_wake.clear()
            with self._lock:
                key = f"{self._version}.{self.mapper.maps}"
                if key == self._figures_version:
                    continue
                curve = self.state.curve()
                recs = list(self.state.recent)
                last = recs[-1].context[0] if recs else None
            rows = [{"seq": r.seq, **{n: getattr(r, a) for n, a in PHASES}} for r in recs[-100:]]
            drawn = {
                "learning": figures.learning_svg(curve, self.mapper.history(), self.window),
                "split": figures.split_svg(rows),
                "map": figures.map_svg(self.mapper.latest(), last),
            }
            with self._lock:
                self._figures = drawn
                self._figures_version = key

    def resource(self, path: str) -> tuple[bytes, str] | None:
        """The body and content type of ``path`` (None: not found)."""
        if path in _STATIC:
            name, kind = _STATIC[path]
            return resources.files("bothrow.dashboard").joinpath("static", name).read_bytes(), kind
        if path == "/api/state":
            body = json.dumps(_finite(self.snapshot()), allow_nan=False).encode()
            return body, "application/json"
        if path in ("/fig/learning.svg", "/fig/split.svg", "/fig/map.svg"):
            with self._lock:
                body = self._figures.get(path[5:-4], _DRAWING)
            return body, "image/svg+xml"
        if path.startswith("/evidence/") and path.endswith(".png"):
            seq = path[len("/evidence/") : -4]
            if not seq.isdigit():
                return None
            with self._lock:
                found = self.state.evidence_path(int(seq))
            return None if found is None else (found.read_bytes(), "image/png")
        return None

    def refusal(self, headers: Any, query: dict[str, list[str]]) -> tuple[int, str] | None:
        """Why a request is refused (status, message), or None when it may be answered."""
        if not self.remote:
            host = (headers.get("Host") or "").strip()
            name = host.rsplit(":", 1)[0] if not host.endswith("]") else host
            name = name.strip("[]")
            if name and not (is_loopback(name) or name == self.host):
                return 403, f"Host {host!r} refused: this dashboard serves its own machine only"
        if self.token is None:
            return None
        given = [v for v in query.get("token", [])]
        auth = headers.get("Authorization") or ""
        if auth.startswith("Bearer "):
            given.append(auth[7:].strip())
        for part in (headers.get("Cookie") or "").split(";"):
            k, _, v = part.strip().partition("=")
            if k == "bothrow_token":
                given.append(v)
        if any(hmac.compare_digest(g.encode(), self.token.encode()) for g in given):
            return None
        return 401, "this dashboard needs its token: open the URL 'bothrow' printed"


#: Served for a figure not drawn yet.
_DRAWING = (
    b'<svg xmlns="http://www.w3.org/2000/svg" width="640" height="120">'
    b'<text x="320" y="60" text-anchor="middle" fill="#666" font-family="sans-serif">'
    b"drawing\xe2\x80\xa6</text></svg>"
)


def _finite(x: Any) -> Any:
    """``x`` with every NaN or infinite float replaced by None (JSON has neither)."""
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_finite(v) for v in x]
    return x


def open_dashboard(store: str, run_id: int | None, bind: str, **kwargs: Any) -> Dashboard:
    """A :class:`Dashboard` on ``bind`` (``[HOST:]PORT``, see :func:`parse_bind`), not started."""
    host, port = parse_bind(bind)
    return Dashboard(store, run_id, host, port, **kwargs)
