"""The rendered Shadow hand (gymnasium-robotics' MJCF in MuJoCo) against teleopd's hand spec: joint
names, signs and couplings, fingertip positions, and fingertip pixels against the spec's forward
kinematics projected through the documented cameras. CPU (Mesa llvmpipe through EGL), a few seconds."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from transdexnet.dataset import kinematics, render, shadow  # noqa: E402

import mujoco  # noqa: E402  (after transdexnet.dataset, which picks MUJOCO_GL=egl)


@pytest.fixture(scope="module")
def spec():
    return kinematics.load_spec()


@pytest.fixture(scope="module")
def model():
    return shadow.load_model()


def tips_in_palm(model, data, spec, q):
    shadow.set_joints(model, data, q)
    mujoco.mj_kinematics(model, data)
    b = data.body(shadow.PALM_BODY)
    r, p = b.xmat.reshape(3, 3), b.xpos
    return np.array([r.T @ (data.site(shadow.TIP_SITES[t]).xpos - p) for t in spec.tips])


def mid_pose(spec):
    lim = spec.label_limits
    return dict(zip(spec.label_names, lim.mean(1)))


def test_joint_map_covers_the_spec_and_the_mjcf(spec, model):
    assert sorted(shadow.JOINT_MAP) == sorted(spec.label_names)
    theirs = [t for t, _ in shadow.JOINT_MAP.values()] + list(shadow.WRIST_MAP.values())
    assert len(set(theirs)) == len(theirs) == 24
    hinges = {model.joint(i).name for i in range(model.njnt) if model.jnt_type[i] == mujoco.mjtJoint.mjJNT_HINGE}
    assert hinges == set(theirs), "every hinge of robot.xml is mapped, and only those"
    # Its numbering is ours minus one (FFJ4 -> FFJ3, THJ1 -> THJ0).
    for ours, (t, _) in shadow.JOINT_MAP.items():
        assert t == f"robot0:{ours[:3]}{int(ours[3]) - 1}"


def test_fingertips_agree_with_the_spec_at_random_poses(spec, model):
    data = mujoco.MjData(model)
    lim = spec.label_limits
    rng = np.random.default_rng(7)
    worst = np.zeros(5)
    for _ in range(50):
        q = dict(zip(spec.label_names, rng.uniform(lim[:, 0], lim[:, 1])))
        ours = spec.points_in("palm", spec.tips, q)
        err = np.linalg.norm(ours - tips_in_palm(model, data, spec, q), axis=1)
        worst = np.maximum(worst, err)
    # Thumb base 0.42 mm and the little finger's metacarpal 1.8 mm apart in the two models
    # (shadow.py's docstring); a wrong sign or joint moves a tip by centimetres.
    assert worst[0] < 1e-3 and np.all(worst[1:4] < 1e-5) and worst[4] < 2.5e-3, worst


@pytest.mark.parametrize("joint", kinematics.load_spec().label_names)
def test_each_joint_moves_the_tips_the_same_way(spec, model, joint):
    """One joint at a time from the middle of the ranges: the tips' displacement in MuJoCo equals
    the spec's (this is where a flipped axis or a swapped J1/J2 shows)."""
    data = mujoco.MjData(model)
    q0 = mid_pose(spec)
    q1 = dict(q0)
    q1[joint] += 0.4 if q0[joint] + 0.4 <= spec.label_limits[spec.label_names.index(joint), 1] else -0.4
    ours = spec.points_in("palm", spec.tips, q1) - spec.points_in("palm", spec.tips, q0)
    theirs = tips_in_palm(model, data, spec, q1) - tips_in_palm(model, data, spec, q0)
    assert np.linalg.norm(ours, axis=1).max() > 5e-3, "the joint moves some tip"
    assert np.abs(ours - theirs).max() < 1.5e-3, (joint, ours, theirs)


def test_distal_couplings_are_the_same_joint_pairs(spec, model):
    """Ours: J1 <= J2 ([[coupling]]); its fixed tendon T_<F>J1c ties its J0 and J1: the same pair."""
    for distal, middle in spec.couplings:
        finger = distal[:2]
        t = model.tendon(f"robot0:T_{finger}J1c")
        adr, num = model.tendon_adr[t.id], model.tendon_num[t.id]
        joints = {model.joint(model.wrap_objid[adr + k]).name for k in range(num)}
        assert joints == {shadow.JOINT_MAP[distal][0], shadow.JOINT_MAP[middle][0]}


def test_ranges_agree_except_the_documented_joints(spec, model):
    """Its MCP joints (our J3) stop at 0, ours go 15 deg into hyperextension; its THJ1 (our THJ2) is
    narrower; our THJ1 reaches 15 deg past its range. qpos is set unclamped, so all render as given."""
    differ = set()
    for (lo, hi), name in zip(spec.label_limits, spec.label_names):
        theirs, sign = shadow.JOINT_MAP[name]
        tlo, thi = sorted(sign * model.joint(theirs).range)
        if abs(tlo - lo) > 2e-3 or abs(thi - hi) > 2e-3:
            differ.add(name)
    assert differ == {"FFJ3", "MFJ3", "RFJ3", "LFJ3", "THJ2", "THJ1"}


@pytest.fixture(scope="module")
def renderer():
    r = render.Renderer()
    yield r
    r.close()


def poses(spec):
    lim = spec.label_limits
    rng = np.random.default_rng(3)
    yield dict(zip(spec.label_names, np.zeros(22)))
    yield dict(zip(spec.label_names, rng.uniform(lim[:, 0], lim[:, 1])))


def test_rendered_fingertips_are_where_the_spec_projects_them(spec, renderer):
    """Per view (nine jittered cameras) and pose: the centroid of each fingertip site's pixels in
    MuJoCo's segmentation is where the spec's FK tip projects through View.project, and that pixel
    lies on the hand's silhouette in the image the dataset stores."""
    m = renderer.model
    site_type = int(mujoco.mjtObj.mjOBJ_SITE)
    worst = dict.fromkeys(spec.tips, 0.0)
    checked = 0
    for k, q in enumerate(poses(spec)):
        renderer.pose(q)
        tips = spec.points_in("palm", spec.tips, q)
        for view in render.jittered_views(np.random.default_rng(k)):
            uv = view.project(tips)
            hand, _ = renderer.segment(view)
            for name, (u, v) in zip(spec.tips, uv):
                sid = m.site(shadow.TIP_SITES[name]).id
                # This site alone (the others moved out of the drawn group): nothing hides it.
                saved = m.site_group.copy()
                m.site_group[:] = 4
                m.site_group[sid] = 3
                try:
                    obj, typ = renderer.segment(view, sites=True)
                finally:
                    m.site_group[:] = saved
                ys, xs = np.nonzero((obj == sid) & (typ == site_type))
                if len(xs) == 0 or xs.min() == 0 or ys.min() == 0 or max(xs.max(), ys.max()) == render.SIZE - 1:
                    # Cut by the image's edge (an extreme pose, render.py): its centroid is biased.
                    assert not (4 < u < render.SIZE - 4 and 4 < v < render.SIZE - 4), (name, u, v)
                    continue
                checked += 1
                err = np.hypot(xs.mean() + 0.5 - u, ys.mean() + 0.5 - v)
                worst[name] = max(worst[name], err)
                assert hand[int(v), int(u)] >= 0, f"{name} projects off the hand's silhouette"
    print("worst fingertip pixel error:", worst, "over", checked)
    assert checked >= 80, "nearly all of 2 poses x 9 views x 5 tips are inside the image"
    # ~0.85 px per mm at 0.32 m. The little finger's tip sits up to 2.5 mm off in the two models
    # (its metacarpal, see shadow.py), the thumb's base 0.4 mm.
    assert max(worst[t] for t in ("thtip", "fftip", "mftip", "rftip")) < 1.0, worst
    assert worst["lftip"] < 3.0, worst


def test_views_are_seeded_and_composited(spec, renderer):
    q = mid_pose(spec)
    a = renderer.render_views(q, np.random.default_rng(5))
    b = renderer.render_views(q, np.random.default_rng(5))
    c = renderer.render_views(q, np.random.default_rng(6))
    assert a.shape == (9, 224, 224, 3) and a.dtype == np.uint8
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)
    # Background pixels are the composited background, not MuJoCo's grey sky.
    renderer.pose(q)
    mask, _ = renderer.segment(render.jittered_views(np.random.default_rng(5))[0])
    bg = a[0][mask < 0]
    assert not np.all(bg == 128)
