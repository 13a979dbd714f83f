#!/usr/bin/env python3
"""Run MediaPipe Hands (legacy `solutions.hands` API, models bundled in the wheel)
over every frame of a video and write teleopd input JSON Lines.

One line per frame with a detection:
  {"t": frame_index/fps, "format": "mediapipe_world", "side": <anatomical side>,
   "points": [[x, y, z] * 21]}            # world landmarks, metres, 6 decimals
and nothing else (a strict parser may reject unknown keys).  With --extra-fields
each line also gets "frame" (index), "mp_label" (MediaPipe handedness label) and
"mp_score".  MediaPipe's label assumes a mirrored (selfie) image, so a
right hand filmed by a non-mirrored camera is labelled "Left"; `--side` is
written as given.

Settings mirror dex-retargeting's example/vector_retargeting/single_hand_detector.py
(static_image_mode=False, max_num_hands=1, detection/tracking confidence 0.8,
default model_complexity=1).  Unlike that example, detections are not
dropped on a handedness mismatch (it is recorded instead).
"""
import argparse
import json
import sys

import cv2
import mediapipe as mp


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("video", help="input video (e.g. human_hand_video.mp4)")
    ap.add_argument("output", help="output .jsonl path")
    ap.add_argument("--side", default="right", choices=["left", "right"], help="anatomical side to write")
    ap.add_argument("--fps", type=float, default=None, help="override fps (default: from the container)")
    ap.add_argument("--model-complexity", type=int, default=1)
    ap.add_argument("--min-detection-confidence", type=float, default=0.8)
    ap.add_argument("--min-tracking-confidence", type=float, default=0.8)
    ap.add_argument("--extra-fields", action="store_true", help="also write frame, mp_label, mp_score")
    args = ap.parse_args()

    cap = cv2.VideoCapture(args.video)
    if not cap.isOpened():
        sys.exit(f"cannot open {args.video}")
    fps = args.fps or cap.get(cv2.CAP_PROP_FPS) or 30.0
    hands = mp.solutions.hands.Hands(
        static_image_mode=False,
        max_num_hands=1,
        model_complexity=args.model_complexity,
        min_detection_confidence=args.min_detection_confidence,
        min_tracking_confidence=args.min_tracking_confidence,
    )
    total = detected = 0
    labels = {}
    with open(args.output, "w") as out:
        while True:
            ok, frame = cap.read()
            if not ok:
                break
            idx = total
            total += 1
            rgb = cv2.cvtColor(frame, cv2.COLOR_BGR2RGB)
            res = hands.process(rgb)
            if not res.multi_hand_world_landmarks:
                continue
            wl = res.multi_hand_world_landmarks[0]
            cls = res.multi_handedness[0].classification[0]
            labels[cls.label] = labels.get(cls.label, 0) + 1
            pts = [[round(l.x, 6), round(l.y, 6), round(l.z, 6)] for l in wl.landmark]
            assert len(pts) == 21
            rec = {"t": round(idx / fps, 6), "format": "mediapipe_world", "side": args.side, "points": pts}
            if args.extra_fields:
                rec.update(frame=idx, mp_label=cls.label, mp_score=round(cls.score, 4))
            out.write(json.dumps(rec, separators=(",", ":")) + "\n")
            detected += 1
    hands.close()
    print(json.dumps({"mediapipe": mp.__version__, "frames_total": total, "frames_detected": detected,
                      "fps": fps, "mp_labels": labels}))


if __name__ == "__main__":
    main()
