#!/usr/bin/env bash
# Creates .venv with the pinned Python packages the tests and clients need.
set -euo pipefail
cd "$(dirname "$0")/.."
if [ ! -x .venv/bin/python ]; then
  python3 -m venv .venv
fi
stamp=.venv/.requirements.sha
want=$(sha256sum requirements-dev.txt | cut -d' ' -f1)
if [ "$(cat "$stamp" 2>/dev/null)" != "$want" ]; then
  .venv/bin/python -m pip install --quiet --disable-pip-version-check -r requirements-dev.txt
  echo "$want" > "$stamp"
fi
clients/python/compat-env.sh   # venvs of Python 3.9 and 3.10 for the client's tests (clients/python/tests/test_compat.py)
scripts/hand-models.sh   # models/mediapipe/: MediaPipe hand models as ONNX for daemon/hand-landmarker
