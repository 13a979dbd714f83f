#!/usr/bin/env python3
"""teleopd's solve time per hand and mode on the real sequences: the baseline for issue 13's
"solve time stays within 1.2x of today's per mode".

    .venv/bin/python benches/baseline/solve_time.py [--passes 5] [--out .cache/per_joint/solve_time.json]

Runs target/release/teleopd retarget (build it first: cargo build --release -p teleopd) on the video's
MediaPipe landmarks and the HoloLens recording (right hand as recorded and mirrored to a left hand),
for shadow and inspire, modes vector / dexpilot / position, wrist free and no filter (as the issue's
figures). Per run the `solve_us` of every frame (the solver call alone) is collected; the table gives,
over `--passes` repeated runs, the median of the per-run medians and p95s (the machine is shared:
repeat passes and compare medians only on the same machine and load).
"""
import argparse
import json
import subprocess
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from per_joint import ROOT, SEQUENCES, mirror, read_lines, write_lines  # noqa: E402


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--passes", type=int, default=5)
    ap.add_argument("--out", default=str(ROOT / ".cache/per_joint/solve_time.json"))
    ap.add_argument("--hands", default="shadow,inspire")
    ap.add_argument("--modes", default="vector,dexpilot,position")
    ap.add_argument("--sides", default="right,left")
    ap.add_argument("--smoothness", default="", help="comma-separated beta values to time (default: the spec's)")
    a = ap.parse_args()
    work = Path(a.out).parent
    work.mkdir(parents=True, exist_ok=True)
    inputs = {}
    for name, path in SEQUENCES.items():
        lines = read_lines(path)
        for side in a.sides.split(","):
            p = work / f"solve_time_{name}_{side}.jsonl"
            write_lines(p, lines if side == "right" else mirror(lines))
            inputs[(name, side)] = p
    rows = []
    for (name, side), inp in inputs.items():
        for hand in a.hands.split(","):
            for mode, beta in [(m, b) for m in a.modes.split(",") for b in (a.smoothness.split(",") if a.smoothness else [""])]:
                med, p95, its = [], [], []
                extra = ["--smoothness", beta] if beta else []
                for _ in range(a.passes):
                    out = work / "solve_time_out.jsonl"
                    subprocess.run([str(ROOT / "target/release/teleopd"), "retarget", "--hand", f"{hand}_{side}",
                                    "--mode", mode, "--input", str(inp), "--output", str(out), "--free-wrist",
                                    "--no-filter", *extra], check=True, capture_output=True)
                    o = read_lines(out)
                    us = np.array([l["solve_us"] for l in o])
                    med.append(np.median(us))
                    p95.append(np.percentile(us, 95))
                    its.append(np.median([l["iterations"] for l in o]))
                rows.append(dict(sequence=name, side=side, hand=hand, mode=mode, smoothness=beta or None, frames=len(o),
                                 solve_us_median=round(float(np.median(med)), 1),
                                 solve_us_p95=round(float(np.median(p95)), 1),
                                 iterations_median=float(np.median(its))))
                r = rows[-1]
                print(f"{name:9s} {side:5s} {hand:8s} {mode:9s} {beta or 'spec':6s} median {r['solve_us_median']:7.1f} µs  "
                      f"p95 {r['solve_us_p95']:7.1f} µs  iterations {r['iterations_median']:g}", flush=True)
    Path(a.out).write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
