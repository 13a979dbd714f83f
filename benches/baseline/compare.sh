#!/usr/bin/env bash
# Same-run comparison of teleopd against dex-retargeting 0.5.0 on the same frames.
#
#   benches/baseline/compare.sh <venv-dex-python> <reference-dir> [--max-frames N] [--json] [report args...]
#
# <venv-dex-python>: python of a venv with benches/baseline/requirements-dex.txt installed.
# <reference-dir>:   folder holding robots/hands/ and robots/configs/teleop/ (dex-urdf; not in the repo).
# --max-frames N:    only the first N frames, for both dex-retargeting and the comparison rows.
# Other arguments go to retarget_report (e.g. --passes 5, --json).
# Work files go to $COMPARE_WORKDIR (default: a fresh mktemp -d), kept for inspection.
#
# Order: build teleopd's report, run dex-retargeting (nofilter variant: raw optimizer output, the
# timed call is retarget() alone), then teleopd on the same frames, then print both.
set -euo pipefail
if [ $# -lt 2 ]; then
    sed -n '2,12p' "$0" >&2
    exit 2
fi
PY=$1
REF=$(cd "$2" && pwd)
shift 2
MAX=0
REPORT_ARGS=()
while [ $# -gt 0 ]; do
    case $1 in
        --max-frames) MAX=$2; shift 2 ;;
        *) REPORT_ARGS+=("$1"); shift ;;
    esac
done
ROOT=$(cd "$(dirname "$0")/../.." && pwd)
LANDMARKS=$ROOT/benches/data/human_hand_video.mediapipe.jsonl
W=${COMPARE_WORKDIR:-$(mktemp -d)}
mkdir -p "$W/specs"
for f in shadow_dex inspire_dex; do
    sed "s|@REFERENCE@|$REF|g" "$ROOT/benches/baseline/dex_specs/$f.toml.in" >"$W/specs/$f.toml"
done

cd "$ROOT"
cargo build --release -q -p teleopd-benches --bin retarget_report
echo "# dex-retargeting ($("$PY" -c 'from importlib.metadata import version; print(version("dex-retargeting"))')) -> $W/dex" >&2
"$PY" benches/baseline/dex_retargeting_baseline.py "$LANDMARKS" "$REF" "$W/dex" \
    --nofilter-only --max-frames "$MAX" >"$W/dex.log" 2>&1 || { cat "$W/dex.log" >&2; exit 1; }
echo "# teleopd retarget_report" >&2
FRAMES=()
if [ "$MAX" -gt 0 ]; then FRAMES=(--frames "$MAX"); fi
target/release/retarget_report --landmarks "$LANDMARKS" "${FRAMES[@]}" \
    --dex-results "$W/dex" --dex-specs "$W/specs" "${REPORT_ARGS[@]}"
