#!/usr/bin/env bash
# Runs every test of the project from a clean checkout: the Rust workspace
# (unit, integration, property tests), lint gates, and the Python tests.
# Set-up it needs (a Python venv with pinned test packages) is made here.
set -euo pipefail
cd "$(dirname "$0")/.."

step() { printf '\n== %s ==\n' "$*"; }

step "Python environment (.venv)"
scripts/python-env.sh
scripts/model-env.sh     # .venv-model: PyTorch + ONNX for model/ (docs/TRANSDEXNET.md)
scripts/system-deps.sh   # Debian packages of the service sandbox tests (docs/SERVICE.md)
scripts/vivid-vm/run.sh  # V4L2 against the vivid driver in a VM: opt-in, TELEOPD_VIVID=1 (docs/CAMERA.md)

step "cargo fmt --check"
cargo fmt --all -- --check

step "cargo clippy (all targets, warnings are errors)"
cargo clippy --workspace --all-targets --locked -- -D warnings

step "cargo test (workspace)"
cargo test --workspace --locked

if compgen -G "clients/**/test_*.py" >/dev/null || find clients -name 'test_*.py' | grep -q .; then
  step "pytest (clients)"
  .venv/bin/python -m pytest -q clients
fi

step "pytest (model)"
.venv-model/bin/python -m pytest -q model/tests
