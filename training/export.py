"""ONNX export of an nn.Sequential with the `onnx` package's helper API (opset 13).

The network computes in NHWC; ONNX in NCHW. Conversions: conv weights (ky, kx, cin, cout) ->
OIHW; the Dense layer after a Flatten gets its rows permuted from (h, w, c) order to ONNX
Flatten's (c, h, w) order. BatchNorm layers become BatchNormalization nodes with the running
statistics. `head` is "softmax" (classification) or "residual" (output = input - net(input)).
"""
import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

import nn


def to_onnx(net, in_shape, head, name, doc):
    """`in_shape` is (C, H, W) with None for a free (symbolic) spatial size; the batch is always
    the symbolic `batch`."""
    c, h, w = in_shape
    inits, nodes = [], []
    cur = "input"
    # One dummy forward (NHWC) to know the shape at the Flatten.
    probe = np.zeros((1, h or 16, w or 16, c), np.float32)
    net.forward(probe, train=False)
    for i, layer in enumerate(net.layers):
        out = f"t{i}"
        if isinstance(layer, nn.Conv2d):
            wt = layer.params["W"].transpose(3, 2, 0, 1)
            inits += [numpy_helper.from_array(np.ascontiguousarray(wt), f"conv{i}.W"),
                      numpy_helper.from_array(layer.params["b"], f"conv{i}.b")]
            p, d, k = layer.pad, layer.dil, layer.k
            nodes.append(helper.make_node("Conv", [cur, f"conv{i}.W", f"conv{i}.b"], [out],
                                          kernel_shape=[k, k], pads=[p, p, p, p], dilations=[d, d],
                                          strides=[1, 1]))
        elif isinstance(layer, nn.BatchNorm):
            inits += [numpy_helper.from_array(layer.params["gamma"], f"bn{i}.scale"),
                      numpy_helper.from_array(layer.params["beta"], f"bn{i}.bias"),
                      numpy_helper.from_array(layer.mean.astype(np.float32), f"bn{i}.mean"),
                      numpy_helper.from_array(layer.var.astype(np.float32), f"bn{i}.var")]
            nodes.append(helper.make_node("BatchNormalization",
                                          [cur, f"bn{i}.scale", f"bn{i}.bias", f"bn{i}.mean", f"bn{i}.var"],
                                          [out], epsilon=layer.eps))
        elif isinstance(layer, nn.ReLU):
            nodes.append(helper.make_node("Relu", [cur], [out]))
        elif isinstance(layer, nn.MaxPool2):
            nodes.append(helper.make_node("MaxPool", [cur], [out], kernel_shape=[2, 2], strides=[2, 2]))
        elif isinstance(layer, nn.Flatten):
            nodes.append(helper.make_node("Flatten", [cur], [out], axis=1))
            flat_shape = layer.shape[1:]
        elif isinstance(layer, nn.Dense):
            wm = layer.params["W"]
            prev = net.layers[i - 1]
            if isinstance(prev, nn.Flatten):
                fh, fw, fc = flat_shape
                # ONNX row (c, y, x) takes our row (y, x, c).
                wm = wm.reshape(fh, fw, fc, -1).transpose(2, 0, 1, 3).reshape(fh * fw * fc, -1)
            inits += [numpy_helper.from_array(np.ascontiguousarray(wm), f"fc{i}.W"),
                      numpy_helper.from_array(layer.params["b"], f"fc{i}.b")]
            nodes.append(helper.make_node("Gemm", [cur, f"fc{i}.W", f"fc{i}.b"], [out]))
        else:
            raise TypeError(type(layer))
        cur = out
    if head == "softmax":
        nodes.append(helper.make_node("Softmax", [cur], ["probabilities"], axis=1))
        outputs = [helper.make_tensor_value_info("probabilities", TensorProto.FLOAT, ["batch", None])]
        n_out = net.layers[-1].params["b"].shape[0]
        outputs[0].type.tensor_type.shape.dim[1].dim_value = n_out
    elif head == "residual":
        nodes.append(helper.make_node("Sub", ["input", cur], ["output"]))
        outputs = [helper.make_tensor_value_info("output", TensorProto.FLOAT, ["batch", c, h or "height", w or "width"])]
    else:
        raise ValueError(head)
    inputs = [helper.make_tensor_value_info("input", TensorProto.FLOAT, ["batch", c, h or "height", w or "width"])]
    graph = helper.make_graph(nodes, name, inputs, outputs, initializer=inits, doc_string=doc)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 13)],
                              producer_name="fovea-training", doc_string=doc)
    model.ir_version = 8
    onnx.checker.check_model(model)
    return model


def nhwc_forward_matches(net, model, x_nhwc, head):
    """Max abs difference between the numpy network and onnxruntime on the exported model."""
    import onnxruntime as ort

    sess = ort.InferenceSession(model.SerializeToString(), providers=["CPUExecutionProvider"])
    x_nchw = np.ascontiguousarray(x_nhwc.transpose(0, 3, 1, 2))
    got = sess.run(None, {"input": x_nchw})[0]
    ours = net.forward(x_nhwc, train=False)
    if head == "softmax":
        z = ours - ours.max(1, keepdims=True)
        ours = np.exp(z) / np.exp(z).sum(1, keepdims=True)
    else:
        ours = (x_nhwc - ours).transpose(0, 3, 1, 2)
    return float(np.abs(got - ours).max())
