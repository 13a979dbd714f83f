"""Joint names of the shipped hand specs (hand-specs/*.toml).

- HandState carries every moving (non-fixed) joint, mimic joints included, in
  the spec's tree order (parent first; see `teleopd_hand_spec`):
  `state_joint_names`.
- JointTargets / position HandCommand carry the DoFs (moving joints that are
  not mimic) in spec file order: `command_joint_names`.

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
def _spec(name: str) -> dict:
    with open(spec_path(name), "rb") as f:
        return tomllib.load(f)


def _moving(j: dict) -> bool:
    return j.get("type", "revolute") != "fixed"


def _tree_order(spec: dict) -> list[dict]:
    """Joints parent-first, exactly as the Rust spec builder places them."""
    entries = spec.get("joint", [])
    links = {spec["hand"]["base_link"]}
    pending = list(entries)
    order: list[dict] = []
    while pending:
        rest = []
        for j in pending:
            if j.get("parent") in links:
                links.add(j.get("child", ""))
                order.append(j)
            else:
                rest.append(j)
        if len(rest) == len(pending):
            raise ValueError(f"joint {rest[0].get('name')!r}: parent link not in the tree")
        pending = rest
    return order


def state_joint_names(spec: str) -> list[str]:
    """Names of HandState position/velocity/effort entries (24 Shadow, 12 Inspire)."""
    return [j["name"] for j in _tree_order(_spec(spec)) if _moving(j)]


def command_joint_names(spec: str) -> list[str]:
    """Names of JointTargets / position HandCommand entries (the spec's DoFs)."""
    return [j["name"] for j in _spec(spec).get("joint", []) if _moving(j) and "mimic" not in j]
