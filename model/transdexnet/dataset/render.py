"""Nine views of the Shadow hand at a label, rendered offscreen by MuJoCo (EGL or OSMesa), with
seeded camera jitter, lighting and backgrounds. docs/DATASET.md describes the rig.

Cameras live in the spec's palm frame (x: towards the index finger side, y: the back of the hand,
-y the palm normal, z: wrist -> fingers), so the rig follows the hand, not the world.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import shadow

SIZE = 224
N_VIEWS = 9
FOVY_DEG = 45.0
# The hand spans ~0.22 m from the wrist to the finger pads: 0.36 m at 45 deg shows 0.30 m, so the
# open hand fills ~75% of the height, about as much as the human crop (MediaPipe's ROI is 2x the
# palm). Measured over the jittered rig: the tips of the rest pose and of poses drawn inside the
# limits stay inside the image but for extreme thumb / hyperextension poses (up to ~11 px out).
DISTANCE_M = 0.36
LOOK_AT_PALM = (0.005, 0.0, 0.09)  # middle of the palm + fingers box, palm frame, metres
RING_STEP_DEG = 40.0  # 9 x 40 deg: a full ring around the hand's long axis, from the palm side
TILT_DEG = 15.0  # alternate views tilted towards the fingertips (+) and the wrist (-)
# Jitter: a few degrees and centimetres, so that the nine views stay the documented rig.
JITTER = {"azimuth_deg": 4.0, "tilt_deg": 4.0, "roll_deg": 5.0, "distance_frac": 0.08, "look_at_m": 0.01}


def nominal_views() -> list[dict]:
    """The rig without jitter: per view the azimuth around the hand's z from the palm normal (-y)
    towards +x, and the tilt towards +z."""
    return [
        {"azimuth_deg": k * RING_STEP_DEG, "tilt_deg": TILT_DEG if k % 2 == 0 else -TILT_DEG}
        for k in range(N_VIEWS)
    ]


@dataclass(frozen=True)
class View:
    """A camera in the palm frame: position, rotation (columns: image right, image up, backwards —
    MuJoCo's camera frame, looking along -z), vertical field of view."""

    pos: np.ndarray
    rot: np.ndarray
    fovy_deg: float = FOVY_DEG

    def project(self, points_palm: np.ndarray, size: int = SIZE) -> np.ndarray:
        """Palm-frame points -> pixel (u right, v down), pixel centres at i + 0.5."""
        c = (np.asarray(points_palm) - self.pos) @ self.rot
        f = 0.5 * size / np.tan(np.radians(self.fovy_deg) / 2)
        return np.stack([size / 2 + f * c[:, 0] / -c[:, 2], size / 2 - f * c[:, 1] / -c[:, 2]], 1)


def view_from(azimuth_deg, tilt_deg, roll_deg=0.0, distance=DISTANCE_M, look_at=LOOK_AT_PALM) -> View:
    az, tl, rl = np.radians([azimuth_deg, tilt_deg, roll_deg])
    normal, side, up = np.array([0, -1.0, 0]), np.array([1.0, 0, 0]), np.array([0, 0, 1.0])
    d = np.cos(tl) * (np.cos(az) * normal + np.sin(az) * side) + np.sin(tl) * up  # towards camera
    back = d / np.linalg.norm(d)
    right = np.cross(up, back)
    right /= np.linalg.norm(right)
    upv = np.cross(back, right)
    c, s = np.cos(rl), np.sin(rl)
    right, upv = c * right + s * upv, -s * right + c * upv
    look = np.asarray(look_at, float)
    return View(pos=look + distance * back, rot=np.stack([right, upv, back], 1))


def jittered_views(rng: np.random.Generator) -> list[View]:
    out = []
    for v in nominal_views():
        out.append(
            view_from(
                v["azimuth_deg"] + rng.uniform(-1, 1) * JITTER["azimuth_deg"],
                v["tilt_deg"] + rng.uniform(-1, 1) * JITTER["tilt_deg"],
                rng.uniform(-1, 1) * JITTER["roll_deg"],
                DISTANCE_M * (1 + rng.uniform(-1, 1) * JITTER["distance_frac"]),
                np.asarray(LOOK_AT_PALM) + rng.uniform(-1, 1, 3) * JITTER["look_at_m"],
            )
        )
    return out


def background(rng: np.random.Generator, size: int = SIZE) -> np.ndarray:
    """One of four procedural backgrounds (u8 [size, size, 3]): a flat colour, a linear gradient,
    a checkerboard of random scale, or smooth colour noise (bilinear upsampled random grid)."""
    kind = rng.integers(4)
    c0, c1 = rng.uniform(0, 255, 3).astype(np.float32), rng.uniform(0, 255, 3).astype(np.float32)
    ramp = np.linspace(0, 1, size, dtype=np.float32)
    if kind == 0:
        img = np.broadcast_to(c0, (size, size, 3))
    elif kind == 1:
        a = rng.uniform(0, 2 * np.pi)
        t = ((np.cos(a) * (ramp[None, :] - 0.5) + np.sin(a) * (ramp[:, None] - 0.5)) / np.sqrt(2) + 0.5)
        img = c0 + t[..., None].astype(np.float32) * (c1 - c0)
    elif kind == 2:
        n = rng.integers(3, 13)
        cells = np.floor(ramp * n * 0.9999).astype(int)
        m = ((cells[:, None] + cells[None, :]) % 2)[..., None].astype(np.float32)
        img = c0 + m * (c1 - c0)
    else:
        g = rng.integers(3, 9)
        grid = rng.uniform(0, 255, (g, g, 3)).astype(np.float32)
        # Separable bilinear upsampling: rows, then columns.
        pos = ramp * (g - 1)
        i0 = np.minimum(pos.astype(int), g - 2)
        f = (pos - i0)[:, None]
        w = np.zeros((size, g), np.float32)
        w[np.arange(size), i0] = 1 - f[:, 0]
        w[np.arange(size), i0 + 1] = f[:, 0]
        img = np.matmul(w, np.tensordot(w, grid, (1, 0)))
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def _quat(rot: np.ndarray) -> np.ndarray:
    import mujoco

    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(rot).reshape(-1))
    return q


class Renderer:
    """Renders the nine views of one label. One MuJoCo GL context per instance (not thread-safe)."""

    def __init__(self, assets=None, size: int = SIZE):
        import mujoco

        self.mj = mujoco
        self.model = shadow.load_model(assets)
        m = self.model
        # Grey sky: the anti-aliased rim of the hand blends with it before it is composited.
        for t in range(m.ntex):
            if m.tex_type[t] == mujoco.mjtTexture.mjTEXTURE_SKYBOX:
                adr, n = m.tex_adr[t], m.tex_width[t] * m.tex_height[t] * m.tex_nchannel[t]
                m.tex_data[adr : adr + n] = 128
        # The forearm would fill most views: hidden (group 5 off), so the views show the hand.
        forearm = m.body(shadow.FOREARM_BODY).id
        m.geom_group[m.geom_bodyid == forearm] = 5
        self.option = mujoco.MjvOption()
        self.option.geomgroup[:] = [1, 1, 1, 0, 0, 0]
        self.data = mujoco.MjData(m)
        self.size = size
        self.gl = mujoco.Renderer(m, size, size)
        self.cam = m.camera("view").id
        self.light = m.light("key").id

    def palm_pose(self) -> tuple[np.ndarray, np.ndarray]:
        b = self.data.body(shadow.PALM_BODY)
        return b.xmat.reshape(3, 3).copy(), b.xpos.copy()

    def pose(self, joints: dict[str, float]) -> None:
        shadow.set_joints(self.model, self.data, joints)
        self.mj.mj_kinematics(self.model, self.data)

    def _place_camera(self, view: View) -> np.ndarray:
        m = self.model
        r, p = self.palm_pose()
        m.cam_pos[self.cam] = p + r @ view.pos
        m.cam_quat[self.cam] = _quat(r @ view.rot)
        m.cam_fovy[self.cam] = view.fovy_deg
        self.mj.mj_camlight(m, self.data)
        return r

    def segment(self, view: View, sites: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """MuJoCo's segmentation of the current pose from `view`: (object id, object type) per
        pixel, -1 for the background. ``sites=True`` draws only the sites of group 3 (the
        fingertip sites) instead of the hand's geoms."""
        self._place_camera(view)
        option = self.option
        if sites:
            option = self.mj.MjvOption()
            option.geomgroup[:] = 0
            option.sitegroup[:] = [0, 0, 0, 1, 0, 0]
        self.gl.update_scene(self.data, camera=self.cam, scene_option=option)
        self.gl.enable_segmentation_rendering()
        seg = self.gl.render().copy()
        self.gl.disable_segmentation_rendering()
        return seg[..., 0], seg[..., 1]

    def render_view(self, view: View, rng: np.random.Generator | None, segmentation=False):
        """The current pose from `view`; with `rng`, random lighting and background (composited
        through the segmentation mask). Returns u8 [size, size, 3] (or the hand mask with
        ``segmentation=True``)."""
        m, d = self.model, self.data
        r = self._place_camera(view)
        if rng is not None:
            m.vis.headlight.ambient[:] = rng.uniform(0.1, 0.4)
            m.vis.headlight.diffuse[:] = rng.uniform(0.2, 0.6)
            # Key light from the camera's half-space, up to 60 deg off the view axis.
            back = r @ view.rot[:, 2]
            d_light = -back + rng.uniform(-0.9, 0.9, 3)
            m.light_dir[self.light] = d_light / np.linalg.norm(d_light)
            m.light_diffuse[self.light] = rng.uniform(0.3, 0.9) * rng.uniform(0.85, 1.0, 3)
        else:
            m.vis.headlight.ambient[:] = 0.25
            m.vis.headlight.diffuse[:] = 0.4
            m.light_dir[self.light] = -(r @ view.rot[:, 2])
            m.light_diffuse[self.light] = 0.6
        self.mj.mj_camlight(m, d)
        self.gl.update_scene(d, camera=self.cam, scene_option=self.option)
        if segmentation:
            self.gl.enable_segmentation_rendering()
            seg = self.gl.render()
            self.gl.disable_segmentation_rendering()
            return seg[..., 0] >= 0
        rgb = self.gl.render().copy()
        if rng is None:
            return rgb
        self.gl.enable_segmentation_rendering()
        mask = self.gl.render()[..., 0] >= 0
        self.gl.disable_segmentation_rendering()
        bg = background(rng, self.size)
        return np.where(mask[..., None], rgb, bg)

    def render_views(self, joints: dict[str, float], rng: np.random.Generator) -> np.ndarray:
        """u8 [9, size, size, 3]: the nine jittered views of `joints`, randomised by `rng`."""
        self.pose(joints)
        views = jittered_views(rng)
        return np.stack([self.render_view(v, rng) for v in views])

    def close(self) -> None:
        self.gl.close()
