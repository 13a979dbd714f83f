#!/usr/bin/env bash
# The demo: build teleopd and run the embedded default pipeline — a synthetic
# right hand (open, fist, pinch, point, peace, thumbs-up, waving; sensor-like
# noise and dropped frames) → retarget → simulated Shadow and Inspire hands —
# with a live one-line status. Ctrl-C stops it in order. Extra arguments go to
# `teleopd run` (e.g. `scripts/demo.sh --duration 10`).
#
# `scripts/demo.sh camera [ARGS]`: the camera demo instead
# (config/camera-video.toml: the shipped video of a real hand → camera →
# MediaPipe's hand models → retarget → the two hands, recorded); it first sets
# up ONNX Runtime (.venv) and the models (scripts/hand-models.sh), once.
set -euo pipefail
cd "$(dirname "$0")/.."
# Debian packages the build needs (libclang-dev: the V4L2 bindings) and
# FFmpeg (video files); quick when present.
scripts/system-deps.sh
if [ "${1:-}" = camera ]; then
  shift
  scripts/python-env.sh
  set -- --config config/camera-video.toml "$@"
fi
cargo build --release --locked -p teleopd
exec target/release/teleopd run "$@"
