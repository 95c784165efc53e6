"""Per-call time of Fovea's inference engine (tract) beside onnxruntime, interleaved.

    python3 bench/infer_percall.py [--rounds 7] [--calls 300] [--batch 1,8,32] [--model digits] [--dev]

Builds `benches/infer_calls.rs` with the release profile (`cargo build --release --bench
infer_calls`) and keeps it running in its serve mode (`FOVEA_INFER_CALLS=serve`); then for each
batch size, `rounds` times in turn: onnxruntime (in process, 1 intra-op thread, the same `models/<model>.onnx`) runs `calls` calls on the batch, then the
engine runs `calls` calls of `Model::run` (input check, run, output copy) on the same inputs.
Each side's figure is the best over the rounds of its per-round median, so a burst of load from
other processes hurts neither side more than the other. `--dev`: the dev profile instead
(dependencies such as tract at opt-level 3, Fovea itself at 1). Prints the machine's load (`uptime`)
before and after. Inputs: the first `batch` held-out digits (tests/data/digits), or for
`denoise` `batch` copies of a 64x64 ramp (the bench builds the same).
"""
import json
import os
import statistics
import subprocess
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import peers  # noqa: E402

peers.ensure_venv(("numpy", "onnxruntime"), ("numpy", "onnxruntime"))

import numpy as np  # noqa: E402
import onnxruntime as ort  # noqa: E402


def arg(name, default):
    return sys.argv[sys.argv.index(name) + 1] if name in sys.argv else default


def inputs(model, batch):
    if model == "digits":
        d = os.path.join(peers.ROOT, "tests", "data", "digits")
        x = np.fromfile(os.path.join(d, "heldout_8x8_f32le.bin"), dtype="<f4").reshape(-1, 1, 8, 8)
        return np.ascontiguousarray(x[:batch])
    ramp = np.tile((np.arange(64) / 64.0).astype(np.float32), (64, 1))
    return np.ascontiguousarray(np.broadcast_to(ramp, (batch, 1, 64, 64)))


def bench_exe():
    """Builds benches/infer_calls.rs (release profile unless --dev) and returns its executable."""
    profile = [] if "--dev" in sys.argv else ["--release"]
    out = subprocess.run(["cargo", "build", *profile, "--bench", "infer_calls", "--message-format=json"],
                         cwd=peers.ROOT, check=True, capture_output=True, text=True).stdout
    for line in out.splitlines():
        msg = json.loads(line)
        if msg.get("reason") == "compiler-artifact" and msg["target"]["name"] == "infer_calls" \
                and msg.get("executable"):
            return msg["executable"]
    raise SystemExit("cargo did not report the infer_calls bench executable")


def main():
    rounds = int(arg("--rounds", 7))
    calls = int(arg("--calls", 300))
    model = arg("--model", "digits")
    batches = [int(b) for b in arg("--batch", "1,8,32").split(",")]
    tract = subprocess.Popen([bench_exe(), "--bench"], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
                             cwd=peers.ROOT, env=dict(os.environ, FOVEA_INFER_CALLS="serve"))
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 1
    opts.inter_op_num_threads = 1
    sess = ort.InferenceSession(os.path.join(peers.ROOT, "models", f"{model}.onnx"), opts,
                                providers=["CPUExecutionProvider"])
    name = sess.get_inputs()[0].name
    print("load before:", subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip())
    print(f"onnxruntime {ort.__version__}, model {model}, {rounds} rounds of {calls} calls per side")
    print("| batch | tract us/call | onnxruntime us/call | tract / ort |")
    print("|---|---|---|---|")
    for b in batches:
        x = inputs(model, b)
        ort_best, tract_best = float("inf"), float("inf")
        for _ in range(rounds):
            times = []
            sess.run(None, {name: x})
            for _ in range(calls):
                t = time.perf_counter()
                sess.run(None, {name: x})
                times.append(time.perf_counter() - t)
            ort_best = min(ort_best, statistics.median(times) * 1e6)
            tract.stdin.write(f"{model} {b} {calls}\n")
            tract.stdin.flush()
            median_us, _min_us = map(float, tract.stdout.readline().split())
            tract_best = min(tract_best, median_us)
        print(f"| {b} | {tract_best:.1f} | {ort_best:.1f} | {tract_best / ort_best:.2f} |", flush=True)
    tract.stdin.close()
    tract.wait()
    print("load after:", subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip())


if __name__ == "__main__":
    main()
