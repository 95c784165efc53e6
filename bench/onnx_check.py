"""Builds the ONNX model of the engine's reference test and its expected outputs with onnxruntime.

    python3 bench/onnx_check.py          # rewrites tests/data/onnx/ (fixed seed)
    python3 bench/onnx_check.py --time   # also times onnxruntime on models/digits.onnx

The model (opset 13, batch dimension symbolic, run with batch 2): Conv 3x3 pad 1 (3 -> 8),
BatchNormalization, Relu, Conv 3x3 dilation 2 pad 2 (8 -> 8), Relu, MaxPool 2x2, Flatten, Gemm
(288 -> 10, transB = 1), Softmax. Written to tests/data/onnx/check.onnx with the input
(`input_f32le.bin`, shape [2, 3, 12, 12]) and onnxruntime's output (`expected_f32le.bin`,
shape [2, 10]); `cargo test --lib infer` checks tract's answer is within 1e-4 of it. Also
`types.onnx` (UINT8 and INT64 inputs) for the /v2 route tests, served with --models.
"""
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import peers  # noqa: E402

peers.ensure_venv(("onnx", "onnxruntime", "numpy"), ("numpy", "onnx", "onnxruntime"))

import numpy as np  # noqa: E402
import onnx  # noqa: E402
import onnxruntime as ort  # noqa: E402
from onnx import TensorProto, helper, numpy_helper  # noqa: E402

OUT = os.path.join(peers.ROOT, "tests", "data", "onnx")


def build():
    rng = np.random.default_rng(11)
    f = lambda *s: rng.standard_normal(s).astype(np.float32)  # noqa: E731
    inits = [
        numpy_helper.from_array(f(8, 3, 3, 3) * 0.4, "c1.W"),
        numpy_helper.from_array(f(8) * 0.1, "c1.b"),
        numpy_helper.from_array((1 + 0.2 * f(8)).astype(np.float32), "bn.scale"),
        numpy_helper.from_array(f(8) * 0.1, "bn.bias"),
        numpy_helper.from_array(f(8) * 0.2, "bn.mean"),
        numpy_helper.from_array((0.5 + rng.random(8)).astype(np.float32), "bn.var"),
        numpy_helper.from_array(f(8, 8, 3, 3) * 0.2, "c2.W"),
        numpy_helper.from_array(f(8) * 0.1, "c2.b"),
        numpy_helper.from_array(f(10, 288) * 0.1, "fc.W"),
        numpy_helper.from_array(f(10) * 0.1, "fc.b"),
    ]
    nodes = [
        helper.make_node("Conv", ["input", "c1.W", "c1.b"], ["a"], kernel_shape=[3, 3], pads=[1, 1, 1, 1]),
        helper.make_node("BatchNormalization", ["a", "bn.scale", "bn.bias", "bn.mean", "bn.var"], ["b"], epsilon=1e-5),
        helper.make_node("Relu", ["b"], ["c"]),
        helper.make_node("Conv", ["c", "c2.W", "c2.b"], ["d"], kernel_shape=[3, 3], pads=[2, 2, 2, 2], dilations=[2, 2]),
        helper.make_node("Relu", ["d"], ["e"]),
        helper.make_node("MaxPool", ["e"], ["f"], kernel_shape=[2, 2], strides=[2, 2]),
        helper.make_node("Flatten", ["f"], ["g"], axis=1),
        helper.make_node("Gemm", ["g", "fc.W", "fc.b"], ["h"], transB=1),
        helper.make_node("Softmax", ["h"], ["probabilities"], axis=1),
    ]
    graph = helper.make_graph(
        nodes, "check",
        [helper.make_tensor_value_info("input", TensorProto.FLOAT, ["N", 3, 12, 12])],
        [helper.make_tensor_value_info("probabilities", TensorProto.FLOAT, ["N", 10])],
        initializer=inits)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 13)], producer_name="fovea-bench")
    model.ir_version = 8
    onnx.checker.check_model(model)
    x = rng.random((2, 3, 12, 12)).astype(np.float32)
    return model, x


def build_types():
    """`types.onnx`: UINT8 [N, 3] and INT64 [N, 3] in, `sum` = float(a) + float(b) (FP32) and
    `doubled` = 2 b (INT64) out: the route tests' non-float tensors."""
    nodes = [
        helper.make_node("Cast", ["a"], ["af"], to=TensorProto.FLOAT),
        helper.make_node("Cast", ["b"], ["bf"], to=TensorProto.FLOAT),
        helper.make_node("Add", ["af", "bf"], ["sum"]),
        helper.make_node("Add", ["b", "b"], ["doubled"]),
    ]
    graph = helper.make_graph(
        nodes, "types",
        [helper.make_tensor_value_info("a", TensorProto.UINT8, ["N", 3]),
         helper.make_tensor_value_info("b", TensorProto.INT64, ["N", 3])],
        [helper.make_tensor_value_info("sum", TensorProto.FLOAT, ["N", 3]),
         helper.make_tensor_value_info("doubled", TensorProto.INT64, ["N", 3])])
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 13)], producer_name="fovea-bench")
    model.ir_version = 8
    onnx.checker.check_model(model)
    return model


def main():
    onnx.save(build_types(), os.path.join(OUT, "types.onnx"))
    model, x = build()
    sess = ort.InferenceSession(model.SerializeToString(), providers=["CPUExecutionProvider"])
    y = sess.run(None, {"input": x})[0]
    os.makedirs(OUT, exist_ok=True)
    onnx.save(model, os.path.join(OUT, "check.onnx"))
    x.astype("<f4").tofile(os.path.join(OUT, "input_f32le.bin"))
    y.astype("<f4").tofile(os.path.join(OUT, "expected_f32le.bin"))
    print(f"onnxruntime {ort.__version__}: output {y.shape}, first row {np.round(y[0], 4)}")
    if "--time" in sys.argv:
        digits = os.path.join(peers.ROOT, "models", "digits.onnx")
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = 1
        s = ort.InferenceSession(digits, opts, providers=["CPUExecutionProvider"])
        for batch in (1, 32):
            xb = np.random.default_rng(0).random((batch, 1, 8, 8)).astype(np.float32)
            ms = peers.best_of(lambda: s.run(None, {"input": xb}), n=200)
            print(f"onnxruntime digits batch {batch}: {ms:.4f} ms per call (1 thread, best of 200)")


if __name__ == "__main__":
    main()
