"""NVIDIA's Triton HTTP client (`tritonclient[http]` from PyPI), unchanged, against Fovea.

    python3 bench/triton_client.py                  # builds and starts the release server
    python3 bench/triton_client.py --bin PATH       # starts that binary (.ci/run: the debug build)
    python3 bench/triton_client.py --url HOST:PORT  # a running server

Checks, with the client's own API: is_server_live, is_server_ready, is_model_ready,
get_model_metadata; infer on `digits` with InferInput.set_data_from_numpy both as JSON and with
binary_data=True, outputs requested with InferRequestedOutput(binary_data=True) (and as JSON)
and read back with as_numpy; the request id echoed; errors (unknown model, wrong shape, wrong
datatype) raise InferenceServerException carrying the server's message. Exits non-zero on the
first failure. Runs in bench/.venv-triton (made on first use).
"""
import os
import subprocess
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)


def ensure_venv():
    try:
        import numpy  # noqa: F401
        import tritonclient.http  # noqa: F401
        return
    except ImportError:
        pass
    venv = os.path.join(HERE, ".venv-triton")
    py = os.path.join(venv, "bin", "python")
    if not os.path.exists(py):
        subprocess.check_call([sys.executable, "-m", "venv", venv])
    subprocess.check_call([py, "-m", "pip", "install", "-q", "numpy", "tritonclient[http]"])
    os.execv(py, [py] + sys.argv)


ensure_venv()

import numpy as np  # noqa: E402
import tritonclient.http as httpclient  # noqa: E402
from tritonclient.utils import InferenceServerException  # noqa: E402

sys.path.insert(0, HERE)
import peers  # noqa: E402


def heldout():
    d = os.path.join(ROOT, "tests", "data", "digits")
    x = np.fromfile(os.path.join(d, "heldout_8x8_f32le.bin"), dtype="<f4").reshape(-1, 1, 8, 8)
    y = np.fromfile(os.path.join(d, "heldout_labels_u8.bin"), dtype=np.uint8)
    return x, y


def expect_error(what, f, fragment):
    try:
        f()
    except InferenceServerException as e:
        msg = e.message()
        assert fragment in msg, f"{what}: the exception says {msg!r}, not {fragment!r}"
        print(f"ok   {what}: InferenceServerException({msg!r})")
        return
    raise AssertionError(f"{what}: no exception")


def run(url):
    c = httpclient.InferenceServerClient(url=url)
    assert c.is_server_live(), "is_server_live"
    assert c.is_server_ready(), "is_server_ready"
    assert c.is_model_ready("digits"), "is_model_ready(digits)"
    assert not c.is_model_ready("no-such-model"), "is_model_ready(no-such-model)"
    print("ok   is_server_live, is_server_ready, is_model_ready")
    meta = c.get_model_metadata("digits")
    assert meta["inputs"] == [{"name": "input", "datatype": "FP32", "shape": [-1, 1, 8, 8]}], meta
    assert meta["outputs"] == [{"name": "probabilities", "datatype": "FP32", "shape": [-1, 10]}], meta
    print(f"ok   get_model_metadata: {meta}")
    server = c.get_server_metadata()
    print(f"ok   get_server_metadata: {server}")

    x, y = heldout()
    batch = x[:32]
    answers = {}
    for binary_in in (False, True):
        for binary_out in (False, True):
            inp = httpclient.InferInput("input", list(batch.shape), "FP32")
            inp.set_data_from_numpy(batch, binary_data=binary_in)
            out = httpclient.InferRequestedOutput("probabilities", binary_data=binary_out)
            r = c.infer("digits", [inp], outputs=[out], request_id=f"t-{binary_in}-{binary_out}")
            p = r.as_numpy("probabilities")
            assert p.shape == (32, 10) and p.dtype == np.float32, (p.shape, p.dtype)
            assert r.get_response()["id"] == f"t-{binary_in}-{binary_out}", r.get_response()
            acc = float((p.argmax(1) == y[:32]).mean())
            assert acc >= 0.9, acc
            answers[(binary_in, binary_out)] = p
            print(f"ok   infer binary_data={binary_in}, InferRequestedOutput(binary_data={binary_out}): "
                  f"{acc * 32:.0f}/32 right, id echoed")
    ref = answers[(True, True)]
    for k, p in answers.items():
        assert np.array_equal(p, ref), f"{k} differs from binary/binary by {np.abs(p - ref).max()}"
    print("ok   the four encodings give identical outputs")
    # No outputs named: every output, read back by name.
    inp = httpclient.InferInput("input", [1, 1, 8, 8], "FP32")
    inp.set_data_from_numpy(x[:1], binary_data=True)
    r = c.infer("digits", [inp])
    assert r.as_numpy("probabilities").shape == (1, 10)
    print("ok   infer without outputs: all outputs")

    def bad_model():
        c.infer("no-such-model", [inp])

    def bad_shape():
        i = httpclient.InferInput("input", [1, 1, 8, 7], "FP32")
        i.set_data_from_numpy(np.zeros((1, 1, 8, 7), np.float32), binary_data=True)
        c.infer("digits", [i])

    def bad_type():
        i = httpclient.InferInput("input", [1, 1, 8, 8], "INT64")
        i.set_data_from_numpy(np.zeros((1, 1, 8, 8), np.int64), binary_data=False)
        c.infer("digits", [i])

    expect_error("unknown model", bad_model, 'unknown model "no-such-model"')
    expect_error("wrong shape", bad_shape, "expected shape [-1, 1, 8, 8], received [1, 1, 8, 7]")
    expect_error("wrong datatype", bad_type, "expected datatype FP32, received INT64")
    expect_error("unknown model metadata", lambda: c.get_model_metadata("no-such-model"), "unknown model")
    c.close()


def serve_binary(exe):
    """Starts `exe serve` on a free loopback port; returns (process, port)."""
    import time
    import urllib.request

    port = peers.free_port()
    proc = subprocess.Popen([exe, "serve", "--addr", f"127.0.0.1:{port}", "--drain-delay", "0"],
                            cwd=ROOT, env=dict(os.environ, FOVEA_LOG="warn"), stdout=subprocess.DEVNULL)
    deadline = time.time() + 60
    while time.time() < deadline:
        try:
            urllib.request.urlopen(f"http://127.0.0.1:{port}/readyz", timeout=1)
            return proc, port
        except OSError:
            if proc.poll() is not None:
                raise RuntimeError(f"{exe} exited with {proc.returncode}")
            time.sleep(0.1)
    proc.kill()
    raise RuntimeError("the service did not start")


def main():
    if "--url" in sys.argv:
        run(sys.argv[sys.argv.index("--url") + 1])
    elif "--bin" in sys.argv:
        proc, port = serve_binary(sys.argv[sys.argv.index("--bin") + 1])
        try:
            run(f"127.0.0.1:{port}")
        finally:
            proc.terminate()
            proc.wait(timeout=30)
    else:
        with peers.Service(workers=2) as s:
            run(f"127.0.0.1:{s.port}")
    print("triton client: all checks passed")


if __name__ == "__main__":
    main()
