#!/usr/bin/env bash
# Makes models/mediapipe/: MediaPipe's hand models (palm detector and landmark
# model, lite and full) as ONNX for daemon/hand-landmarker, plus handedness.txt
# and NOTICE. They are converted from the .tflite files in the PyPI wheel
# mediapipe==0.10.21 (Apache-2.0) by scripts/convert_mediapipe_hand.py in its own
# venv, .venv-convert (scripts/hand-models-requirements.txt). The wheel, each
# model in it and each output are checked against scripts/hand-models.sha256.
# Up to date (the stamp matches and the outputs have their sha256): does nothing.
#
#   scripts/hand-models.sh            make or check models/mediapipe/
#   scripts/hand-models.sh --record   rewrite the ONNX sha256 in hand-models.sha256
#                                     (only after a deliberate change of converter)
set -euo pipefail
cd "$(dirname "$0")/.."

out=models/mediapipe
sums=scripts/hand-models.sha256
reqs=scripts/hand-models-requirements.txt
venv=.venv-convert
cache=.cache/wheels
wheel=mediapipe-0.10.21-cp311-cp311-manylinux_2_28_x86_64.whl
stamp=$out/.stamp
record=()
[ "${1:-}" = "--record" ] && record=(--record)

die() { echo "hand-models: $*" >&2; exit 1; }
sha_of() { sha256sum "$1" | cut -d' ' -f1; }
# Anything that could change the outputs: this script, the converter, its pins, the sums.
inputs=$(cat scripts/hand-models.sh scripts/convert_mediapipe_hand.py "$reqs" "$sums" | sha256sum | cut -d' ' -f1)
up_to_date() {
  [ -f "$stamp" ] && [ "$(head -n 1 "$stamp")" = "inputs $inputs" ] &&
    tail -n +2 "$stamp" | sha256sum --status --check - 2>/dev/null
}

if [ ${#record[@]} -eq 0 ] && up_to_date; then
  exit 0
fi

mkdir -p .cache
exec 9>.cache/hand-models.lock
flock 9   # another engineer's run of the same set-up finishes first
if [ ${#record[@]} -eq 0 ] && up_to_date; then
  exit 0
fi
start=$SECONDS
echo "hand-models: making $out/ (MediaPipe 0.10.21 hand models as ONNX)"

if [ ! -x "$venv/bin/python" ]; then
  python3 -m venv "$venv" || die "python3 -m venv $venv failed"
fi
want=$(sha_of "$reqs")
if [ "$(cat "$venv/.requirements.sha" 2>/dev/null)" != "$want" ]; then
  "$venv/bin/python" -m pip install --quiet --disable-pip-version-check -r "$reqs" ||
    die "pip install -r $reqs into $venv failed"
  echo "$want" > "$venv/.requirements.sha"
fi

wheel_sha=$(awk -v w="$wheel" '$2 == w { print $1 }' "$sums")
[ -n "$wheel_sha" ] || die "$sums has no sha256 for $wheel"
if [ -f "$cache/$wheel" ] && [ "$(sha_of "$cache/$wheel")" != "$wheel_sha" ]; then
  echo "hand-models: $cache/$wheel is not the expected wheel; downloading it again" >&2
  rm -f "$cache/$wheel"
fi
if [ ! -f "$cache/$wheel" ]; then
  # --python-version/--platform: the wheel for CPython 3.11 is the one with the
  # models, whatever Python runs this; nothing in it is installed or run.
  "$venv/bin/python" -m pip download --quiet --disable-pip-version-check --no-deps \
    mediapipe==0.10.21 --python-version 3.11 --only-binary=:all: \
    --platform manylinux_2_28_x86_64 -d "$cache" ||
    die "pip download of mediapipe==0.10.21 into $cache failed"
  [ -f "$cache/$wheel" ] || die "pip download did not produce $cache/$wheel"
fi

"$venv/bin/python" scripts/convert_mediapipe_hand.py --wheel "$cache/$wheel" --sums "$sums" \
  --out "$out" "${record[@]}" || die "conversion failed (see above); $out/ left as it was"

# Inputs changed by --record (the sums file): take them again for the stamp.
inputs=$(cat scripts/hand-models.sh scripts/convert_mediapipe_hand.py "$reqs" "$sums" | sha256sum | cut -d' ' -f1)
{
  echo "inputs $inputs"
  sha256sum "$out"/{palm_detection_lite,palm_detection_full,hand_landmark_lite,hand_landmark_full}.onnx \
    "$out"/handedness.txt "$out"/NOTICE
} > "$stamp.tmp"
mv "$stamp.tmp" "$stamp"
echo "hand-models: $out/ ready in $((SECONDS - start)) s"
