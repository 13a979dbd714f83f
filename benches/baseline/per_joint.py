#!/usr/bin/env python3
"""Per-finger and per-joint comparison of teleopd against dex-retargeting 0.5.0 and the human (issue 13).

    .venv/bin/python benches/baseline/per_joint.py SEQUENCE [--side right|left] [--hands shadow,inspire]
        [--modes vector,dexpilot] [--rate HZ] [--variants base,...] [--dex-python PY] [--out DIR] [--json]

SEQUENCE: `video` (benches/data/human_hand_video.mediapipe.jsonl), `hololens`
(../shared/data/real-hands/hololens2_right.jsonl) or a landmark JSON Lines path.
--side left mirrors the sequence (x -> -x in the input frame; `side` set to left) and uses the left specs,
URDFs and dex-retargeting's left configs. --rate resamples the sequence (linear interpolation of every
point inside tracked stretches; a gap over 0.25 s is not bridged) to test rate-dependent terms.

Runs, all with the wrist free and no filter (raw solver output, as issue 13's figures):
  * teleopd (target/release/teleopd retarget --free-wrist --no-filter) on the shipped specs, plus the
    candidate variants named in --variants (see VARIANTS below; each is a spec copy or an input
    transform written under the output folder, never a change in the repo);
  * dex-retargeting 0.5.0 (its teleop configs, low-pass off) in the dex venv (--dex-python, default
    /tmp/baseline/venv-dex/bin/python, see benches/baseline/README.md), cached per input file.
Scores (score_retarget.py's definitions, imported from ../shared/tools/score_retarget.py): shape =
median Kabsch residual of palm -> {5 tips, 5 middles} against scale x the human's wrist -> {tips, PIP/IP};
pinch = median |robot - scaled human| thumb-tip distance; success = share of scaled-human pinches
(< 20 mm) the robot also closes under 20 mm. Shadow outputs are scored on dex-urdf's Shadow URDF at
scale 1.2 (as the judge does); Inspire outputs on the FK of the model that produced them (teleopd's spec,
dex-urdf's URDF), tips and intermediate-link origins, at scale 1.15.
Breakdowns: per finger (shape of its tip and middle point, pinch error and success of its thumb pair),
per frame class of the human hand (open / mid / fist / pinch, see `frame_class`), per joint (median
|teleopd - dex|, median signed difference, share of frames at a limit for each solver), and the J1 > J2
violations of dex-retargeting's Shadow solutions (dex-urdf has no coupling; the real hand has).
Outputs: DIR (default .cache/per_joint/<sequence>_<side>[_<rate>hz]) holds the inputs, outputs and
summary.json.
"""
import argparse
import hashlib
import importlib.util
import json
import math
import os
import re
import subprocess
import sys
import time
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
SHARED = ROOT.parent / "shared"
REF = SHARED / "reference" / "robots"
SEQUENCES = {
    "video": ROOT / "benches/data/human_hand_video.mediapipe.jsonl",
    "hololens": SHARED / "data/real-hands/hololens2_right.jsonl",
}
OXR = [1, 2, 3, 4, 5, 7, 8, 9, 10, 12, 13, 14, 15, 17, 18, 19, 20, 22, 23, 24, 25]
WXR = [0, 1, 2, 3, 4, 6, 7, 8, 9, 11, 12, 13, 14, 16, 17, 18, 19, 21, 22, 23, 24]
FINGERS = ["thumb", "index", "middle", "ring", "little"]
# Task links in the score's order: 5 tips then 5 "middles" (PIP / thumb MCP), thumb first.
SCORE_LINKS = {
    "shadow": ("palm", ["thtip", "fftip", "mftip", "rftip", "lftip",
                        "thmiddle", "ffmiddle", "mfmiddle", "rfmiddle", "lfmiddle"], 1.2),
    "inspire": ("base", ["thumb_tip", "index_tip", "middle_tip", "ring_tip", "pinky_tip",
                         "thumb_intermediate", "index_intermediate", "middle_intermediate",
                         "ring_intermediate", "pinky_intermediate"], 1.15),
}
DEX_URDF = {"shadow": "shadow_hand/shadow_hand_{side}.urdf", "inspire": "inspire_hand/inspire_hand_{side}.urdf"}
# Human size reference for the per-operator scaling candidate: the robot's own wrist -> middle knuckle
# length divided by the spec scaling is the human palm the spec's scaling was chosen for
# (Shadow 0.099 m / 1.2 = 82.5 mm; Inspire 0.1055 m / 1.15 = 91.7 mm, from the specs' comments).
ROBOT_PALM_M = {"shadow": 0.099, "inspire": 0.1055}


def load_score_tool(path):
    spec = importlib.util.spec_from_file_location("score_retarget", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def read_lines(path):
    return [json.loads(l) for l in open(path) if l.strip()]


def write_lines(path, lines):
    with open(path, "w") as f:
        for l in lines:
            f.write(json.dumps(l, separators=(",", ":")) + "\n")


def points21(line):
    p = line["points"]
    return {"openxr26": lambda: [p[i] for i in OXR], "webxr25": lambda: [p[i] for i in WXR]}.get(
        line["format"], lambda: p)()


def mirror(lines):
    out = []
    for l in lines:
        m = dict(l, side="left" if l.get("side", "right") == "right" else "right",
                 points=[[-x, y, z] for x, y, z in l["points"]])
        if "orientations" in l:
            m["orientations"] = [[x, -y, -z, w] for x, y, z, w in l["orientations"]]
        out.append(m)
    return out


def resample(lines, rate, max_gap=0.25):
    """Linear interpolation of all points at `rate` Hz inside stretches without a gap > max_gap s."""
    out, dt = [], 1.0 / rate
    for a, b in zip(lines, lines[1:]):
        ta, tb = a["t"], b["t"]
        if tb - ta > max_gap:
            out.append(dict(a))
            continue
        t = ta if not out or out[-1]["t"] < ta - 1e-9 else out[-1]["t"] + dt
        while t < tb - 1e-9:
            u = (t - ta) / (tb - ta)
            pts = [[pa[k] + u * (pb[k] - pa[k]) for k in range(3)] for pa, pb in zip(a["points"], b["points"])]
            out.append(dict(a, t=round(t, 6), points=pts))
            t += dt
    out.append(dict(lines[-1]))
    return out


# ---------------------------------------------------------------- kinematics of a teleopd spec (TOML)

def rot_rpy(r, p, y):
    return mat_mul(mat_mul(rot_axis([0, 0, 1], y), rot_axis([0, 1, 0], p)), rot_axis([1, 0, 0], r))


def rot_axis(axis, a):
    import numpy as np
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + math.sin(a) * k + (1 - math.cos(a)) * k @ k


def mat_mul(a, b):
    return a @ b


class SpecModel:
    """Forward kinematics of a teleopd hand spec, in the score tool's Urdf interface (pose(link, q))."""

    def __init__(self, path):
        import numpy as np
        spec = tomllib.load(open(path, "rb"))
        self.child_of, self.limits = {}, {}
        for j in spec["joint"]:
            m = j.get("mimic")
            self.child_of[j["child"]] = dict(
                name=j["name"], type=j.get("type", "revolute"), parent=j["parent"],
                xyz=np.array(j.get("xyz", [0, 0, 0]), float), R=rot_rpy(*j.get("rpy", [0, 0, 0])),
                axis=np.array(j.get("axis", [1, 0, 0]), float),
                mimic=(m["joint"], m.get("multiplier", 1.0), m.get("offset", 0.0)) if m else None)
            if j.get("type", "revolute") != "fixed" and not m:
                self.limits[norm_name(j["name"])] = (j["lower"], j["upper"])

    pose = None  # bound in main() to the score tool's Urdf.pose


def urdf_limits(path):
    import xml.etree.ElementTree as ET
    out = {}
    for j in ET.parse(path).getroot().findall("joint"):
        lim = j.find("limit")
        if j.get("type") == "revolute" and lim is not None and j.find("mimic") is None:
            out[norm_name(j.get("name"))] = (float(lim.get("lower")), float(lim.get("upper")))
    return out


# ---------------------------------------------------------------- scoring

def human_arrays(lines):
    import numpy as np
    return [np.asarray(points21(l), float) for l in lines]


def frame_class(h, scale):
    """open / mid / fist from the mean wrist -> fingertip distance of the four fingers over the palm length
    (wrist -> middle MCP): a straight finger is about as long as the palm (ratio ~1.9 open), a curled one
    folds its tip back over the palm (~1.0). open > 1.6, fist < 1.25; 'pinch' (a scaled thumb-tip distance
    under the score's 20 mm) takes precedence."""
    import numpy as np
    palm = np.linalg.norm(h[9] - h[0])
    ratio = np.mean([np.linalg.norm(h[i] - h[0]) for i in (8, 12, 16, 20)]) / palm
    if min(scale * np.linalg.norm(h[4] - h[i]) for i in (8, 12, 16, 20)) < 0.02:
        return "pinch"
    return "open" if ratio > 1.6 else "fist" if ratio < 1.25 else "mid"


def detailed_score(st, model, palm, links, qs, humans, scale, classes):
    """score_retarget.score's figures, plus per finger and per frame class."""
    import numpy as np
    human_idx = st.HUMAN
    per_point, pinch, succ = [], [], []  # per frame: 10 residuals; 4 pinch errors; 4 (close, hit)
    for q, h in zip(qs, humans):
        rp, pp = model.pose(palm, q)
        robot = np.array([rp.T @ (model.pose(l, q)[1] - pp) for l in links])
        target = np.array([(h[i] - h[0]) * scale for i in human_idx])
        per_point.append(st.kabsch_residual(robot, target))
        pe, sc = [], []
        for f in range(1, 5):
            dr, dh = np.linalg.norm(robot[0] - robot[f]), scale * np.linalg.norm(h[4] - h[human_idx[f]])
            pe.append(abs(dr - dh))
            sc.append((dh < 0.02, dh < 0.02 and dr < 0.02))
        pinch.append(pe)
        succ.append(sc)
    per_point, pinch = np.array(per_point), np.array(pinch)
    close = np.array([[c for c, _ in s] for s in succ])
    hit = np.array([[x for _, x in s] for s in succ])

    def summary(mask):
        if not mask.any():
            return None
        pp_, pi_, cl, ht = per_point[mask], pinch[mask], close[mask], hit[mask]
        return dict(frames=int(mask.sum()), shape_mm=round(float(np.median(pp_)) * 1000, 2),
                    shape_p90_mm=round(float(np.percentile(pp_, 90)) * 1000, 2),
                    pinch_mm=round(float(np.median(pi_)) * 1000, 2),
                    pinch_success=round(float(ht.sum() / cl.sum()), 3) if cl.sum() else None,
                    pinch_frames=int(cl.sum()))

    out = summary(np.ones(len(qs), bool))
    out["per_finger"] = {}
    for f, name in enumerate(FINGERS):
        d = dict(tip_mm=round(float(np.median(per_point[:, f])) * 1000, 2),
                 middle_mm=round(float(np.median(per_point[:, 5 + f])) * 1000, 2))
        if f:
            d["pinch_mm"] = round(float(np.median(pinch[:, f - 1])) * 1000, 2)
            c = close[:, f - 1].sum()
            d["pinch_success"] = round(float(hit[:, f - 1].sum() / c), 3) if c else None
            d["pinch_frames"] = int(c)
        out["per_finger"][name] = d
    cls = np.array(classes)
    out["per_class"] = {c: summary(cls == c) for c in ("open", "mid", "fist", "pinch")}
    out["_per_frame_shape_mm"] = (np.median(per_point, axis=1) * 1000).round(2).tolist()
    return out


def norm_name(n):
    """Joint names compared across models: the score tool's canon (prefix off, upper case), `_JOINT` off
    (dex-urdf's Inspire names are teleopd's spec names + `_joint`)."""
    n = next(iter(CANON({n: 0.0})))
    return n[:-6] if n.endswith("_JOINT") else n


def joints_of(out_line):
    return {norm_name(k): v for k, v in (out_line.get("joints_raw") or out_line["joints"]).items()}


def normalised(model):
    """A score-tool Urdf (or SpecModel) whose joint names (and mimic sources) are norm_name'd."""
    for j in model.child_of.values():
        j["name"] = norm_name(j["name"])
        if j["mimic"]:
            j["mimic"] = (norm_name(j["mimic"][0]),) + tuple(j["mimic"][1:])
    return model


def q_jitter(qs, lines):
    """Median |q(t+1) - 2 q(t) + q(t-1)| over joints and frames (both steps < 0.1 s), rad: what the
    smoothness term buys (the shape score does not see it)."""
    import numpy as np
    names = sorted(qs[0])
    q = np.array([[x[n] for n in names] for x in qs])
    t = np.array([l["t"] for l in lines])
    ok = (np.diff(t)[:-1] < 0.1) & (np.diff(t)[1:] < 0.1)
    acc = np.abs(q[2:] - 2 * q[1:-1] + q[:-2])[ok]
    return round(float(np.median(acc)), 5), round(float(np.percentile(acc, 99)), 4)


def per_joint(qa, qb, limits_a, limits_b):
    import numpy as np
    names = [n for n in qa[0] if n in qb[0]]
    rows = {}
    for n in names:
        a = np.array([q[n] for q in qa])
        b = np.array([q[n] for q in qb])
        at = lambda x, lim: float(np.mean((x <= lim[0] + 1e-3) | (x >= lim[1] - 1e-3))) if lim else None
        rows[n] = dict(abs_diff_med=round(float(np.median(np.abs(a - b))), 4),
                       diff_med=round(float(np.median(a - b)), 4),
                       at_limit_teleopd=round(at(a, limits_a.get(n)), 3) if limits_a.get(n) else None,
                       at_limit_dex=round(at(b, limits_b.get(n)), 3) if limits_b.get(n) else None)
    return rows


# ---------------------------------------------------------------- running the two solvers

def run_teleopd(spec, mode, inp, out, extra=(), env=None):
    cmd = [str(ROOT / "target/release/teleopd"), "retarget", "--hand", str(spec), "--mode", mode,
           "--input", str(inp), "--output", str(out), "--free-wrist", "--no-filter", *extra]
    r = subprocess.run(cmd, capture_output=True, text=True, env=env)
    if r.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)}\n{r.stderr}")
    m = re.search(r"solve median ([0-9.]+) µs", r.stderr)
    return float(m.group(1)) if m else None


def dex_worker(config, urdf_dir, inp, out, side):
    """Runs inside the dex venv: dex-retargeting's teleop pipeline, low-pass off, raw optimizer q."""
    import contextlib
    import io
    import numpy as np
    sys.path.insert(0, str(Path(__file__).parent))
    from dex_retargeting_baseline import to_mano
    from dex_retargeting.retargeting_config import RetargetingConfig
    RetargetingConfig.set_default_urdf_dir(str(urdf_dir))
    rt = RetargetingConfig.load_from_file(config, override={"low_pass_alpha": -1.0}).build()
    opt = rt.optimizer
    idx = opt.target_link_human_indices
    names = opt.robot.dof_joint_names
    with open(out, "w") as f:
        for line in read_lines(inp):
            pts = np.asarray(points21(line), float)
            joint_pos, _ = to_mano(pts, side)
            if opt.retargeting_type == "POSITION":
                ref = joint_pos[idx, :]
            else:
                ref = joint_pos[idx[1], :] - joint_pos[idx[0], :]
            with contextlib.redirect_stdout(io.StringIO()):
                tic = time.perf_counter()
                rt.retarget(ref)
                us = (time.perf_counter() - tic) * 1e6
            q = np.zeros(opt.robot.dof)
            q[opt.idx_pin2target] = rt.last_qpos
            if opt.adaptor is not None:
                q = opt.adaptor.forward_qpos(q)
            f.write(json.dumps({"t": line["t"], "joints_raw": dict(zip(names, map(float, q))),
                                "solve_us": round(us, 1)}) + "\n")


def run_dex(py, hand, mode, side, inp, cache):
    cfg = REF / "configs/teleop" / f"{hand}_hand_{side}{'_dexpilot' if mode == 'dexpilot' else ''}.yml"
    key = hashlib.sha1(Path(inp).read_bytes()).hexdigest()[:12]
    out = cache / f"dex_{hand}_{mode}_{key}.jsonl"
    if not out.exists():
        tmp = out.with_suffix(".part")
        r = subprocess.run([py, __file__, "--dex-worker", str(cfg), str(REF / "hands"), str(inp), str(tmp), side],
                           capture_output=True, text=True)
        if r.returncode != 0:
            raise SystemExit(r.stderr)
        tmp.rename(out)
    return out


# ---------------------------------------------------------------- candidate variants (teleopd only)

def spec_path(hand, side):
    return ROOT / "hand-specs" / f"{hand}_{side}.toml"


def spec_copy(dst, src, replace=None, dexpilot=None, drop_couplings=False):
    text = Path(src).read_text()
    if replace:
        for pat, new in replace.items():
            text, n = re.subn(pat, new, text, flags=re.M)
            assert n == 1, (pat, src)
    if dexpilot:
        body = "".join(f"{k} = {v!r}\n" for k, v in dexpilot.items())
        text = text.replace("[retarget.dexpilot]\n", "[retarget.dexpilot]\n" + body, 1)
    if drop_couplings:
        text = re.sub(r"\[\[coupling\]\]\ndistal = \"\w+\"\nmiddle = \"\w+\"\n", "", text)
    Path(dst).write_text(text)
    return dst


def palm_length_m(lines):
    import numpy as np
    return float(np.median([np.linalg.norm(np.subtract(points21(l)[9], points21(l)[0])) for l in lines]))


def scaled_input(lines, factor):
    """Points scaled about the wrist: the solver then targets factor x spec scaling x human."""
    out = []
    for l in lines:
        p21 = points21(l)
        w = p21[0]
        out.append(dict(l, points=[[w[k] + factor * (p[k] - w[k]) for k in range(3)] for p in l["points"]]))
    return out


def canonical_input(lines, frame):
    """canonical21 lines with the wrist frame estimated by `frame`:
    'dex3' - dex-retargeting's SVD plane of wrist, index MCP, middle MCP;
    'metacarpal' - OpenXR/WebXR metacarpal joints: the plane of wrist and the 4 finger metacarpal joints
       and 4 MCPs (9 points; the metacarpal joints lie close to the carpus, so they fix the palm plane
       where the MCPs alone are 4 noisy points on an arc); the distal axis wrist -> middle MCP."""
    import numpy as np
    out = []
    for l in lines:
        p = np.asarray(l["points"], float)
        p21 = np.asarray(points21(l), float)
        w = p21[0]
        if frame == "palm5":  # teleopd's own fit (daemon/landmarks canonical.rs): a check of this code
            pl = p21[[0, 5, 9, 13, 17]]
        elif frame == "dex3":
            pl = p21[[0, 5, 9]]
        elif frame == "metacarpal":
            assert l["format"] == "openxr26", "metacarpal frame needs openxr26 input"
            pl = np.concatenate([p21[[0, 5, 9, 13, 17]], p[[6, 11, 16, 21]]])
        else:
            raise ValueError(frame)
        c = pl - pl.mean(axis=0)
        normal = np.linalg.svd(c)[2][2]
        tri = np.cross(p21[5] - w, p21[17] - w)  # palmar on a right hand
        side = l.get("side", "right")
        dorsal = -normal * np.sign(normal @ tri) if side == "right" else normal * np.sign(normal @ tri)
        d = p21[9] - w
        z = d - dorsal * (d @ dorsal)
        z /= np.linalg.norm(z)
        y = dorsal - z * (dorsal @ z)
        y /= np.linalg.norm(y)
        x = np.cross(y, z)
        rot = np.stack([x, y, z], axis=1)
        can = (p21 - w) @ rot
        out.append({"t": l["t"], "format": "canonical21", "side": side, "points": can.round(6).tolist()})
    return out


def variants(hand, side, mode, lines, work, names):
    """label -> (spec, extra CLI args, input lines or None = the sequence itself)."""
    base = spec_path(hand, side)
    v = {"base": (base, [], None)}
    for n in sorted(names):
        if n.startswith("beta="):  # a smoothness sweep: beta=<value>
            v[n] = (base, ["--smoothness", n[5:]], None)
        if n.startswith("pinch="):  # DexPilot thresholds: pinch=<project_dist>/<escape_dist> (m)
            if mode == "dexpilot":
                pd, ed = map(float, n[6:].split("/"))
                v[n] = (spec_copy(work / f"{hand}_{side}_{n.replace('/', '_')}.toml", base,
                                  dexpilot={"project_dist": pd, "escape_dist": ed}), [], None)
        if n.startswith("inpalm="):  # human_frame_rpy = plain rotation, then <deg> about canonical y
            import numpy as np
            plain = [0.0, 0.0, math.pi / 2] if hand == "shadow" else [math.pi / 2, math.pi / 2, 0.0]
            r = rot_rpy(*plain) @ rot_axis([0, 1, 0], math.radians(float(n[7:])))
            rpy = [math.atan2(r[2, 1], r[2, 2]), -math.asin(max(-1.0, min(1.0, r[2, 0]))), math.atan2(r[1, 0], r[0, 0])]
            v[n] = (spec_copy(work / f"{hand}_{side}_{n}.toml", base,
                              {r"^human_frame_rpy = .*$": f"human_frame_rpy = [{', '.join(f'{x:.10f}' for x in rpy)}]"}),
                    [], None)
    if "beta0" in names:
        v["beta0"] = (base, ["--smoothness", "0"], None)
    if "beta_hz" in names:
        # beta per second rather than per frame: the spec's 4e-3 is dex-retargeting's, tuned on its 30 Hz
        # video; the same smoothing time constant at rate f needs beta x f / 30 (see docs/RETARGETING.md).
        import numpy as np
        rate = 1.0 / float(np.median(np.diff([l["t"] for l in lines])))
        v["beta_hz"] = (base, ["--smoothness", f"{4e-3 * rate / 30:.6g}"], None)
    if "rpy_plain" in names:
        # The frame rotation without the 6.3 / 7.1 deg in-palm "tuned" turn: the spec comments' matrices.
        rpy = "[0.0, 0.0, 1.5707963268]" if hand == "shadow" else "[1.5707963268, 1.5707963268, 0.0]"
        v["rpy_plain"] = (spec_copy(work / f"{hand}_{side}_rpy_plain.toml", base,
                                    {r"^human_frame_rpy = .*$": f"human_frame_rpy = {rpy}"}), [], None)
    if "opscale" in names:
        f = ROBOT_PALM_M[hand] / (SCORE_LINKS[hand][2] * palm_length_m(lines))
        v["opscale"] = (base, [], scaled_input(lines, f))
    if "palm5" in names:
        v["palm5"] = (base, [], canonical_input(lines, "palm5"))
    if "dex3" in names:
        v["dex3"] = (base, [], canonical_input(lines, "dex3"))
    if "metacarpal" in names and lines[0]["format"] == "openxr26":
        v["metacarpal"] = (base, [], canonical_input(lines, "metacarpal"))
    if "pinch_rel" in names and mode == "dexpilot":
        # Thresholds relative to the operator's palm (3 / 5 cm are for dex's ~9 cm reference palm).
        k = palm_length_m(lines) / 0.09
        v["pinch_rel"] = (spec_copy(work / f"{hand}_{side}_pinch_rel.toml", base,
                                    dexpilot={"project_dist": round(0.03 * k, 4), "escape_dist": round(0.05 * k, 4)}),
                          [], None)
    if "dexspec" in names:
        # teleopd's solver on dex-retargeting's own kinematics (dex-urdf URDF, its vectors and scaling):
        # compare.sh's spec, for this side. Isolates solver + objective from the model differences.
        text = (ROOT / "benches/baseline/dex_specs" / f"{hand}_dex.toml.in").read_text()
        text = text.replace("@REFERENCE@", str(REF.parent)).replace("_right.urdf", f"_{side}.urdf")
        text = text.replace('side = "right"', f'side = "{side}"')
        dst = work / f"{hand}_dex_{side}.toml"
        dst.write_text(text)
        v["dexspec"] = (dst, [], None)
    if "no_coupling" in names and hand == "shadow":
        v["no_coupling"] = (spec_copy(work / f"{hand}_{side}_nocoupling.toml", base, drop_couplings=True), [], None)
    return v


CANON = None


def main():
    global CANON
    if len(sys.argv) > 1 and sys.argv[1] == "--dex-worker":
        return dex_worker(*sys.argv[2:7])
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("sequence")
    ap.add_argument("--side", default="right", choices=["right", "left"])
    ap.add_argument("--hands", default="shadow,inspire")
    ap.add_argument("--modes", default="vector,dexpilot")
    ap.add_argument("--rate", type=float, default=0.0)
    ap.add_argument("--variants", default="base")
    ap.add_argument("--no-dex", action="store_true")
    ap.add_argument("--dex-python", default="/tmp/baseline/venv-dex/bin/python")
    ap.add_argument("--score-tool", default=str(SHARED / "tools/score_retarget.py"))
    ap.add_argument("--out", default=None)
    ap.add_argument("--json", action="store_true", help="print summary.json instead of the tables")
    a = ap.parse_args()
    import numpy as np
    st = load_score_tool(a.score_tool)
    CANON = st.canon
    SpecModel.pose = st.Urdf.pose
    src = SEQUENCES.get(a.sequence, Path(a.sequence))
    name = a.sequence if a.sequence in SEQUENCES else Path(a.sequence).stem
    work = Path(a.out or ROOT / ".cache/per_joint" / f"{name}_{a.side}{f'_{a.rate:g}hz' if a.rate else ''}")
    work.mkdir(parents=True, exist_ok=True)
    cache = ROOT / ".cache/per_joint/dex"
    cache.mkdir(parents=True, exist_ok=True)
    lines = read_lines(src)
    if a.side != lines[0].get("side", "right"):
        lines = mirror(lines)
    if a.rate:
        lines = resample(lines, a.rate)
    inp = work / "input.jsonl"
    write_lines(inp, lines)
    humans = human_arrays(lines)
    summary = dict(sequence=str(src), side=a.side, frames=len(lines), rate=a.rate or None,
                   palm_length_mm=round(palm_length_m(lines) * 1000, 1), runs={})
    names = set(a.variants.split(","))
    for hand in a.hands.split(","):
        palm, links, scale = SCORE_LINKS[hand]
        classes = [frame_class(h, scale) for h in humans]
        summary[f"classes_{hand}"] = {c: classes.count(c) for c in ("open", "mid", "fist", "pinch")}
        dex_model = normalised(st.Urdf(str(REF / "hands" / DEX_URDF[hand].format(side=a.side))))
        dex_limits = urdf_limits(REF / "hands" / DEX_URDF[hand].format(side=a.side))
        for mode in a.modes.split(","):
            key = f"{hand}_{mode}"
            run = summary["runs"][key] = {}
            dex_q = None
            if not a.no_dex:
                out = run_dex(a.dex_python, hand, mode, a.side, inp, cache)
                dex_lines = read_lines(out)
                dex_q = [joints_of(l) for l in dex_lines]
                run["dex"] = detailed_score(st, dex_model, palm, links, dex_q, humans, scale, classes)
                run["dex"]["solve_us_median"] = float(np.median([l["solve_us"] for l in dex_lines]))
                run["dex"]["q_jitter_rad"] = q_jitter(dex_q, lines)
                if hand == "shadow":
                    viol = {f: float(np.mean([q[f"{f}J1"] > q[f"{f}J2"] + 0.05 for q in dex_q]))
                            for f in ("FF", "MF", "RF", "LF")}
                    run["dex"]["j1_above_j2_share"] = viol
                    # What a coupled Shadow would do with dex's command: the filter chain's
                    # sum-preserving projection (a violated pair meets at its mean).
                    proj = []
                    for q in dex_q:
                        q = dict(q)
                        for f in ("FF", "MF", "RF", "LF"):
                            if q[f"{f}J1"] > q[f"{f}J2"]:
                                q[f"{f}J1"] = q[f"{f}J2"] = 0.5 * (q[f"{f}J1"] + q[f"{f}J2"])
                        proj.append(q)
                    s = detailed_score(st, dex_model, palm, links, proj, humans, scale, classes)
                    run["dex_coupled"] = {k: s[k] for k in ("shape_mm", "shape_p90_mm", "pinch_mm", "pinch_success")}
            for label, (spec, extra, vlines) in variants(hand, a.side, mode, lines, work, names).items():
                vin = inp
                if vlines is not None:
                    vin = work / f"input_{hand}_{label.replace('/', '_')}.jsonl"
                    write_lines(vin, vlines)
                out = work / f"teleopd_{hand}_{mode}_{label.replace('/', '_')}.jsonl"
                us = run_teleopd(spec, mode, vin, out, extra)
                q = [joints_of(l) for l in read_lines(out)]
                model = dex_model if hand == "shadow" or label == "dexspec" else normalised(SpecModel(spec))
                r = detailed_score(st, model, palm, links, q, humans, scale, classes)
                r["solve_us_median"] = us
                r["q_jitter_rad"] = q_jitter(q, lines)
                if label in ("base", "dexspec") and dex_q is not None:
                    lim = dex_limits if label == "dexspec" else SpecModel(spec).limits
                    r["per_joint_vs_dex"] = per_joint(q, dex_q, lim, dex_limits)
                    a_ = np.array(r["_per_frame_shape_mm"])
                    b_ = np.array(run["dex"]["_per_frame_shape_mm"])
                    r["frames_better_than_dex"] = round(float(np.mean(a_ < b_)), 3)
                run[label] = r
    (work / "summary.json").write_text(json.dumps(summary, indent=1))
    for run in summary["runs"].values():
        for r in run.values():
            r.pop("_per_frame_shape_mm", None)
    if a.json:
        print(json.dumps(summary, indent=1))
        return
    print(f"# {name} {a.side}{f' resampled {a.rate:g} Hz' if a.rate else ''}: {len(lines)} frames, "
          f"palm {summary['palm_length_mm']} mm, classes " + str({k[8:]: v for k, v in summary.items() if k.startswith("classes_")}))
    print(f"{'run':28s} {'shape':>6s} {'p90':>6s} {'pinch':>6s} {'succ':>6s} {'n':>4s} {'µs':>8s} {'jerk':>8s}")
    for key, run in summary["runs"].items():
        for label, r in run.items():
            if "shape_mm" not in r:
                continue
            print(f"{key + ' ' + label:28s} {r['shape_mm']:6.2f} {r['shape_p90_mm']:6.2f} {r['pinch_mm']:6.2f} "
                  f"{'' if r.get('pinch_success') is None else r['pinch_success']:>6} {r.get('pinch_frames', ''):>4} "
                  f"{r.get('solve_us_median') or '':>8} {r.get('q_jitter_rad', [''])[0]:>8}")


if __name__ == "__main__":
    main()
