"""`doorqual serve` as a user runs it: the loopback rule, one URL printed, the UI behind the
proxy, and a clean stop on SIGTERM (the worker it started goes too)."""
from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time

import httpx

from app.cli import main


def test_binding_beyond_loopback_needs_an_account(tmp_path, capsys):
    data = str(tmp_path / "data")
    assert main(["serve", "--host", "0.0.0.0", "--data", data]) == 2
    err = capsys.readouterr().err.strip()
    assert "doorqual user add NAME" in err and len(err.splitlines()) == 1
    assert main(["serve", "--port", "70000", "--data", data]) == 2
    capsys.readouterr()


def test_serving_without_an_account_or_no_login_is_refused(tmp_path, capsys):
    assert main(["serve", "--port", "0", "--data", str(tmp_path / "data")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "doorqual user add NAME" in err and "--no-login" in err


def _children(pid: int) -> list[int]:
    try:
        with open(f"/proc/{pid}/task/{pid}/children") as handle:
            return [int(p) for p in handle.read().split()]
    except OSError:
        return []


def test_serve_prints_one_url_proxies_the_ui_and_stops_on_sigterm(tmp_path):
    env = {**os.environ, "MUJOCO_GL": "osmesa", "OMP_NUM_THREADS": "1"}
    process = subprocess.Popen(
        [sys.executable, "-m", "app.cli", "serve", "--no-login", "--port", "0", "--data", str(tmp_path / "data")],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
    )
    try:
        url, printed = None, []
        deadline = time.monotonic() + 60
        while url is None and time.monotonic() < deadline:
            line = process.stdout.readline()
            printed.append(line)
            if not line and process.poll() is not None:
                raise AssertionError(f"serve exited early: {process.stderr.read()}")
            if line.startswith("doorqual is serving"):
                url = line.rsplit(" ", 1)[1].strip()
        assert url and url.startswith("http://127.0.0.1:")
        health = httpx.get(url + "api/v1/health", timeout=10).json()
        assert health["status"] == "ok" and health["login_required"] is False
        page = httpx.get(url, timeout=10)  # loopback, no accounts: the local user, no login
        assert page.status_code == 200 and "<title>Viser</title>" in page.text
        workers = _children(process.pid)
        assert workers, "serve started no worker process"
    finally:
        process.send_signal(signal.SIGTERM)
        code = process.wait(30)
    assert code == 0
    # One address to open, and no other port (viser's own, behind the proxy) on the screen.
    out, err = "".join(printed) + process.stdout.read(), process.stderr.read()
    shown = (out + err).replace(url, "URL")
    assert not re.findall(r"(?:https?://|ws://|:)(\d{4,5})\b", shown), shown
    assert "no login for requests from this machine" in err
    for pid in workers:
        assert not os.path.exists(f"/proc/{pid}") or open(f"/proc/{pid}/stat").read().split()[2] == "Z"
