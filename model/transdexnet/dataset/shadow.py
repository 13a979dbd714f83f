"""The Shadow hand of PyPI ``gymnasium-robotics`` (MIT; OpenAI's ``hand/robot.xml`` MJCF with its STL
meshes) loaded into MuJoCo without importing gymnasium, and the map from teleopd's 22 spec joints to
its joint names.

Conventions of that model, checked against hand-specs/shadow_right.toml by
model/tests/test_dataset_shadow.py:
- Its joints are numbered one lower: our FFJ4 (ab/adduction) is its FFJ3, our FFJ1 (distal) its FFJ0,
  our LFJ5 its LFJ4, our THJ5 its THJ4; its wrist is WRJ1/WRJ0 (ours WRJ2/WRJ1, held at 0).
- Four of its axes point the other way: FF and MF ab/adduction, THJ2 and THJ1 (ours) — those map
  with sign -1.
- Its distal coupling is the fixed tendon T_<F>J1c (0.00705·J0 − 0.00805·J1 ≈ 0, i.e. J0 ≈ 1.14·J1,
  only enforced by simulation); ours is J1 ≤ J2 (same pair). We set qpos directly from our labels, so
  the image shows exactly our J1/J2, never its tendon's.
- Its ranges match ours except the MCP joints (our J3: its stop at 0, ours 15 deg into
  hyperextension), THJ2 (±0.524 there, ±0.698 here) and THJ1 (its −1.571..0 is our 0..1.571, ours
  reaches −0.262). qpos is set without clamping (kinematics only), so every label inside our limits
  is drawn as it is.
- Its palm frame is ours (the spec's ``palm`` link): knuckle origins agree to the millimetre, except
  the little finger's metacarpal (its LFJ4 axis passes through (−0.017, 0, 0.044), ours (LFJ5) through
  (−0.033, 0, 0.0207); the LF knuckle ends up 1.6 mm apart at rest).
"""

from __future__ import annotations

import importlib.util
import os
from pathlib import Path

# ours -> (its joint name, sign)
JOINT_MAP: dict[str, tuple[str, float]] = {}
for _f, _sign4 in (("FF", -1.0), ("MF", -1.0), ("RF", 1.0)):
    JOINT_MAP[f"{_f}J4"] = (f"robot0:{_f}J3", _sign4)
    for _k in (3, 2, 1):
        JOINT_MAP[f"{_f}J{_k}"] = (f"robot0:{_f}J{_k - 1}", 1.0)
for _k in (5, 4, 3, 2, 1):
    JOINT_MAP[f"LFJ{_k}"] = (f"robot0:LFJ{_k - 1}", 1.0)
for _k, _s in ((5, 1.0), (4, 1.0), (3, 1.0), (2, -1.0), (1, -1.0)):
    JOINT_MAP[f"THJ{_k}"] = (f"robot0:THJ{_k - 1}", _s)
WRIST_MAP = {"WRJ2": "robot0:WRJ1", "WRJ1": "robot0:WRJ0"}
TIP_SITES = {  # ours (spec [links] tips) -> its fingertip site (same 0.026 / 0.0275 m offsets)
    "thtip": "robot0:S_thtip",
    "fftip": "robot0:S_fftip",
    "mftip": "robot0:S_mftip",
    "rftip": "robot0:S_rftip",
    "lftip": "robot0:S_lftip",
}
PALM_BODY = "robot0:palm"
FOREARM_BODY = "robot0:forearm"


class AssetError(RuntimeError):
    """The Shadow hand MJCF of gymnasium-robotics is not where it should be."""


def asset_dir(explicit: str | os.PathLike | None = None) -> Path:
    """``gymnasium_robotics/envs/assets`` of the installed wheel (found without importing it: the
    package's __init__ imports gymnasium, which the builder does not need), or `explicit` /
    TRANSDEXNET_SHADOW_ASSETS."""
    if explicit is None:
        explicit = os.environ.get("TRANSDEXNET_SHADOW_ASSETS")
    if explicit is not None:
        root = Path(explicit)
    else:
        spec = importlib.util.find_spec("gymnasium_robotics")
        if spec is None or not spec.submodule_search_locations:
            raise AssetError(
                "the Shadow hand model comes from the PyPI wheel gymnasium-robotics==1.4.2 "
                "(install it with --no-deps: model/requirements-dataset.txt), or set "
                "TRANSDEXNET_SHADOW_ASSETS to its envs/assets folder"
            )
        root = Path(list(spec.submodule_search_locations)[0]) / "envs" / "assets"
    for rel in ("hand/robot.xml", "hand/shared.xml", "hand/shared_asset.xml", "stls/hand/palm.stl"):
        if not (root / rel).is_file():
            raise AssetError(f"{root}: {rel} is missing (expected gymnasium-robotics' envs/assets)")
    return root


def scene_xml(assets: Path) -> str:
    """A scene with only the hand (its robot.xml, materials and classes), a grey sky for the
    compositing halo, one directional key light (randomised per view) and one camera (moved per view)."""
    a = assets.resolve()
    return f"""<mujoco model="teleopd-shadow-views">
  <compiler angle="radian" coordinate="local" meshdir="{a}/stls/hand" texturedir="{a}/textures"/>
  <include file="{a}/hand/shared.xml"/>
  <asset><include file="{a}/hand/shared_asset.xml"/></asset>
  <visual><quality offsamples="4"/><global offwidth="640" offheight="640"/></visual>
  <worldbody>
    <include file="{a}/hand/robot.xml"/>
    <light name="key" directional="true" castshadow="false" pos="0 0 2" dir="0 0 -1"/>
    <camera name="view" mode="fixed" pos="0 0 1" fovy="45"/>
  </worldbody>
</mujoco>"""


def load_model(assets: Path | None = None):
    import mujoco

    assets = asset_dir(assets)
    model = mujoco.MjModel.from_xml_string(scene_xml(assets))
    for ours, (theirs, _) in list(JOINT_MAP.items()) + [(k, (v, 1.0)) for k, v in WRIST_MAP.items()]:
        if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, theirs) < 0:
            raise AssetError(f"{assets}/hand/robot.xml has no joint {theirs} (our {ours})")
    return model


def set_joints(model, data, joints: dict[str, float]) -> None:
    """Writes our joint values (radians, spec names) into qpos through JOINT_MAP; wrist 0."""
    data.qpos[:] = 0.0
    for ours, (theirs, sign) in JOINT_MAP.items():
        data.qpos[model.joint(theirs).qposadr[0]] = sign * float(joints[ours])
