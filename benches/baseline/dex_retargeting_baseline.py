#!/usr/bin/env python3
"""dex-retargeting baseline on a teleopd MediaPipe landmark file.

Reproduces dex-retargeting 0.5.0's own teleop pipeline
(example/vector_retargeting/detect_from_video.py + single_hand_detector.py):

  kp        = world_landmarks - wrist
  R_wrist   = estimate_frame_from_hand_points(kp)   (SVD plane fit of points 0,5,9)
  joint_pos = kp @ R_wrist @ OPERATOR2MANO_RIGHT
  ref_value = joint_pos[task_idx] - joint_pos[origin_idx]      (vector / DexPilot)
  qpos      = retargeting.retarget(ref_value)

The example's detector module (single_hand_detector.py) is not in the wheel;
its two pieces used here (OPERATOR2MANO and estimate_frame_from_hand_points)
are re-implemented below line for line from the upstream example.

Per frame it records the wall time of retarget() alone, the returned qpos (after
mimic expansion and the config's low-pass filter), the optimizer's own q before
the filter (SeqRetargeting.last_qpos, expanded via the mimic adaptor), the
number of objective evaluations, and task-space errors
   err = mean_i || (p_task_i(q) - p_origin_i(q)) - scaling * human_vec_i ||  [mm]
for both q's.  For DexPilot it also records the error against the optimizer's
actual reference (after the thumb-pair projection).
"""
import argparse
import contextlib
import io
import json
import platform
import subprocess
import time
from pathlib import Path

import numpy as np

OPERATOR2MANO_RIGHT = np.array([[0, 0, -1], [-1, 0, 0], [0, 1, 0]])
OPERATOR2MANO_LEFT = np.array([[0, 0, -1], [1, 0, 0], [0, -1, 0]])


def estimate_frame_from_hand_points(keypoint_3d_array: np.ndarray) -> np.ndarray:
    """Same as dex-retargeting example SingleHandDetector.estimate_frame_from_hand_points."""
    assert keypoint_3d_array.shape == (21, 3)
    points = keypoint_3d_array[[0, 5, 9], :]
    x_vector = points[0] - points[2]
    points = points - np.mean(points, axis=0, keepdims=True)
    u, s, v = np.linalg.svd(points)
    normal = v[2, :]
    x = x_vector - np.sum(x_vector * normal) * normal
    x = x / np.linalg.norm(x)
    z = np.cross(x, normal)
    if np.sum(z * (points[1] - points[2])) < 0:
        normal *= -1
        z *= -1
    return np.stack([x, normal, z], axis=1)


def to_mano(points_world: np.ndarray, side: str):
    kp = points_world - points_world[0:1, :]
    rot = estimate_frame_from_hand_points(kp)
    op = OPERATOR2MANO_RIGHT if side == "right" else OPERATOR2MANO_LEFT
    return kp @ rot @ op, rot


def pct(a, q):
    return float(np.percentile(np.asarray(a, dtype=float), q))


def stats(a):
    a = np.asarray(a, dtype=float)
    return {"median": float(np.median(a)), "mean": float(a.mean()), "p95": pct(a, 95),
            "min": float(a.min()), "max": float(a.max())}


class TaskError:
    def __init__(self, retargeting):
        opt = retargeting.optimizer
        self.robot = opt.robot
        self.scaling = float(opt.scaling)
        self.origin = [self.robot.get_link_index(n) for n in opt.origin_link_names]
        self.task = [self.robot.get_link_index(n) for n in opt.task_link_names]

    def robot_vecs(self, robot_qpos):
        self.robot.compute_forward_kinematics(np.asarray(robot_qpos, dtype=np.float64))
        po = np.array([self.robot.get_link_pose(i)[:3, 3] for i in self.origin])
        pt = np.array([self.robot.get_link_pose(i)[:3, 3] for i in self.task])
        return pt - po

    def errors_mm(self, robot_qpos, target_vecs):
        d = np.linalg.norm(self.robot_vecs(robot_qpos) - target_vecs, axis=1) * 1000.0
        return d


def dexpilot_reference(opt, target_vector):
    """The reference vectors DexPilotOptimizer.get_objective_function built for this
    frame (reads opt.projected, which get_objective_function updated)."""
    len_proj = len(opt.projected)
    dist = np.linalg.norm(target_vector[:len_proj], axis=1)
    normal_vec = target_vector * opt.scaling
    dir_vec = target_vector[:len_proj] / (dist[:, None] + 1e-6)
    projected_vec = dir_vec * opt.projected_dist[:, None]
    ref = np.where(opt.projected[:, None], projected_vec, normal_vec[:len_proj])
    return np.concatenate([ref, normal_vec[len_proj:]], axis=0)


def run(cfg_path, urdf_dir, frames, side, no_filter, keep_records=True):
    from dex_retargeting.retargeting_config import RetargetingConfig

    RetargetingConfig.set_default_urdf_dir(str(urdf_dir))
    override = {"low_pass_alpha": -1.0} if no_filter else None
    config = RetargetingConfig.load_from_file(cfg_path, override=override)
    retargeting = config.build()
    opt = retargeting.optimizer
    rtype = opt.retargeting_type
    indices = opt.target_link_human_indices
    origin_idx, task_idx = indices[0, :], indices[1, :]
    te = TaskError(retargeting)
    adaptor = opt.adaptor

    def expand(target_q):
        q = np.zeros(opt.robot.dof)
        q[opt.idx_pin2target] = target_q
        if adaptor is not None:
            q = adaptor.forward_qpos(q)
        return q

    records, solve_us, err_raw, err_out, err_ref, nevals, failures = [], [], [], [], [], [], 0
    for fr in frames:
        pts = np.asarray(fr["points"], dtype=np.float64)
        joint_pos, rot = to_mano(pts, side)
        ref_value = joint_pos[task_idx, :] - joint_pos[origin_idx, :]
        buf = io.StringIO()
        with contextlib.redirect_stdout(buf):  # optimizer prints nlopt RuntimeErrors
            tic = time.perf_counter()
            qpos = retargeting.retarget(ref_value)
            toc = time.perf_counter()
        if buf.getvalue():
            failures += 1
        us = (toc - tic) * 1e6
        q_raw = expand(retargeting.last_qpos)
        target = ref_value.astype(np.float32).astype(np.float64) * te.scaling
        e_raw = te.errors_mm(q_raw, target)
        e_out = te.errors_mm(qpos, target)
        ne = int(opt.opt.get_numevals())
        solve_us.append(us)
        err_raw.append(float(e_raw.mean()))
        err_out.append(float(e_out.mean()))
        nevals.append(ne)
        rec = {"t": fr["t"], "solve_us": round(us, 1), "numevals": ne,
               "err_mm": round(float(e_raw.mean()), 4), "err_filtered_mm": round(float(e_out.mean()), 4),
               "err_vec_mm": [round(float(x), 3) for x in e_raw],
               "qpos": [round(float(x), 6) for x in qpos],
               "qpos_raw": [round(float(x), 6) for x in q_raw],
               "human_vec_scaled": np.round(target, 6).tolist(),
               "joint_pos_mano": np.round(joint_pos, 6).tolist(),
               "R_wrist": np.round(rot, 6).tolist()}
        if rtype == "DEXPILOT":
            ref = dexpilot_reference(opt, ref_value.astype(np.float32).astype(np.float64))
            e_ref = te.errors_mm(q_raw, ref)
            err_ref.append(float(e_ref.mean()))
            rec["err_vs_reference_mm"] = round(float(e_ref.mean()), 4)
            rec["projected"] = [bool(x) for x in opt.projected]
        if keep_records:
            records.append(rec)
    meta = {
        "config": str(cfg_path), "type": rtype, "urdf": config.urdf_path,
        "low_pass_alpha": None if no_filter else config.low_pass_alpha,
        "scaling": te.scaling, "joint_names": list(retargeting.joint_names),
        "optimized_joint_names": list(opt.target_joint_names),
        "origin_link_names": list(opt.origin_link_names), "task_link_names": list(opt.task_link_names),
        "human_indices": indices.tolist(), "has_mimic_adaptor": adaptor is not None,
    }
    summary = {
        "frames": len(frames), "solve_us": stats(solve_us), "numevals": stats(nevals),
        "task_err_mm_raw": stats(err_raw), "task_err_mm_filtered_output": stats(err_out),
        "nlopt_failures": failures, "solve_us_excluding_first_frame": stats(solve_us[1:]),
    }
    if err_ref:
        summary["task_err_mm_vs_dexpilot_reference"] = stats(err_ref)
    return meta, summary, records, np.array([r["qpos_raw"] for r in records]) if records else None


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("landmarks", help="teleopd mediapipe_world JSON Lines")
    ap.add_argument("reference_dir", help="dir with robots/hands and robots/configs (shared/reference)")
    ap.add_argument("output_dir")
    ap.add_argument("--configs", nargs="+",
                    default=["shadow_hand_right", "inspire_hand_right",
                             "shadow_hand_right_dexpilot", "inspire_hand_right_dexpilot"],
                    help="config names under robots/configs/teleop/")
    ap.add_argument("--torch-threads", type=int, default=1, help="torch.set_num_threads (0 = leave default)")
    ap.add_argument("--compare-threads", action="store_true",
                    help="also time every config with the other thread setting (timing only)")
    ap.add_argument("--max-frames", type=int, default=0,
                    help="only the first N frames (0 = all); for a quicker same-run comparison")
    ap.add_argument("--nofilter-only", action="store_true",
                    help="run only the _nofilter variant (raw optimizer output; what compare.sh times)")
    args = ap.parse_args()

    import torch
    import dex_retargeting
    from importlib.metadata import version

    ref = Path(args.reference_dir)
    urdf_dir = ref / "robots" / "hands"
    out = Path(args.output_dir)
    out.mkdir(parents=True, exist_ok=True)
    frames = [json.loads(l) for l in open(args.landmarks) if l.strip()]
    if args.max_frames > 0:
        frames = frames[:args.max_frames]
    sides = {f["side"] for f in frames}
    assert len(sides) == 1, sides
    side = sides.pop()

    default_threads = torch.get_num_threads()
    if args.torch_threads > 0:
        torch.set_num_threads(args.torch_threads)
    threads = torch.get_num_threads()

    summary = {
        "dex_retargeting_version": version("dex-retargeting"),
        "versions": {p: version(p) for p in ["torch", "nlopt", "pin", "numpy"]},
        "python": platform.python_version(),
        "machine_lscpu_head": subprocess.run("lscpu | head", shell=True, capture_output=True, text=True).stdout,
        "landmarks": str(args.landmarks), "side": side,
        "torch_threads": threads, "torch_default_threads": default_threads,
        "runs": {},
    }
    for name in args.configs:
        cfg = ref / "robots" / "configs" / "teleop" / f"{name}.yml"
        hand = name.split("_hand")[0] + "_hand"  # shadow_hand / inspire_hand
        mode = "dexpilot" if name.endswith("dexpilot") else "vector"
        q_by_filter = {}
        for no_filter in ((True,) if args.nofilter_only else (False, True)):
            key = f"{hand}_{mode}" + ("_nofilter" if no_filter else "")
            meta, s, records, qraw = run(cfg, urdf_dir, frames, side, no_filter)
            q_by_filter[no_filter] = qraw
            with open(out / f"{key}.jsonl", "w") as f:
                for r in records:
                    f.write(json.dumps(r, separators=(",", ":")) + "\n")
            with open(out / f"{key}.meta.json", "w") as f:
                json.dump(meta, f, indent=1)
            summary["runs"][key] = {**{k: meta[k] for k in ("config", "type", "low_pass_alpha", "scaling")},
                                    "dof": len(meta["joint_names"]), "optimized_dof": len(meta["optimized_joint_names"]),
                                    **s}
            print(key, json.dumps({k: s[k] for k in ("frames", "solve_us", "task_err_mm_raw",
                                                     "task_err_mm_filtered_output")}), flush=True)
        if not args.nofilter_only:
            summary["runs"][f"{hand}_{mode}"]["raw_q_identical_to_nofilter_run_max_abs_diff"] = float(
                np.abs(q_by_filter[False] - q_by_filter[True]).max())
        if args.compare_threads and not args.nofilter_only:
            other = default_threads if threads == 1 else 1
            torch.set_num_threads(other)
            _, s2, _, _ = run(cfg, urdf_dir, frames, side, False, keep_records=False)
            torch.set_num_threads(threads)
            summary["runs"][f"{hand}_{mode}"][f"solve_us_with_{other}_torch_threads"] = s2["solve_us"]
    with open(out / "summary.json", "w") as f:
        json.dump(summary, f, indent=1)


if __name__ == "__main__":
    main()
