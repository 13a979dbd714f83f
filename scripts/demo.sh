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
# `scripts/demo.sh transdexnet [ARGS]`: the same video through the TransDexNet
# model instead of retargeting (config/camera-transdexnet.toml: landmarks for
# the crop → the shipped tiny model → filters → the two hands, recorded).
set -euo pipefail
cd "$(dirname "$0")/.."
# Debian packages the build needs (libclang-dev: the V4L2 bindings) and
# FFmpeg (video files); quick when present.
scripts/system-deps.sh
case "${1:-}" in
  camera | transdexnet)
    config=config/camera-video.toml
    [ "$1" = transdexnet ] && config=config/camera-transdexnet.toml
    shift
    scripts/python-env.sh
    set -- --config "$config" "$@"
    ;;
esac
cargo build --release --locked -p teleopd
exec target/release/teleopd run "$@"
