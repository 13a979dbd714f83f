#!/usr/bin/env python3
"""MediaPipe's own time per frame: mediapipe.solutions.hands 0.10.21 on the reference video.

The other side of the camera landmark benchmark's ratio (daemon/hand-landmarker vs the
pipeline it ports). Optional: it needs .venv-mediapipe
(scripts/landmark-reference/README.md), and the Rust benchmark runs it only if that
venv exists:

  .venv-mediapipe/bin/python benches/mediapipe_python.py [--static-frames 100] [--cases ...]

Frames are decoded by ffmpeg to rgb24, as the daemon decodes them, and all held in
memory first, so only hands.process(rgb) is timed. Per case (max_num_hands=1, min
detection / tracking confidence 0.5, lite = model_complexity 0, full = 1):
  static_*    static_image_mode=True (palm detector + landmark model on every frame),
              on --static-frames consecutive frames;
  tracking_*  static_image_mode=False on --tracking-frames consecutive frames (the palm
              detector runs only while no hand is tracked).
Each case first processes --warmup frames untimed (frames 0..warmup-1; tracking goes on
from them), then times the next frames. Prints one JSON line per case on stdout:
wall ms and process CPU ms per frame (all of MediaPipe's threads), median and p99 by
nearest rank, with nproc and the load average before and after.

--serve (what benches/landmarks.rs uses, to alternate its runs with these on the same
frames in one session): decode once, print {"ready": ...}, then run each case named on
a line of stdin and answer with its JSON line, every frame's times included
(wall_samples_ms, cpu_samples_ms: the caller pools rounds); ends at end of input.
"""
import argparse
import json
import math
import os
import subprocess
import sys
import time

import numpy as np

REPO = os.path.normpath(os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
VIDEO = os.path.join(REPO, "data", "video", "human_hand.mp4")
CASES = {
    "static_lite": (True, 0),
    "static_full": (True, 1),
    "tracking_lite": (False, 0),
    "tracking_full": (False, 1),
}


def decode_ffmpeg(path):
    """All frames as H x W x 3 uint8 RGB; the same decode as make_reference.py and the daemon."""
    size = subprocess.run(
        ["ffprobe", "-v", "error", "-select_streams", "v:0", "-show_entries",
         "stream=width,height", "-of", "csv=p=0", path],
        check=True, capture_output=True, text=True, stdin=subprocess.DEVNULL).stdout
    width, height = (int(v) for v in size.strip().split(","))
    raw = subprocess.run(
        ["ffmpeg", "-v", "error", "-i", path, "-f", "rawvideo", "-pix_fmt", "rgb24", "-"],
        # Not our stdin: ffmpeg would read the --serve commands off it.
        check=True, capture_output=True, stdin=subprocess.DEVNULL).stdout
    return width, height, np.frombuffer(raw, np.uint8).reshape(-1, height, width, 3)


def nearest_rank(sorted_values, p):
    return sorted_values[max(0, math.ceil(p / 100 * len(sorted_values)) - 1)]


def stats(values):
    s = sorted(values)
    return {"median": round(nearest_rank(s, 50), 3), "p99": round(nearest_rank(s, 99), 3),
            "max": round(s[-1], 3)}


def loadavg():
    with open("/proc/loadavg") as f:
        return " ".join(f.read().split()[:3])


def time_case(frames, static, complexity, warmup, count):
    import mediapipe as mp

    wall, cpu = [], []
    found = 0
    with mp.solutions.hands.Hands(static_image_mode=static, model_complexity=complexity,
                                  max_num_hands=1, min_detection_confidence=0.5,
                                  min_tracking_confidence=0.5) as hands:
        for i in range(warmup):
            hands.process(frames[i])
        for i in range(warmup, warmup + count):
            c0, t0 = time.process_time_ns(), time.perf_counter_ns()
            result = hands.process(frames[i])
            t1, c1 = time.perf_counter_ns(), time.process_time_ns()
            wall.append((t1 - t0) / 1e6)
            cpu.append((c1 - c0) / 1e6)
            found += bool(result.multi_hand_landmarks)
    return wall, cpu, found


def samples(values):
    return [round(v, 4) for v in values]


def run_case(name, frames, width, height, a, with_samples):
    import mediapipe as mp

    static, complexity = CASES[name]
    count = a.static_frames if static else a.tracking_frames
    if a.warmup + count > len(frames):
        sys.exit(f"{name}: {a.warmup} + {count} frames wanted, the video has {len(frames)}")
    load_before = loadavg()
    wall, cpu, found = time_case(frames, static, complexity, a.warmup, count)
    return {
        "case": name,
        "mediapipe": mp.__version__,
        "model_complexity": complexity,
        "static_image_mode": static,
        "width": width,
        "height": height,
        "warmup": a.warmup,
        "frames": count,
        "first_frame": a.warmup,
        "found": found,
        "wall_ms": stats(wall),
        "cpu_ms": stats(cpu),
        "nproc": os.cpu_count(),
        "cpus_allowed": len(os.sched_getaffinity(0)),
        "loadavg_before": load_before,
        "loadavg_after": loadavg(),
        **({"wall_samples_ms": samples(wall), "cpu_samples_ms": samples(cpu)}
           if with_samples else {}),
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--video", default=VIDEO)
    ap.add_argument("--cases", nargs="+", choices=list(CASES), default=list(CASES))
    ap.add_argument("--static-frames", type=int, default=100)
    ap.add_argument("--tracking-frames", type=int, default=300)
    ap.add_argument("--warmup", type=int, default=10)
    ap.add_argument("--samples", action="store_true",
                    help="add every frame's wall and CPU ms (always with --serve)")
    ap.add_argument("--serve", action="store_true",
                    help="run the cases named on stdin, one per line (see above)")
    a = ap.parse_args()

    import mediapipe as mp

    width, height, frames = decode_ffmpeg(a.video)
    # Only the frames a case can reach stay in memory (the whole video is 1.7 GB).
    frames = frames[:a.warmup + max(a.static_frames, a.tracking_frames)].copy()
    if a.serve:
        print(json.dumps({"ready": True, "mediapipe": mp.__version__,
                          "frames": len(frames)}), flush=True)
        for line in sys.stdin:
            name = line.strip()
            if not name:
                continue
            if name not in CASES:
                print(json.dumps({"case": name, "error": "unknown case"}), flush=True)
                continue
            print(json.dumps(run_case(name, frames, width, height, a, True)), flush=True)
        return 0
    for name in a.cases:
        print(json.dumps(run_case(name, frames, width, height, a, a.samples)), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
