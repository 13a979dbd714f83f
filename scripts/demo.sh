#!/usr/bin/env bash
# The demo: retarget the shipped landmark sequence (a synthetic right hand
# cycling through open, fist, pinch, point, peace, thumbs-up, waving) to the
# Shadow and Inspire hands, and print a per-gesture summary.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --locked -p teleopd
mkdir -p sessions
for hand in shadow_right inspire_right; do
  echo "== $hand (vector mode) =="
  target/release/teleopd retarget --hand "$hand" --mode vector \
    --input tests/data/demo_landmarks.jsonl --output "sessions/demo_$hand.jsonl"
done
echo "joint commands written to sessions/demo_*.jsonl"
