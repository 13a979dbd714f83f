#!/usr/bin/env python3
"""Reference hand landmarks from MediaPipe itself, for daemon/hand-landmarker's tests.

Runs mediapipe.solutions.hands (mediapipe==0.10.21, the same .tflite models that
scripts/hand-models.sh converts to ONNX) over data/video/human_hand.mp4 and writes
data/landmark-reference/mediapipe-0.10.21.json. One-time generation: the output is
committed, and no test needs mediapipe. Run it in its own venv (see README.md here):

  .venv-mediapipe/bin/python scripts/landmark-reference/make_reference.py

Frames are decoded by ffmpeg to rgb24, exactly as the Rust side decodes them, so
both pipelines see the same pixels. Four runs, each with max_num_hands=1 and
min detection / tracking confidence 0.5, for model_complexity 0 (lite) and 1 (full):
  static    static_image_mode=True on every 10th frame of the whole video;
  tracking  static_image_mode=False on frames 0..299, one after another.
"""
import argparse
import hashlib
import json
import os
import subprocess
import sys

import numpy as np

REPO = os.path.normpath(os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", ".."))
VIDEO = os.path.join(REPO, "data", "video", "human_hand.mp4")
OUT = os.path.join(REPO, "data", "landmark-reference", "mediapipe-0.10.21.json")
STATIC_STEP = 10
TRACKING_FRAMES = 300
SETTINGS = dict(max_num_hands=1, min_detection_confidence=0.5, min_tracking_confidence=0.5)
# Rounding: 1e-4 px is far below the 0.003 px mean at which an ONNX port matches
# MediaPipe (shared note, section 3b); 1e-6 m = 1 um in world landmarks. z is in
# MediaPipe's normalised units (about x's scale, 1/width), so 1e-7 ~ 1e-4 px.
PX_DECIMALS, Z_DECIMALS, M_DECIMALS, SCORE_DECIMALS = 4, 7, 6, 6


def video_size(path):
    out = subprocess.run(
        ["ffprobe", "-v", "error", "-select_streams", "v:0", "-show_entries",
         "stream=width,height", "-of", "csv=p=0", path],
        check=True, capture_output=True, text=True).stdout
    width, height = (int(v) for v in out.strip().split(","))
    return width, height


def decode_ffmpeg(path):
    """All frames as H x W x 3 uint8 RGB, decoded by ffmpeg to rgb24 (as the daemon does)."""
    width, height = video_size(path)
    raw = subprocess.run(
        ["ffmpeg", "-v", "error", "-i", path, "-f", "rawvideo", "-pix_fmt", "rgb24", "-"],
        check=True, capture_output=True).stdout
    size = width * height * 3
    if len(raw) % size:
        raise SystemExit(f"{path}: ffmpeg gave {len(raw)} B, not a whole number of {width}x{height} frames")
    frames = np.frombuffer(raw, np.uint8).reshape(-1, height, width, 3)
    return width, height, frames


def compare_opencv(path, frames):
    """How OpenCV's decode (BGR -> RGB) differs from ffmpeg's rgb24 on the same video."""
    import cv2

    cap = cv2.VideoCapture(path)
    n = differing = 0
    max_abs = 0
    sum_abs = 0.0
    while True:
        ok, bgr = cap.read()
        if not ok:
            break
        if n < len(frames):
            diff = np.abs(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB).astype(np.int16) - frames[n].astype(np.int16))
            differing += bool(diff.any())
            max_abs = max(max_abs, int(diff.max()))
            sum_abs += float(diff.mean())
        n += 1
    return {
        "opencv": cv2.__version__,
        "frames_opencv": n,
        "frames_ffmpeg": len(frames),
        "frames_differing": differing,
        "max_abs_diff": max_abs,
        "mean_abs_diff": round(sum_abs / max(1, min(n, len(frames))), 4),
    }


def hand_record(frame, result, width, height):
    lm = result.multi_hand_landmarks[0].landmark
    world = result.multi_hand_world_landmarks[0].landmark
    c = result.multi_handedness[0].classification[0]
    return {
        "frame": frame,
        "handedness": {"label": c.label, "score": round(c.score, SCORE_DECIMALS)},
        "landmarks": [[round(p.x * width, PX_DECIMALS), round(p.y * height, PX_DECIMALS),
                       round(p.z, Z_DECIMALS)] for p in lm],
        "world": [[round(p.x, M_DECIMALS), round(p.y, M_DECIMALS), round(p.z, M_DECIMALS)]
                  for p in world],
    }


def run(frames, indices, static, complexity, width, height):
    import mediapipe as mp

    found, hands = [], []
    with mp.solutions.hands.Hands(static_image_mode=static, model_complexity=complexity,
                                  **SETTINGS) as tracker:
        for i in indices:
            result = tracker.process(frames[i])
            hit = bool(result.multi_hand_landmarks)
            found.append(int(hit))
            if hit:
                hands.append(hand_record(i, result, width, height))
    return {
        "model_complexity": complexity,
        "static_image_mode": static,
        "frames": indices,
        "found": found,
        "hands": hands,
    }


def dump(doc):
    """Compact JSON, one hand per line so that a regenerated file diffs readably."""
    head = {k: v for k, v in doc.items() if k != "runs"}
    parts = [json.dumps(head, separators=(",", ":"))[:-1] + ',"runs":{']
    runs = []
    for name, r in doc["runs"].items():
        meta = {k: v for k, v in r.items() if k != "hands"}
        hands = ",\n".join(json.dumps(h, separators=(",", ":")) for h in r["hands"])
        runs.append(f"\n{json.dumps(name)}:" + json.dumps(meta, separators=(",", ":"))[:-1]
                    + ',"hands":[\n' + hands + "]}")
    parts.append(",".join(runs) + "}}\n")
    return "".join(parts)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--video", default=VIDEO)
    ap.add_argument("--out", default=OUT)
    a = ap.parse_args()

    import mediapipe as mp

    with open(a.video, "rb") as f:
        video_sha = hashlib.sha256(f.read()).hexdigest()
    width, height, frames = decode_ffmpeg(a.video)
    ffmpeg_version = subprocess.run(["ffmpeg", "-version"], check=True, capture_output=True,
                                    text=True).stdout.splitlines()[0]
    decode_check = compare_opencv(a.video, frames)
    print("opencv vs ffmpeg decode:", json.dumps(decode_check), flush=True)

    static_idx = list(range(0, len(frames), STATIC_STEP))
    tracking_idx = list(range(min(TRACKING_FRAMES, len(frames))))
    runs = {}
    for complexity, model in ((0, "lite"), (1, "full")):
        for mode, static, idx in (("static", True, static_idx), ("tracking", False, tracking_idx)):
            name = f"{mode}_{model}"
            runs[name] = run(frames, idx, static, complexity, width, height)
            print(f"{name}: hand found in {sum(runs[name]['found'])} of {len(idx)} frames", flush=True)

    doc = {
        "generator": "scripts/landmark-reference/make_reference.py",
        "mediapipe": mp.__version__,
        "video": os.path.relpath(os.path.abspath(a.video), REPO),
        "video_sha256": video_sha,
        "width": width,
        "height": height,
        "video_frames": len(frames),
        "decoder": f"ffmpeg -v error -i VIDEO -f rawvideo -pix_fmt rgb24 - ({ffmpeg_version})",
        "opencv_vs_ffmpeg": decode_check,
        "settings": SETTINGS,
        "units": {
            "landmarks": "21 x [x_px, y_px, z]: x, y in pixels of the frame; z as MediaPipe gives "
                         "it (depth from the wrist, in its normalised units, about x's scale)",
            "world": "21 x [x, y, z] metres, MediaPipe's world landmarks (origin near the hand centre)",
            "handedness": "MediaPipe's label and score (mirrored-camera convention: the right "
                          "hand of this unmirrored video is labelled Left)",
            "found": "1 where a hand was found in that run's frames[i], else 0",
        },
        "runs": runs,
    }
    os.makedirs(os.path.dirname(a.out), exist_ok=True)
    text = dump(doc)
    json.loads(text)  # the hand-made layout must still be valid JSON
    with open(a.out, "w", encoding="utf-8") as f:
        f.write(text)
    print(f"wrote {a.out}: {len(text.encode())} B")
    return 0


if __name__ == "__main__":
    sys.exit(main())
