#!/usr/bin/env python3
"""Scale-out drill: three `fovea serve` replicas behind HAProxy under steady load survive a
rolling restart, a killed replica and a paused one.

    python3 bench/scale_out.py            # builds the release binary, installs haproxy if missing
    python3 bench/scale_out.py --quick    # shorter phases (drain delay 6 s, probes every 2 s)

The load balancer is set up as a Kubernetes Service behaves with `docker/k8s.yaml`'s probes:
health checks on `/readyz` every 5 s, a server out after 2 failures and back after 1 success,
1 s check timeout, and no retries (`retries 0`, no redispatch), so draining must be right on its
own. The load is `fovea loadtest` (closed loop, concurrency 8) over a mix of light and heavy
operations on real images from tests/data; each phase runs one loadtest and stops it with
SIGINT when the phase is over.

Per phase the drill prints what the client saw (requests sent, answered 200, answered 503 by
admission, failed: no answer, or an answer the load balancer made such as 502/503/504, or a
5xx of Fovea's other than 503; latency p50/p99), what the replicas counted in their `/metrics`
(summed over every process that lived in the phase: a replica's counters are read just before it
is stopped), and the verdict of the issue's acceptance line. Exit status 0 when all hold.

Only the Python standard library is used (no venv needed).
"""
import argparse
import base64
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
import urllib.error
import urllib.request

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
DATA = os.path.join(ROOT, "tests", "data")


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def http_get(url, timeout=1.0):
    """(status, body) or (None, error text)."""
    try:
        with urllib.request.urlopen(url, timeout=timeout) as r:
            return r.status, r.read().decode()
    except urllib.error.HTTPError as e:
        return e.code, e.read().decode(errors="replace")
    except Exception as e:  # connection refused, timeout, reset
        return None, str(e)


def parse_metrics(text):
    """POST /v1 answers by status, and the jobs a replica holds (running + queued)."""
    by_status, held = {}, 0
    for line in text.splitlines():
        if line.startswith("fovea_http_requests_total{") and 'method="POST"' in line:
            labels, value = line.rsplit(" ", 1)
            status = labels.split('status="')[1].split('"')[0]
            by_status[status] = by_status.get(status, 0) + int(float(value))
        elif line.startswith("fovea_jobs_busy_workers ") or line.startswith("fovea_jobs_queue_depth "):
            held += int(float(line.split()[1]))
    return by_status, held


class Replica:
    def __init__(self, name, binary, args, logdir):
        self.name, self.binary, self.args = name, binary, args
        self.port = free_port()
        self.log = open(os.path.join(logdir, f"{name}.log"), "ab")
        self.proc = None
        # Counts of the processes that ended in this phase, and the latest reading of the one
        # that runs (read at phase start, then as often as the drill looks).
        self.closed = {}
        self.last = {}
        self.held = 0

    @property
    def base(self):
        return f"http://127.0.0.1:{self.port}"

    def start(self):
        self.proc = subprocess.Popen(
            [self.binary, "serve", "--addr", f"127.0.0.1:{self.port}", *self.args],
            stdout=self.log, stderr=subprocess.STDOUT,
            env={**os.environ, "FOVEA_LOG_FORMAT": "json"},
        )
        self.last = {}
        deadline = time.time() + 30
        while time.time() < deadline:
            if http_get(self.base + "/readyz")[0] == 200:
                return
            time.sleep(0.05)
        raise RuntimeError(f"{self.name} did not become ready")

    def read(self):
        """Reads /metrics; False when the replica does not answer."""
        status, text = http_get(self.base + "/metrics", timeout=0.5)
        if status != 200:
            return False
        self.last, self.held = parse_metrics(text)
        return True

    def begin_phase(self):
        self.closed = {}
        self.read()
        self.base_counts = dict(self.last)

    def close_process(self, drained=False):
        """Folds the current process's counts (since phase start or its start) into `closed`.
        A drained process also answered the jobs it held at its last reading (200 assumed: the
        listener was closed, /metrics could no longer be read)."""
        base = getattr(self, "base_counts", {})
        for k, v in self.last.items():
            self.closed[k] = self.closed.get(k, 0) + v - base.get(k, 0)
        if drained:
            self.closed["200"] = self.closed.get("200", 0) + self.held
        self.base_counts, self.last = {}, {}

    def phase_counts(self):
        self.read()
        out = dict(self.closed)
        base = getattr(self, "base_counts", {})
        for k, v in self.last.items():
            out[k] = out.get(k, 0) + v - base.get(k, 0)
        return out


class HAProxy:
    def __init__(self, replicas, workdir, inter, fall, rise, check_timeout, server_timeout):
        self.port, self.stats_port = free_port(), free_port()
        # Active checks as the readiness probe does them; passively, the first refused or reset
        # connection marks a server down at once (a killed replica stops getting traffic
        # without waiting for two failed probes). Neither retries a request.
        servers = "\n".join(
            f"    server {r.name} 127.0.0.1:{r.port} check observe layer4 error-limit 1 on-error mark-down"
            for r in replicas)
        cfg = f"""global
    maxconn 4096
defaults
    mode http
    timeout connect 2s
    timeout client 120s
    timeout server {server_timeout}s
    retries 0
    option http-keep-alive
frontend fovea
    bind 127.0.0.1:{self.port}
    default_backend replicas
backend replicas
    balance roundrobin
    option httpchk GET /readyz
    http-check expect status 200
    timeout check {check_timeout}s
    default-server inter {inter}s fall {fall} rise {rise}
{servers}
listen stats
    bind 127.0.0.1:{self.stats_port}
    stats enable
    stats uri /stats
"""
        self.cfg = os.path.join(workdir, "haproxy.cfg")
        with open(self.cfg, "w") as f:
            f.write(cfg)
        self.log = open(os.path.join(workdir, "haproxy.log"), "ab")
        self.proc = subprocess.Popen(["haproxy", "-db", "-f", self.cfg], stdout=self.log, stderr=subprocess.STDOUT)
        self.events = []  # (time, server, status)
        self._stop = False
        self._status = {}
        threading.Thread(target=self._watch, daemon=True).start()

    def status(self, sessions=False):
        """Server -> state (UP, DOWN, ...), or -> current sessions (requests in flight to it)."""
        code, text = http_get(f"http://127.0.0.1:{self.stats_port}/stats;csv", timeout=1.0)
        if code != 200:
            return {}
        out = {}
        for line in text.splitlines():
            f = line.split(",")
            if len(f) > 17 and f[0] == "replicas" and f[1] not in ("BACKEND", "FRONTEND"):
                out[f[1]] = int(f[4] or 0) if sessions else f[17].split()[0]
        return out

    def _watch(self):
        while not self._stop:
            st = self.status()
            for name, s in st.items():
                if self._status.get(name) != s:
                    self.events.append((time.time(), name, s))
                    self._status[name] = s
            time.sleep(0.1)

    def wait(self, name, state, timeout=60):
        t = time.time()
        while time.time() - t < timeout:
            if self._status.get(name) == state:
                return time.time()
            time.sleep(0.05)
        raise RuntimeError(f"haproxy never saw {name} {state}")

    def first_event(self, name, state, after):
        for t, n, s in self.events:
            if n == name and s == state and t >= after:
                return t
        return None

    def stop(self):
        self._stop = True
        self.proc.terminate()
        self.proc.wait()


def b64(path):
    with open(path, "rb") as f:
        return {"data": base64.b64encode(f.read()).decode()}


def write_mix(workdir):
    """Light and heavy operations on real images, in proportions 4:2:1:1."""
    home = b64(os.path.join(DATA, "images", "home.jpg"))
    tsu = os.path.join(DATA, "middlebury-stereo", "tsukuba")
    dim = os.path.join(DATA, "middlebury-flow", "Dimetrodon")
    entries = [
        ("/v1/filter/gaussian", 4, {"image": home, "sigma": 2.0}),
        ("/v1/filter/rank", 2, {"image": home, "op": "median", "size": 5}),
        ("/v1/stereo/disparity", 1, {"left": b64(os.path.join(tsu, "imL.png")),
                                     "right": b64(os.path.join(tsu, "imR.png")), "max_disparity": 16}),
        ("/v1/flow/dense", 1, {"frame1": b64(os.path.join(dim, "frame10_gray.png")),
                               "frame2": b64(os.path.join(dim, "frame11_gray.png"))}),
    ]
    mix = []
    for i, (path, weight, body) in enumerate(entries):
        name = f"body{i}.json"
        with open(os.path.join(workdir, name), "w") as f:
            json.dump(body, f)
        mix.append({"path": path, "weight": weight, "body_file": name})
    p = os.path.join(workdir, "mix.json")
    with open(p, "w") as f:
        json.dump(mix, f)
    return p


class Load:
    """One `fovea loadtest` run, stopped with SIGINT."""

    def __init__(self, binary, url, mix, concurrency):
        self.t0 = time.time()
        self.proc = subprocess.Popen(
            [binary, "loadtest", "--url", url, "--mix", mix, "--concurrency", str(concurrency),
             "--duration", "3600", "--timeout", "120", "--json"],
            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)

    def stop(self):
        self.proc.send_signal(signal.SIGINT)
        out, _ = self.proc.communicate(timeout=180)
        return json.loads(out)


def summarise(report):
    st = {k: int(v) for k, v in report["statuses"].items()}
    proxy = {k: int(v) for k, v in report.get("proxy_statuses", {}).items()}
    ok, adm = st.get("200", 0), st.get("503", 0)
    fovea_5xx = sum(v for k, v in st.items() if k.startswith("5") and k != "503")
    failed = report["failed"] + sum(proxy.values()) + fovea_5xx
    other = report["answered"] - ok - adm - fovea_5xx
    return {
        "sent": report["sent"], "200": ok, "503": adm, "failed": failed, "other_4xx": other,
        "failures": report["failures"], "proxy": proxy,
        "p50": report["latency_ms"]["p50"], "p99": report["latency_ms"]["p99"],
    }


def print_phase(name, c, server, verdict, notes):
    print(f"\n## {name}")
    print(f"client: sent {c['sent']}, 200: {c['200']}, 503: {c['503']}, failed: {c['failed']}"
          f" (no answer {c['failures'] or 0}, load balancer {c['proxy'] or 0}), other: {c['other_4xx']};"
          f" latency p50 {c['p50']:.1f} ms, p99 {c['p99']:.1f} ms")
    print(f"replicas' /metrics: 200: {server.get('200', 0)}, 503: {server.get('503', 0)},"
          f" all POST answers: {sum(server.values())}")
    for n in notes:
        print(n)
    print(("HOLDS: " if verdict[0] else "FAILS: ") + verdict[1])


def server_total(replicas):
    tot = {}
    for r in replicas:
        for k, v in r.phase_counts().items():
            tot[k] = tot.get(k, 0) + v
    return tot


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="short probes and drain delay (not the k8s timings)")
    ap.add_argument("--binary", default=os.environ.get("FOVEA_BIN"))
    ap.add_argument("--concurrency", type=int, default=8)
    ap.add_argument("--pause", type=float, default=20.0)
    args = ap.parse_args()

    if shutil.which("haproxy") is None:
        print("installing haproxy (Debian package)", flush=True)
        sudo = [] if os.geteuid() == 0 else ["sudo"]
        subprocess.run(sudo + ["apt-get", "install", "-y", "haproxy"], check=False,
                       stdout=subprocess.DEVNULL)
        if shutil.which("haproxy") is None:
            subprocess.check_call(sudo + ["apt-get", "update"], stdout=subprocess.DEVNULL)
            subprocess.check_call(sudo + ["apt-get", "install", "-y", "haproxy"], stdout=subprocess.DEVNULL)
    binary = args.binary
    if not binary:
        subprocess.check_call(["cargo", "build", "--release", "--quiet"], cwd=ROOT)
        target = os.environ.get("CARGO_TARGET_DIR", os.path.join(ROOT, "target"))
        binary = os.path.join(target, "release", "fovea")

    # docker/k8s.yaml: readinessProbe periodSeconds 5, failureThreshold 2, timeoutSeconds 1.
    inter, fall, rise, check_timeout = (2, 2, 1, 1) if args.quick else (5, 2, 1, 1)
    drain = 6 if args.quick else 15
    deadline_s = 30
    workdir = tempfile.mkdtemp(prefix="fovea-drill-")
    serve_args = ["--workers", "2", "--queue", "8", "--deadline-ms", str(deadline_s * 1000),
                  "--drain-delay", str(drain)]
    replicas = [Replica(f"r{i}", binary, serve_args, workdir) for i in range(3)]
    for r in replicas:
        r.start()
    lb = HAProxy(replicas, workdir, inter, fall, rise, check_timeout, server_timeout=deadline_s + 5)
    url = f"http://127.0.0.1:{lb.port}"
    for r in replicas:
        lb.wait(r.name, "UP", timeout=30)
    mix = write_mix(workdir)
    print(f"# Scale-out drill: 3 replicas (2 workers, queue 8, drain delay {drain} s) behind HAProxy"
          f" (check /readyz every {inter} s, fall {fall}, rise {rise}, timeout {check_timeout} s, retries 0);"
          f" fovea loadtest closed loop, concurrency {args.concurrency}, mix gaussian:median:disparity:flow 4:2:1:1")
    print(f"work dir (logs, haproxy.cfg): {workdir}")
    results = []
    try:
        # Warm-up: every replica serves every operation once.
        warm = Load(binary, url, mix, args.concurrency)
        time.sleep(3)
        warm.stop()

        # 1. Rolling restart.
        for r in replicas:
            r.begin_phase()
        load = Load(binary, url, mix, args.concurrency)
        time.sleep(3)
        notes = []
        for r in replicas:
            t_term = time.time()
            r.read()
            r.proc.send_signal(signal.SIGTERM)
            t_503 = None
            while r.proc.poll() is None:
                if t_503 is None and http_get(r.base + "/readyz", timeout=0.5)[0] == 503:
                    t_503 = time.time()
                r.read()
                time.sleep(0.2)
            code = r.proc.returncode
            t_exit = time.time()
            down = lb.first_event(r.name, "DOWN", t_term)
            r.close_process(drained=(code == 0))
            notes.append(f"{r.name}: SIGTERM -> /readyz 503 after {((t_503 or t_exit) - t_term):.2f} s,"
                         f" load balancer DOWN after {(down - t_term) if down else float('nan'):.1f} s,"
                         f" exit {code} after {t_exit - t_term:.1f} s (held {r.held} jobs at its last reading)")
            r.start()
            lb.wait(r.name, "UP", timeout=60)
        time.sleep(3)
        c = summarise(load.stop())
        server = server_total(replicas)
        exits_ok = all(" exit 0 " in n for n in notes)
        verdict = (c["failed"] == 0 and exits_ok,
                   f"rolling restart: {c['failed']} failed requests (acceptance: 0), every replica exited 0: {exits_ok}")
        print_phase("1. Rolling restart (SIGTERM each replica in turn, restart it)", c, server, verdict, notes)
        results.append(verdict[0])

        # 2. One replica killed mid-load.
        for r in replicas:
            r.begin_phase()
        load = Load(binary, url, mix, args.concurrency)
        time.sleep(5)
        victim = replicas[1]
        victim.read()
        in_flight = lb.status(sessions=True).get(victim.name, 0)
        t_kill = time.time()
        victim.proc.send_signal(signal.SIGKILL)
        victim.proc.wait()
        held = victim.held
        victim.close_process()
        down = lb.wait(victim.name, "DOWN", timeout=60)
        time.sleep(2)
        victim.start()
        lb.wait(victim.name, "UP", timeout=60)
        time.sleep(5)
        c = summarise(load.stop())
        server = server_total(replicas)
        window = inter * fall + check_timeout
        bound = 2 + 8  # its workers + queue
        verdict = (c["failed"] <= bound and down - t_kill <= window,
                   f"killed replica: {c['failed']} failed (acceptance: at most what it could hold, workers + queue"
                   f" = {bound}); it held {held} jobs (running + queued) at its last reading before the kill, and"
                   f" HAProxy had {in_flight} requests in flight to it;"
                   f" load balancer DOWN after {down - t_kill:.1f} s (probe interval x fall + timeout = {window} s)")
        print_phase("2. One replica killed (SIGKILL) mid-load, then restarted", c, server, verdict,
                    [f"{victim.name}: answers between its last /metrics reading and the kill are not in the replicas' sum"])
        results.append(verdict[0])

        # 3. One replica paused for 20 s.
        for r in replicas:
            r.begin_phase()
        load = Load(binary, url, mix, args.concurrency)
        time.sleep(5)
        victim = replicas[2]
        victim.read()
        before = sum(victim.last.values())
        t_stop = time.time()
        victim.proc.send_signal(signal.SIGSTOP)
        time.sleep(args.pause)
        victim.proc.send_signal(signal.SIGCONT)
        t_cont = time.time()
        down = lb.first_event(victim.name, "DOWN", t_stop)
        lb.wait(victim.name, "UP", timeout=60)
        t_up = time.time()
        victim.read()
        at_up = sum(victim.last.values())
        time.sleep(5)
        victim.read()
        after = sum(victim.last.values())
        c = summarise(load.stop())
        server = server_total(replicas)
        answered_all = c["sent"] == c["200"] + c["503"] + c["failed"] + c["other_4xx"]
        returns = after > at_up
        verdict = (answered_all and returns,
                   f"paused replica: every request accounted for ({c['sent']} sent = {c['200']} + {c['503']} + "
                   f"{c['failed']} failed + {c['other_4xx']}): {answered_all}; traffic back after resume:"
                   f" {after - at_up} answers in the 5 s after it was UP again")
        print_phase(f"3. One replica paused (SIGSTOP) for {args.pause:.0f} s, then resumed", c, server, verdict,
                    [f"{victim.name}: load balancer DOWN after {(down - t_stop) if down else float('nan'):.1f} s,"
                     f" UP {t_up - t_cont:.1f} s after SIGCONT; it had answered {before} before the pause"])
        results.append(verdict[0])
    finally:
        for r in replicas:
            if r.proc and r.proc.poll() is None:
                r.proc.send_signal(signal.SIGCONT)
                r.proc.kill()
        lb.stop()
    print("\nall hold" if all(results) else "\nsome do not hold")
    return 0 if all(results) else 1


if __name__ == "__main__":
    sys.exit(main())
