"""The Shadow hand spec's kinematic tree (hand-specs/shadow_right.toml) in numpy: joint names, limits,
couplings and forward kinematics. Pure functions; the renderer's test compares MuJoCo against these.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..spec import N_JOINTS as N_LABEL_JOINTS
from ..spec import WRIST_JOINTS, default_spec_path
from ..spec import HandSpecError as SpecError


def rpy_matrix(rpy) -> np.ndarray:
    """R = Rz(yaw)·Ry(pitch)·Rx(roll), the spec's convention (docs/HAND_SPECS.md)."""
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1.0]])
    ry = np.array([[cp, 0, sp], [0, 1.0, 0], [-sp, 0, cp]])
    rx = np.array([[1.0, 0, 0], [0, cr, -sr], [0, sr, cr]])
    return rz @ ry @ rx


def axis_angle(axis, angle: float) -> np.ndarray:
    a = np.asarray(axis, float)
    a = a / np.linalg.norm(a)
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * (k @ k)


@dataclass(frozen=True)
class Joint:
    name: str
    parent: str
    child: str
    xyz: np.ndarray
    rot: np.ndarray  # origin rotation (from rpy)
    axis: np.ndarray | None  # None for a fixed joint
    lower: float
    upper: float
    locked: float | None


@dataclass(frozen=True)
class HandSpec:
    name: str
    base_link: str
    joints: tuple[Joint, ...]
    couplings: tuple[tuple[str, str], ...]  # (distal, middle)
    tips: tuple[str, ...]  # thumb first

    @property
    def label_names(self) -> tuple[str, ...]:
        return tuple(j.name for j in self.joints if j.axis is not None and j.name not in WRIST_JOINTS)

    @property
    def label_limits(self) -> np.ndarray:
        """[22, 2] lower/upper in radians, spec order."""
        by = {j.name: j for j in self.joints}
        return np.array([[by[n].lower, by[n].upper] for n in self.label_names])

    def link_poses(self, q: dict[str, float]) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """World (base-frame) pose (R, p) of every link for joint values `q` (missing joints: their
        locked value or 0). Joints rotate about their axis in the child frame after the origin."""
        poses = {self.base_link: (np.eye(3), np.zeros(3))}
        for j in self.joints:  # the spec lists parents before children
            if j.parent not in poses:
                raise SpecError(f"joint {j.name}: parent {j.parent} comes after it")
            r, p = poses[j.parent]
            rc = r @ j.rot
            if j.axis is not None:
                value = q.get(j.name, j.locked if j.locked is not None else 0.0)
                rc = rc @ axis_angle(j.axis, value)
            poses[j.child] = (rc, p + r @ j.xyz)
        return poses

    def points_in(self, frame: str, links, q: dict[str, float]) -> np.ndarray:
        """Origins of `links` expressed in link `frame`, [len(links), 3] metres."""
        poses = self.link_poses(q)
        rf, pf = poses[frame]
        return np.array([rf.T @ (poses[n][1] - pf) for n in links])


def load_spec(path: Path | str | None = None) -> HandSpec:
    path = Path(path) if path is not None else default_spec_path()
    try:
        with open(path, "rb") as f:
            raw = tomllib.load(f)
    except FileNotFoundError as e:
        raise SpecError(f"hand spec not found: {path}") from e
    except tomllib.TOMLDecodeError as e:
        raise SpecError(f"hand spec {path} is not valid TOML: {e}") from e
    joints = []
    for j in raw.get("joint", []):
        fixed = j.get("type", "revolute") == "fixed"
        joints.append(
            Joint(
                name=j["name"],
                parent=j["parent"],
                child=j["child"],
                xyz=np.array(j.get("xyz", [0.0, 0.0, 0.0]), float),
                rot=rpy_matrix(j.get("rpy", [0.0, 0.0, 0.0])),
                axis=None if fixed else np.array(j["axis"], float),
                lower=float(j.get("lower", 0.0)),
                upper=float(j.get("upper", 0.0)),
                locked=j.get("locked"),
            )
        )
    spec = HandSpec(
        name=raw["hand"]["name"],
        base_link=raw["hand"]["base_link"],
        joints=tuple(joints),
        couplings=tuple((c["distal"], c["middle"]) for c in raw.get("coupling", [])),
        tips=tuple(raw.get("links", {}).get("tips", [])),
    )
    if len(spec.label_names) != N_LABEL_JOINTS:
        raise SpecError(
            f"{path}: {len(spec.label_names)} non-wrist movable joints, expected {N_LABEL_JOINTS}"
        )
    return spec
