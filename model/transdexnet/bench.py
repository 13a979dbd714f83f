"""Latency of exported models in ONNX Runtime: python -m transdexnet.bench MODEL.onnx [...]
[--threads 1 2] [--runs 50] [--repeats 3] [--json OUT.json]

Batch 1, one fixed image-like input (not noise: the crop statistics do not change a dense network's
time, but it is what the daemon feeds). Session options are the daemon's (daemon/hand-landmarker's
`Sessions::open`, also benches/transdexnet_python.py): graph optimisation level ALL, sequential
execution, N intra-op threads, one inter-op thread, no spinning of either pool. Per model and thread
count: a session, 5 untimed warm-up runs, then `repeats` blocks of `runs` timed runs; each block's
median is printed, so a shared machine's drift shows as the spread of the block medians. The load
average before and after each model is printed with it.

Imports only numpy and onnxruntime, so it runs in .venv (scripts/python-env.sh) as well as .venv-model.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

WARMUP = 5


def loadavg() -> str:
    try:
        with open("/proc/loadavg") as f:
            return " ".join(f.read().split()[:3])
    except OSError:
        return ""


def session(path: Path, threads: int):
    import onnxruntime as ort

    so = ort.SessionOptions()
    so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    so.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    so.intra_op_num_threads = threads
    so.inter_op_num_threads = 1
    so.add_session_config_entry("session.intra_op.allow_spinning", "0")
    so.add_session_config_entry("session.inter_op.allow_spinning", "0")
    return ort.InferenceSession(str(path), sess_options=so, providers=["CPUExecutionProvider"])


def image(size: int = 224) -> np.ndarray:
    """A smooth RGB pattern in [0, 1], float32 [1, 3, size, size]."""
    yy, xx = np.mgrid[0:size, 0:size] / size
    img = np.stack([0.5 + 0.4 * np.sin(6 * xx + 2 * yy), 0.4 + 0.3 * np.cos(5 * yy), 0.3 + 0.2 * xx])
    return img[None].astype(np.float32)


def measure(path: Path, threads: int, runs: int, repeats: int) -> dict:
    t0 = time.perf_counter()
    sess = session(path, threads)
    load_s = time.perf_counter() - t0
    inp = sess.get_inputs()[0]
    x = image(inp.shape[-1] if isinstance(inp.shape[-1], int) else 224)
    feed = {inp.name: x}
    for _ in range(WARMUP):
        sess.run(None, feed)
    medians, samples = [], []
    for _ in range(repeats):
        block = []
        for _ in range(runs):
            t = time.perf_counter()
            sess.run(None, feed)
            block.append((time.perf_counter() - t) * 1e3)
        medians.append(float(np.median(block)))
        samples += block
    return {
        "threads": threads,
        "runs": runs * repeats,
        "block_medians_ms": [round(m, 2) for m in medians],
        "median_ms": round(float(np.median(samples)), 2),
        "p90_ms": round(float(np.percentile(samples, 90)), 2),
        "min_ms": round(float(np.min(samples)), 2),
        "session_load_s": round(load_s, 3),
    }


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m transdexnet.bench", description=__doc__.splitlines()[0])
    p.add_argument("models", type=Path, nargs="+")
    p.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    p.add_argument("--runs", type=int, default=50, help="timed runs per block (default 50)")
    p.add_argument("--repeats", type=int, default=3, help="blocks per model and thread count (default 3)")
    p.add_argument("--json", type=Path, help="also write the results here")
    a = p.parse_args(argv)
    if a.runs < 1 or a.repeats < 1 or min(a.threads) < 1:
        p.error("--runs, --repeats and --threads must be at least 1")
    results = []
    print(f"cpus {os.cpu_count()}, batch 1, {WARMUP} warm-up runs, {a.repeats} x {a.runs} timed runs per case")
    for path in a.models:
        if not path.is_file():
            print(f"{path}: no such file", file=sys.stderr)
            return 1
        before = loadavg()
        for threads in a.threads:
            r = {"model": str(path), "bytes": path.stat().st_size, **measure(path, threads, a.runs, a.repeats)}
            r["loadavg_before"], r["loadavg_after"] = before, loadavg()
            results.append(r)
            print(f"{path.name:36s} threads {threads}: median {r['median_ms']:8.2f} ms  block medians "
                  f"{' / '.join(f'{m:.2f}' for m in r['block_medians_ms'])}  p90 {r['p90_ms']:.2f}  "
                  f"min {r['min_ms']:.2f}  (load {before} -> {r['loadavg_after']})", flush=True)
    if a.json:
        a.json.write_text(json.dumps(results, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
