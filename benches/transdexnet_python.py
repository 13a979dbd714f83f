#!/usr/bin/env python3
"""ONNX Runtime's own Python API on the TransDexNet crops the Rust stage core fed its model.

The other side of benches/transdexnet.rs's ratio (the infer stage's core, crop + model
through the `ort` crate, against a bare `InferenceSession.run` on the same tensors). It
runs in the checkout's .venv (onnxruntime 1.31.1, scripts/python-env.sh) — the same
libonnxruntime the daemon loads.

Session options are the daemon's (daemon/hand-landmarker/src/onnx.rs, `Sessions::open`):
graph optimisation level ALL, sequential execution, `intra_op_num_threads` as asked,
one inter-op thread, no spinning of either pool, CPU execution provider.

  .venv/bin/python benches/transdexnet_python.py --crops CROPS.npy --model M.onnx [--threads 1]
      times every crop once (after 3 untimed runs) and prints one JSON line;

  .venv/bin/python benches/transdexnet_python.py --serve --crops CROPS.npy
      what benches/transdexnet.rs uses, to alternate its rounds with these in one session:
      prints {"ready": ...}, then answers one JSON command per stdin line with one JSON line:
        {"cmd": "open", "model": PATH, "threads": N}      → {"opened": ..., "load_s": ...}
        {"cmd": "run", "first": I, "count": N, "outputs": true|false}
            → per crop I..I+N: wall and process-CPU ms of `session.run` (all ORT threads:
              time.process_time), and the joints when asked (float32 as JSON numbers: exact);
      ends at end of input.

CROPS.npy: float32 [N, 3, 224, 224] (RGB in [0, 1], NCHW), written by the Rust bench from
the exact buffers `InferCore::run` handed its model.
"""
import argparse
import json
import math
import os
import sys
import time

import numpy as np
import onnxruntime as ort


def loadavg():
    with open("/proc/loadavg") as f:
        return " ".join(f.read().split()[:3])


def nearest_rank(sorted_values, p):
    return sorted_values[max(0, math.ceil(p / 100 * len(sorted_values)) - 1)]


def session(model, threads):
    so = ort.SessionOptions()
    so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    so.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    so.intra_op_num_threads = threads
    so.inter_op_num_threads = 1
    so.add_session_config_entry("session.intra_op.allow_spinning", "0")
    so.add_session_config_entry("session.inter_op.allow_spinning", "0")
    return ort.InferenceSession(model, sess_options=so, providers=["CPUExecutionProvider"])


def run(sess, crops, first, count, with_outputs):
    if first < 0 or count < 1 or first + count > len(crops):
        raise ValueError(f"crops {first}..{first + count} wanted, {len(crops)} held")
    (name,) = [i.name for i in sess.get_inputs()]
    (out,) = [o.name for o in sess.get_outputs()]
    wall, cpu, outputs = [], [], []
    load_before = loadavg()
    for i in range(first, first + count):
        x = crops[i:i + 1]  # a contiguous view: ORT reads it in place
        c0, t0 = time.process_time_ns(), time.perf_counter_ns()
        (joints,) = sess.run([out], {name: x})
        t1, c1 = time.perf_counter_ns(), time.process_time_ns()
        wall.append((t1 - t0) / 1e6)
        cpu.append((c1 - c0) / 1e6)
        if with_outputs:
            outputs.append([float(v) for v in joints.reshape(-1)])
    return {
        "first": first,
        "count": count,
        "wall_samples_ms": [round(v, 5) for v in wall],
        "cpu_samples_ms": [round(v, 5) for v in cpu],
        "outputs": outputs if with_outputs else None,
        "loadavg_before": load_before,
        "loadavg_after": loadavg(),
    }


def serve(crops):
    print(json.dumps({"ready": True, "onnxruntime": ort.__version__, "numpy": np.__version__,
                      "python": sys.version.split()[0], "crops": len(crops),
                      "pid": os.getpid()}), flush=True)
    sess = None
    for line in sys.stdin:
        line = line.strip()
        if not line:
            continue
        try:
            cmd = json.loads(line)
            if cmd["cmd"] == "open":
                sess = None  # free the previous model first (the full one is 650 MB)
                t0 = time.perf_counter()
                sess = session(cmd["model"], int(cmd["threads"]))
                reply = {"opened": cmd["model"], "threads": int(cmd["threads"]),
                         "load_s": round(time.perf_counter() - t0, 3)}
            elif cmd["cmd"] == "run":
                if sess is None:
                    raise ValueError("run before open")
                reply = run(sess, crops, int(cmd["first"]), int(cmd["count"]),
                            bool(cmd.get("outputs")))
            else:
                raise ValueError(f"unknown command {cmd['cmd']!r}")
        except Exception as e:  # answered, not fatal: the caller names it
            reply = {"error": f"{type(e).__name__}: {e}"}
        print(json.dumps(reply), flush=True)
    return 0


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--crops", required=True, help="float32 [N,3,224,224] .npy")
    ap.add_argument("--model", help="the ONNX model (without --serve)")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--serve", action="store_true", help="answer commands on stdin (see above)")
    a = ap.parse_args()
    crops = np.load(a.crops, mmap_mode=None)
    if crops.dtype != np.float32 or crops.ndim != 4 or crops.shape[1:] != (3, 224, 224):
        sys.exit(f"{a.crops}: float32 [N, 3, 224, 224] wanted, found {crops.dtype} {crops.shape}")
    crops = np.ascontiguousarray(crops)
    if a.serve:
        return serve(crops)
    if not a.model:
        sys.exit("--model is needed without --serve")
    sess = session(a.model, a.threads)
    run(sess, crops, 0, min(3, len(crops)), False)
    r = run(sess, crops, 0, len(crops), False)
    s = sorted(r["wall_samples_ms"])
    print(json.dumps({"model": a.model, "threads": a.threads, "frames": len(s),
                      "wall_ms": {"median": nearest_rank(s, 50), "p90": nearest_rank(s, 90),
                                  "max": s[-1]},
                      "loadavg": [r["loadavg_before"], r["loadavg_after"]]}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
