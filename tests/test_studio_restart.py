"""A real `vinci studio` process killed with SIGKILL mid-session: nothing committed is lost."""

from __future__ import annotations

import os
import signal
import socket
import sqlite3
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

httpx = pytest.importorskip("httpx")
pytest.importorskip("uvicorn")

from vinci_cli.model import store as model_store  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start(db: Path, port: int, *args: str, token: str | None = None) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1"}
    proc = subprocess.Popen([sys.executable, "-m", "vinci_cli", "studio", "--port", str(port),
                             "--db", str(db), *args], cwd=ROOT, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    deadline = time.monotonic() + 90
    head = {"X-Vinci-Token": token} if token else {}
    while time.monotonic() < deadline:
        try:
            if httpx.get(f"http://127.0.0.1:{port}/api/health", timeout=1,
                         headers=head).status_code == 200:
                return proc
        except httpx.HTTPError:
            pass
        if proc.poll() is not None:
            raise AssertionError(proc.stdout.read().decode())
        time.sleep(0.2)
    proc.kill()
    raise AssertionError("the studio did not start in 90 s")


def test_sigkill_mid_session_loses_nothing_committed(tmp_path):
    db = tmp_path / "studio.sqlite"
    port = free_port()
    url = f"http://127.0.0.1:{port}"
    proc = start(db, port)
    try:
        sid = httpx.post(f"{url}/api/sessions", json={"participant": "t1"}).json()["id"]
        sent = []
        for i in range(20):
            rows = [[i, 1, 0], [2, 2, 0], [3, -1, 1]]
            r = httpx.post(f"{url}/api/sessions/{sid}/strokes", json={"strokes": rows})
            assert r.json() == {"rows": 3 * (i + 1)}
            sent += rows
        # keep writing from a thread while the process dies
        stop = threading.Event()
        acked = []

        def writer() -> None:
            while not stop.is_set():
                try:
                    r = httpx.post(f"{url}/api/sessions/{sid}/strokes",
                                   json={"strokes": [[7, 7, 0], [1, 1, 1]]}, timeout=5)
                except httpx.HTTPError:
                    return
                acked.append(r.json()["rows"])

        t = threading.Thread(target=writer)
        t.start()
        time.sleep(0.5)
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
        stop.set()
        t.join(10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
    assert acked, "no write was acknowledged before the kill"

    with sqlite3.connect(db) as con:
        assert con.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
        n = con.execute("SELECT count(*) FROM rows WHERE session=?", (sid,)).fetchone()[0]
    # every acknowledged write is there; at most the one in flight beyond it, whole
    assert n >= acked[-1] and (n - 60) % 2 == 0 and n - acked[-1] <= 2

    proc = start(db, port)
    try:
        d = httpx.get(f"{url}/api/sessions/{sid}").json()
        assert len(d["strokes"]) == n
        assert d["strokes"][:60] == [[float(v) for v in r] for r in sent]
        if model_store.default_available():
            r = httpx.post(f"{url}/api/sessions/{sid}/continue", json={"max_rows": 5,
                                                                         "seed": 1}, timeout=60)
            assert r.status_code == 200, r.text
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.wait(20)


def test_beyond_loopback_every_request_needs_the_printed_token(tmp_path):
    port = free_port()
    token = "s3cret-token-for-the-test"
    proc = start(tmp_path / "s.sqlite", port, "--host", "0.0.0.0", "--token", token,
                 token=token)
    try:
        url = f"http://127.0.0.1:{port}"
        assert httpx.get(f"{url}/api/health").status_code == 401
        assert httpx.get(f"{url}/").json()["field"] == "token"
        assert httpx.get(f"{url}/?token={token}").status_code == 200
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.wait(20)
    out = proc.stdout.read().decode()
    assert f":{port}/?token={token}" in out and "every request needs the token" in out


def test_a_random_token_beyond_loopback(tmp_path):
    port = free_port()
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen([sys.executable, "-m", "vinci_cli", "studio", "--port", str(port),
                             "--db", str(tmp_path / "s.sqlite"), "--host", "0.0.0.0"],
                            cwd=ROOT, env=env, stdout=subprocess.PIPE, text=True)
    try:
        line = proc.stdout.readline()
        assert "?token=" in line, line
        token = line.split("?token=")[1].split()[0]
        assert len(token) >= 24
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.wait(20)
