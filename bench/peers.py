"""Shared helpers of the peer comparisons in bench/: the Python venv, a best-of timer and a
Fovea service started from this checkout.

`ensure_venv(packages)` re-executes the calling script inside bench/.venv (created on first use
with the given pip packages) unless they are already importable, so every script works on a
fresh machine with only `python3`.
"""
import base64
import json
import os
import socket
import subprocess
import sys
import time
import urllib.request

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)


def ensure_venv(modules=("cv2", "numpy"), packages=("numpy", "opencv-python-headless")):
    """Runs the calling script in bench/.venv when `modules` are not importable."""
    try:
        for m in modules:
            __import__(m)
        return
    except ImportError:
        pass
    venv = os.path.join(HERE, ".venv")
    py = os.path.join(venv, "bin", "python")
    if not os.path.exists(py):
        subprocess.check_call([sys.executable, "-m", "venv", venv])
    subprocess.check_call([py, "-m", "pip", "install", "-q", *packages])
    os.execv(py, [py] + sys.argv)


def best_of(f, n=7):
    """The shortest of `n` timed calls of `f` after one warm-up, in milliseconds."""
    f()
    best = float("inf")
    for _ in range(n):
        t = time.perf_counter()
        f()
        best = min(best, time.perf_counter() - t)
    return best * 1e3


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Service:
    """`cargo run --release -- serve` on a free loopback port (built first), stopped on exit.
    `FOVEA_EXE=<path>` runs that binary instead, unbuilt (e.g. a copy of an earlier build, for
    before / after tables)."""

    def __init__(self, workers=1):
        self.port = free_port()
        exe = os.environ.get("FOVEA_EXE")
        if not exe:
            subprocess.check_call(["cargo", "build", "--release", "--quiet"], cwd=ROOT)
            target = os.environ.get("CARGO_TARGET_DIR", os.path.join(ROOT, "target"))
            exe = os.path.join(target, "release", "fovea")
        env = dict(os.environ, RUST_LOG="warn")
        self.proc = subprocess.Popen(
            [exe, "serve", "--addr", f"127.0.0.1:{self.port}", "--workers", str(workers), "--drain-delay", "0"],
            cwd=ROOT,
            env=env,
            stdout=subprocess.DEVNULL,
        )
        deadline = time.time() + 30
        while time.time() < deadline:
            try:
                urllib.request.urlopen(f"http://127.0.0.1:{self.port}/healthz", timeout=1)
                return
            except OSError:
                time.sleep(0.1)
        self.proc.kill()
        raise RuntimeError("the service did not start")

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.proc.terminate()
        self.proc.wait(timeout=10)

    def post(self, path, body):
        """POSTs JSON; returns (answer object, Server-Timing phases in ms)."""
        req = urllib.request.Request(
            f"http://127.0.0.1:{self.port}{path}",
            data=json.dumps(body).encode(),
            headers={"content-type": "application/json"},
        )
        with urllib.request.urlopen(req, timeout=120) as r:
            timing = r.headers.get("server-timing", "")
            answer = json.loads(r.read())
        phases = {}
        for part in timing.split(","):
            name, _, dur = part.strip().partition(";dur=")
            if dur:
                phases[name] = float(dur)
        return answer, phases

    def kernel_ms(self, path, body, n=7):
        """The best `kernel` phase of `n` requests (after one warm-up), and the last answer."""
        answer, _ = self.post(path, body)
        best = float("inf")
        for _ in range(n):
            answer, phases = self.post(path, body)
            best = min(best, phases["kernel"])
        return best, answer


def b64(data):
    return base64.b64encode(data).decode()
