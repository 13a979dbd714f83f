"""Shared helpers for the teleopd_client tests: repo paths and the Rust tools."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[3]
sys.path.insert(0, str(REPO_ROOT / "clients" / "python"))


def cargo() -> str:
    c = os.environ.get("CARGO") or shutil.which("cargo")
    if c is None:
        home = Path.home() / ".cargo" / "bin" / "cargo"
        if home.exists():
            return str(home)
        raise RuntimeError("cargo not found (set $CARGO or put cargo on PATH)")
    return c


def cargo_run(args: list[str], timeout: float = 900) -> str:
    """Run cargo in the repository root, returning stdout (raising with stderr on failure)."""
    p = subprocess.run(
        [cargo(), *args], cwd=REPO_ROOT, capture_output=True, text=True, timeout=timeout
    )
    if p.returncode != 0:
        raise RuntimeError(f"cargo {' '.join(args)} failed:\n{p.stderr[-4000:]}")
    return p.stdout
