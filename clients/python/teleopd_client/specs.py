"""Joint names of the shipped hand specs (hand-specs/*.toml).

- HandState carries every moving (non-fixed) joint in spec file order,
  mimic joints included: `state_joint_names`.
- JointTargets / position HandCommand carry the DoFs (moving joints that are
  not mimic) in the same order: `command_joint_names`.

Specs are looked up in `$TELEOPD_HAND_SPECS` first (as the daemon does), then
in the repository's hand-specs/ directory.
"""

from __future__ import annotations

import os
import tomllib
from functools import lru_cache
from pathlib import Path

REPO_SPECS = Path(__file__).resolve().parents[3] / "hand-specs"


def spec_path(name: str) -> Path:
    if name.endswith(".toml") or "/" in name:
        return Path(name)
    env = os.environ.get("TELEOPD_HAND_SPECS")
    if env and (Path(env) / f"{name}.toml").exists():
        return Path(env) / f"{name}.toml"
    p = REPO_SPECS / f"{name}.toml"
    if not p.exists():
        raise FileNotFoundError(f"no hand spec {name!r} in $TELEOPD_HAND_SPECS or {REPO_SPECS}")
    return p


@lru_cache(maxsize=None)
def _joints(name: str) -> tuple[dict, ...]:
    with open(spec_path(name), "rb") as f:
        return tuple(j for j in tomllib.load(f).get("joint", []) if j.get("type", "revolute") != "fixed")


def state_joint_names(spec: str) -> list[str]:
    """Names of HandState position/velocity/effort entries (24 Shadow, 12 Inspire)."""
    return [j["name"] for j in _joints(spec)]


def command_joint_names(spec: str) -> list[str]:
    """Names of JointTargets / position HandCommand entries (the spec's DoFs)."""
    return [j["name"] for j in _joints(spec) if "mimic" not in j]
