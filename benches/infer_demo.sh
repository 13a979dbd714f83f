#!/usr/bin/env bash
# The TransDexNet demo's latency and CPU: config/camera-transdexnet.toml (the shipped hand
# video at 30 fps → camera → landmarks (full, for the crop) → infer → retarget's filter chain
# → simulated Shadow and Inspire, recorded) with its [[infer]] model swapped, run by
# benches/camera_demo.sh on its own bus and runtime dir (release build). Reports, per stage,
# latency from the frame's capture time — the infer stage's column is capture → joints
# published, the hands' capture → hand command received (the infer stage keeps the frame's
# capture time in its JointPrediction header, retarget forwards it) — the infer stage's
# counters (inferred, skipped: latest wins) and every stage's CPU over CPU_SECONDS.
#
#   benches/infer_demo.sh [MODEL=tiny] [SECONDS=150] [CPU_SECONDS=20]
#     MODEL: tiny (model/shipped/transdexnet-tiny.onnx), a name under models/bench/
#            (scripts/bench-models.sh; e.g. the full-size int8 export), or a path to an .onnx
set -euo pipefail
cd "$(dirname "$0")/.."
WHICH=${1:-tiny}
case $WHICH in
    tiny) PATH_MODEL=model/shipped/transdexnet-tiny.onnx ;;
    *.onnx) PATH_MODEL=$WHICH ;;
    *) PATH_MODEL=models/bench/$WHICH.onnx ;;
esac
if [[ ! -f $PATH_MODEL ]]; then
    echo "no model $PATH_MODEL (models/bench/ holds: $(ls models/bench 2>/dev/null | tr '\n' ' '))" >&2
    exit 1
fi
echo "infer demo: model $PATH_MODEL ($(du -h "$PATH_MODEL" | cut -f1))" >&2
CONFIG=config/camera-transdexnet.toml INFER_MODEL=$PATH_MODEL \
    exec benches/camera_demo.sh "${2:-150}" "${3:-20}"
