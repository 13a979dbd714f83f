#!/usr/bin/env bash
# The demo: build teleopd and run the embedded default pipeline — a synthetic
# right hand (open, fist, pinch, point, peace, thumbs-up, waving; sensor-like
# noise and dropped frames) → retarget → simulated Shadow and Inspire hands —
# with a live one-line status. Ctrl-C stops it in order. Extra arguments go to
# `teleopd run` (e.g. `scripts/demo.sh --duration 10`).
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --locked -p teleopd
exec target/release/teleopd run "$@"
