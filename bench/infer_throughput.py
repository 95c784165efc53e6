"""Throughput of /v2/models/digits/infer with JSON and with binary tensors, beside onnxruntime.

    python3 bench/infer_throughput.py [--requests 2000] [--concurrency 4] [--batch 1,8,32] [--bin PATH]

Starts the release server (2 workers; `--bin PATH`: that binary instead, e.g. the dev build), then per batch size sends the same held-out digits with
JSON tensors and with Triton's binary extension (binary output too) from `concurrency` keep-alive
connections; reports requests/s, p50 and p99 latency, and the binary / JSON ratios. Beside it:
the server's own `kernel` time per call (Server-Timing, median) and onnxruntime's in-process
time for the same model and batch (1 thread, median of 300 calls), and their ratio
(tract / onnxruntime). Uses bench/.venv (numpy, onnxruntime).

Dynamic batching's ceiling: merging k batch-1 requests into one batch-k call can save at most
their kernel time minus one batch-k call; the HTTP, JSON and tensor copies stay per request. The
last lines print the kernel's share of the 2 workers' time per batch-1 request (kernel ms x req/s
/ 2000) and the kernel time per sample at each batch, so the best throughput gain merging could
give is bounded by 1 / (1 - share x (1 - per-sample(k) / per-sample(1))).
"""
import contextlib
import http.client
import json
import os
import statistics
import subprocess
import sys
import threading
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import peers  # noqa: E402

peers.ensure_venv(("numpy", "onnxruntime"), ("numpy", "onnxruntime"))

import numpy as np  # noqa: E402
import onnxruntime as ort  # noqa: E402


def arg(name, default):
    return sys.argv[sys.argv.index(name) + 1] if name in sys.argv else default


def bodies(x):
    n = x.shape[0]
    js = json.dumps({"inputs": [{"name": "input", "shape": list(x.shape), "datatype": "FP32",
                                 "data": x.ravel().tolist()}]}).encode()
    raw = x.astype("<f4").tobytes()
    head = json.dumps({"inputs": [{"name": "input", "shape": list(x.shape), "datatype": "FP32",
                                   "parameters": {"binary_data_size": len(raw)}}],
                       "outputs": [{"name": "probabilities", "parameters": {"binary_data": True}}]}).encode()
    return (js, {"content-type": "application/json"}), \
        (head + raw, {"content-type": "application/octet-stream", "Inference-Header-Content-Length": str(len(head))}), n


def drive(port, body, headers, requests, concurrency):
    lat, kernel = [], []
    lock = threading.Lock()
    left = [requests]

    def worker():
        c = http.client.HTTPConnection("127.0.0.1", port, timeout=60)
        while True:
            with lock:
                if left[0] == 0:
                    break
                left[0] -= 1
            t = time.perf_counter()
            c.request("POST", "/v2/models/digits/infer", body=body, headers=headers)
            r = c.getresponse()
            r.read()
            dt = time.perf_counter() - t
            assert r.status == 200, r.status
            k = [p for p in r.getheader("server-timing", "").split(",") if "kernel" in p]
            with lock:
                lat.append(dt)
                if k:
                    kernel.append(float(k[0].split("dur=")[1]))
        c.close()

    threads = [threading.Thread(target=worker) for _ in range(concurrency)]
    t0 = time.perf_counter()
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    wall = time.perf_counter() - t0
    lat.sort()
    return {"rps": requests / wall, "p50": lat[len(lat) // 2] * 1e3, "p99": lat[int(len(lat) * 0.99) - 1] * 1e3,
            "kernel": statistics.median(kernel)}


@contextlib.contextmanager
def binary_service(exe, workers=2):
    """`exe serve` on a free loopback port (2 workers), stopped on exit."""
    import types
    import urllib.request

    port = peers.free_port()
    proc = subprocess.Popen([exe, "serve", "--addr", f"127.0.0.1:{port}", "--workers", str(workers),
                             "--drain-delay", "0"], cwd=peers.ROOT, env=dict(os.environ, FOVEA_LOG="warn"),
                            stdout=subprocess.DEVNULL)
    try:
        deadline = time.time() + 60
        while True:
            try:
                urllib.request.urlopen(f"http://127.0.0.1:{port}/healthz", timeout=1)
                break
            except OSError:
                if time.time() > deadline or proc.poll() is not None:
                    raise RuntimeError("the service did not start")
                time.sleep(0.1)
        yield types.SimpleNamespace(port=port)
    finally:
        proc.terminate()
        proc.wait(timeout=30)


def main():
    requests = int(arg("--requests", 2000))
    conc = int(arg("--concurrency", 4))
    batches = [int(b) for b in arg("--batch", "1,8,32").split(",")]
    d = os.path.join(peers.ROOT, "tests", "data", "digits")
    x = np.fromfile(os.path.join(d, "heldout_8x8_f32le.bin"), dtype="<f4").reshape(-1, 1, 8, 8)
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 1
    sess = ort.InferenceSession(os.path.join(peers.ROOT, "models", "digits.onnx"), opts,
                                providers=["CPUExecutionProvider"])
    service = binary_service(arg("--bin", None)) if "--bin" in sys.argv else peers.Service(workers=2)
    with service as s:
        print(f"| batch | tensors | req/s | p50 ms | p99 ms | tract kernel ms | onnxruntime ms | tract / ort |")
        print("|---|---|---|---|---|---|---|---|")
        per_batch = {}
        for b in batches:
            xb = np.ascontiguousarray(x[:b])
            times = []
            for _ in range(300):
                t = time.perf_counter()
                sess.run(None, {"input": xb})
                times.append(time.perf_counter() - t)
            ort_ms = statistics.median(times) * 1e3
            (js, jh), (bn, bh), _ = bodies(xb)
            drive(s.port, js, jh, 100, conc)  # warm-up
            res = {}
            per_batch[b] = res
            for name, (body, headers) in (("JSON", (js, jh)), ("binary", (bn, bh))):
                res[name] = r = drive(s.port, body, headers, requests, conc)
                print(f"| {b} | {name} | {r['rps']:.0f} | {r['p50']:.2f} | {r['p99']:.2f} | {r['kernel']:.4f} | "
                      f"{ort_ms:.4f} | {r['kernel'] / ort_ms:.2f} |")
            print(f"| {b} | binary / JSON | {res['binary']['rps'] / res['JSON']['rps']:.2f} | | "
                  f"{res['binary']['p99'] / res['JSON']['p99']:.2f} | | | |")
    if 1 in per_batch:
        one = per_batch[1]["binary"]
        share = one["kernel"] * one["rps"] / 2000.0
        print(f"\ndynamic batching ceiling (binary tensors): the kernel is {share * 100:.1f} % of the 2 workers' "
              f"time per batch-1 request")
        for b, res in sorted(per_batch.items()):
            per = res["binary"]["kernel"] / b
            gain = 1.0 / (1.0 - share * (1.0 - per / one["kernel"]))
            print(f"  batch {b}: kernel {per * 1e3:.1f} us per sample; merging batch-1 requests into batch {b} "
                  f"could raise requests/s by at most x{gain:.3f}")


if __name__ == "__main__":
    main()
