"""``bothrow learn --dashboard``: the page of the run being learnt, in a child process."""

from __future__ import annotations

import json
import re
import signal
import subprocess
import sys
import threading
import time
import urllib.error
import urllib.request
from pathlib import Path


def test_learn_serves_its_run_and_the_page_ends_with_it(tmp_path: Path) -> None:
    db = tmp_path / "t.db"
    cmd = [sys.executable, "-m", "bothrow.cli", "learn", "--cell", "sim:projectile"]
    cmd += ["--preset", "paper", "--refit-every", "0", "--pace", "0.2", "--store", str(db)]
    cmd += ["--dashboard", "127.0.0.1:0", "--quiet"]
    proc = subprocess.Popen(cmd, stderr=subprocess.PIPE, text=True)
    lines: list[str] = []
    found = threading.Event()

    def read() -> None:
        assert proc.stderr is not None
        for line in proc.stderr:
            lines.append(line)
            if "dashboard http://" in line:
                found.set()

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    try:
        assert found.wait(180), "no dashboard URL:\n" + "".join(lines)
        url = re.search(r"dashboard (http://\S+)", "".join(lines)).group(1)  # type: ignore[union-attr]
        assert url.startswith("http://127.0.0.1:")
        deadline = time.monotonic() + 60
        while True:
            with urllib.request.urlopen(url + "api/state", timeout=30) as r:
                state = json.load(r)
            if state["throws"] >= 2 or time.monotonic() > deadline:
                break
            time.sleep(0.3)
        assert state["run"]["id"] == 1 and state["run"]["preset"] == "paper"
        assert state["throws"] >= 2
        # Ctrl-C: the learner finishes its throw and stops; the page goes with it.
        proc.send_signal(signal.SIGINT)
        assert proc.wait(60) == 130
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    reader.join(10)
    assert proc.stderr is not None
    proc.stderr.close()
    deadline = time.monotonic() + 15
    while time.monotonic() < deadline:
        try:
            with urllib.request.urlopen(url + "api/state", timeout=2):
                pass
        except (urllib.error.URLError, ConnectionError):
            break
        time.sleep(0.2)
    else:
        raise AssertionError("the dashboard outlived 'bothrow learn'")
    text = "".join(lines)
    assert "interrupted" in text and "Traceback" not in text
