"""FreiHAND's layout (Zimmermann et al. 2019; the user downloads it under its licence) as a human
side: its annotated 21 keypoints -> landmark JSON Lines -> the same position-mode retargeting.

FreiHAND keeps, per set (``training`` or ``evaluation``), ``<set>_rgb/%08d.jpg`` (224x224 hand
crops) and ``<set>_xyz.json``: one list of 21 [x, y, z] per pose, metres, in the camera frame (x
right, y down, z forward) and in MediaPipe's order (wrist, thumb CMC/MCP/IP/tip, then index, middle,
ring, little MCP/PIP/DIP/tip). Those are the axes and order of teleopd's ``mediapipe_world`` landmark
format; the origin does not matter to the retargeting (it works in the hand's own wrist frame).
``training_rgb`` holds each pose four times (green screen plus three backgrounds): image k shows
pose k mod N. All four versions of a pose form one source, so they share a split.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from . import human


@dataclass(frozen=True)
class FreiSample:
    index: int  # image index
    pose: int  # index into <set>_xyz.json
    image: Path
    joints_raw: dict[str, float]
    residual_mm: float


def is_layout(root: Path) -> bool:
    return any((root / f"{s}_xyz.json").is_file() and (root / f"{s}_rgb").is_dir() for s in ("training", "evaluation"))


def label_layout(teleopd: Path, root: Path, work: Path, max_frames: int | None, which: str = "training"):
    xyz_path, rgb = root / f"{which}_xyz.json", root / f"{which}_rgb"
    if not xyz_path.is_file() or not rgb.is_dir():
        raise human.HumanSideError(f"{root}: no FreiHAND {which} set ({xyz_path.name}, {rgb.name}/)")
    xyz = json.loads(xyz_path.read_text())
    images = sorted(p for p in rgb.iterdir() if p.suffix.lower() in human.IMAGE_SUFFIXES)
    if not xyz or len(images) % len(xyz):
        raise human.HumanSideError(
            f"{root}: {len(images)} images in {rgb.name}/ is not a multiple of {len(xyz)} poses"
        )
    if max_frames is not None:
        images = images[:max_frames]
    work.mkdir(parents=True, exist_ok=True)
    lm, joints = work / "lm.jsonl", work / "joints.jsonl"
    poses = sorted({k % len(xyz) for k in range(len(images))})
    solved = {}
    for pose in poses:
        pts = xyz[pose]
        if len(pts) != 21 or any(len(p) != 3 for p in pts):
            raise human.HumanSideError(f"{xyz_path}: pose {pose} is not 21 [x, y, z] points")
        # One retarget run per pose: the solver warm-starts from the previous frame and its
        # smoothness term pulls towards it, so a file of unrelated images would give labels that
        # depend on the image order. Alone, each pose is solved from the solver's own start.
        lm.write_text(json.dumps({"t": 0.0, "format": "mediapipe_world", "side": "right", "points": pts}) + "\n")
        out = human.retarget(teleopd, lm, joints)
        if len(out) != 1:
            raise human.HumanSideError(f"{root}: retarget wrote {len(out)} lines for pose {pose}")
        solved[pose] = out[0]
    return [
        FreiSample(k, k % len(xyz), images[k], solved[k % len(xyz)]["joints_raw"],
                   float(solved[k % len(xyz)]["residual_mm"]))
        for k in range(len(images))
    ]
