"""The Shadow hand's 22 joints (names, order, limits) read from teleopd's hand spec.

The network predicts the hand's joints with the wrist fixed, as in the paper: every movable joint of
hand-specs/shadow_right.toml except WRJ2/WRJ1, in the file's order (FFJ4 FFJ3 FFJ2 FFJ1, MF…, RF…,
LFJ5…LFJ1, THJ5…THJ1). Limits come from the same file, never typed in.
"""

from __future__ import annotations

import os
import tomllib
from dataclasses import dataclass
from pathlib import Path

# The wrist is held fixed (the paper fixes both wrist joints of the Shadow hand).
WRIST_JOINTS = ("WRJ2", "WRJ1")
N_JOINTS = 22


class HandSpecError(ValueError):
    """The hand spec is missing or does not describe the 22 Shadow hand joints."""


def default_spec_path() -> Path:
    """hand-specs/shadow_right.toml of this checkout (model/ sits beside hand-specs/)."""
    env = os.environ.get("TRANSDEXNET_HAND_SPEC")
    if env:
        return Path(env)
    return Path(__file__).resolve().parents[2] / "hand-specs" / "shadow_right.toml"


@dataclass(frozen=True)
class JointTable:
    names: tuple[str, ...]
    lower: tuple[float, ...]
    upper: tuple[float, ...]

    def index(self, name: str) -> int:
        return self.names.index(name)


def load_joint_table(path: Path | str | None = None) -> JointTable:
    path = Path(path) if path is not None else default_spec_path()
    try:
        with open(path, "rb") as f:
            spec = tomllib.load(f)
    except FileNotFoundError as e:
        raise HandSpecError(f"hand spec not found: {path}") from e
    except tomllib.TOMLDecodeError as e:
        raise HandSpecError(f"hand spec {path} is not valid TOML: {e}") from e
    names, lower, upper = [], [], []
    for joint in spec.get("joint", []):
        if joint.get("type", "revolute") == "fixed" or joint["name"] in WRIST_JOINTS:
            continue
        try:
            lo, hi = float(joint["lower"]), float(joint["upper"])
        except KeyError as e:
            raise HandSpecError(f"{path}: joint {joint['name']} has no {e.args[0]} limit") from e
        if not lo < hi:
            raise HandSpecError(f"{path}: joint {joint['name']} has lower {lo} >= upper {hi}")
        names.append(joint["name"])
        lower.append(lo)
        upper.append(hi)
    if len(names) != N_JOINTS:
        raise HandSpecError(f"{path}: expected {N_JOINTS} hand joints without the wrist, found {len(names)}: {names}")
    return JointTable(tuple(names), tuple(lower), tuple(upper))
