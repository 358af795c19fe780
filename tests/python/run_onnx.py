#!/usr/bin/env python3
"""Run a trig_export ONNX file in ONNX Runtime on the CPU, the independent judge of the ONNX tests and
the benchmark (docs/export.md): inputs are read from a safetensors file by name, outputs written to
another one under the graph's output names.

    run_onnx.py MODEL.onnx INPUTS.safetensors OUTPUTS.safetensors [--threads N] [--repeat R] [--provider cpu|cuda]

INPUTS "random": seeded uniform [0, 1) images, identity poses and a pinhole of focal W for the prior inputs
(benchmarks).

--repeat R times R runs after one warm-up and prints "onnxruntime: median S s over R runs".
Exit code 77 when onnxruntime is not installed (the tests then skip).
"""
import argparse
import json
import statistics
import struct
import sys
import time

try:
    import numpy as np
    import onnxruntime as ort
except ImportError as e:
    print(f"onnxruntime is not installed ({e}); scripts/install_deps.sh puts it into .venv")
    sys.exit(77)

DTYPES = {"F32": np.float32, "F16": np.float16, "F64": np.float64, "I64": np.int64, "BOOL": np.bool_}


def read_safetensors(path):
    with open(path, "rb") as f:
        raw = f.read()
    (n,) = struct.unpack("<Q", raw[:8])
    header = json.loads(raw[8 : 8 + n])
    out = {}
    for name, info in header.items():
        if name == "__metadata__":
            continue
        begin, end = info["data_offsets"]
        data = raw[8 + n + begin : 8 + n + end]
        out[name] = np.frombuffer(data, dtype=DTYPES[info["dtype"]]).reshape(info["shape"]).copy()
    return out


def write_safetensors(path, tensors):
    names = {v: k for k, v in DTYPES.items()}
    header, offset, blobs = {}, 0, []
    for name, array in tensors.items():
        array = np.ascontiguousarray(array)
        data = array.tobytes()
        header[name] = {"dtype": names[array.dtype.type], "shape": list(array.shape), "data_offsets": [offset, offset + len(data)]}
        offset += len(data)
        blobs.append(data)
    text = json.dumps(header).encode()
    text += b" " * ((8 - len(text) % 8) % 8)
    with open(path, "wb") as f:
        f.write(struct.pack("<Q", len(text)))
        f.write(text)
        for b in blobs:
            f.write(b)


def random_inputs(session):
    rng = np.random.default_rng(0)
    out = {}
    for i in session.get_inputs():
        shape = tuple(i.shape)
        if i.name == "images":
            out[i.name] = rng.random(shape, dtype=np.float32)
        elif i.name == "cam_from_ref":
            out[i.name] = np.broadcast_to(np.eye(4, dtype=np.float32), shape).copy()
            out[i.name][..., 0, 3] = np.arange(shape[1], dtype=np.float32) * 0.5  # a baseline, so the scale is not 0
        elif i.name == "intrinsics":
            width = session.get_inputs()[0].shape[-1]
            k = np.array([[width, 0, width / 2], [0, width, width / 4], [0, 0, 1]], dtype=np.float32)
            out[i.name] = np.broadcast_to(k, shape).copy()
    return out


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("model")
    parser.add_argument("inputs")
    parser.add_argument("outputs")
    parser.add_argument("--threads", type=int, default=0, help="intra-op threads (0: ONNX Runtime's default)")
    parser.add_argument("--repeat", type=int, default=0)
    parser.add_argument("--provider", choices=["cpu", "cuda"], default="cpu",
                        help="cuda: ONNX Runtime's CUDA execution provider (onnxruntime-gpu)")
    args = parser.parse_args()
    options = ort.SessionOptions()
    if args.threads > 0:
        options.intra_op_num_threads = args.threads
        options.inter_op_num_threads = 1
    t0 = time.perf_counter()
    providers = ["CUDAExecutionProvider", "CPUExecutionProvider"] if args.provider == "cuda" else ["CPUExecutionProvider"]
    if args.provider == "cuda" and "CUDAExecutionProvider" not in ort.get_available_providers():
        print(f"onnxruntime {ort.__version__} has no CUDA execution provider (install onnxruntime-gpu)")
        sys.exit(77)
    session = ort.InferenceSession(args.model, options, providers=providers)
    load_s = time.perf_counter() - t0
    given = read_safetensors(args.inputs) if args.inputs != "random" else random_inputs(session)
    # The graph's inputs are float32 (golden inputs are stored in float64).
    feeds = {i.name: given[i.name].astype(np.float32) for i in session.get_inputs()}
    names = [o.name for o in session.get_outputs()]
    results = session.run(names, feeds)
    if args.repeat > 0:
        times = []
        for _ in range(args.repeat):
            t = time.perf_counter()
            session.run(names, feeds)
            times.append(time.perf_counter() - t)
        print(f"onnxruntime: median {statistics.median(times):.3f} s over {args.repeat} runs (min {min(times):.3f} s)")
    write_safetensors(args.outputs, dict(zip(names, results)))
    print(f"onnxruntime {ort.__version__}: session {load_s:.2f} s; inputs " +
          ", ".join(f"{i.name} {tuple(i.shape)}" for i in session.get_inputs()) + "; outputs " +
          ", ".join(f"{n} {tuple(r.shape)}" for n, r in zip(names, results)))


if __name__ == "__main__":
    main()
