#!/usr/bin/env python3
"""Human-hand statistics of a landmark sequence that bear on retargeting (issue 13).

    .venv/bin/python benches/baseline/hand_stats.py SEQUENCE [SEQUENCE ...]

SEQUENCE: `video`, `hololens` or a landmark JSON Lines path (see per_joint.py). Prints, per sequence:
input rate; palm length (wrist -> middle MCP) median and 5-95 % spread; bone lengths of each finger
(median, mm) and their frame-to-frame jitter; and for each wrist-frame estimate (teleopd's plane of
wrist + 4 MCPs, dex-retargeting's plane of wrist + index/middle MCP, and for OpenXR input the plane
through the 4 metacarpal joints as well) the frame-to-frame rotation (median / p90, degrees, over
steps shorter than 0.1 s), its jitter (angle of R_t from the midpoint of its neighbours) and the median angle to teleopd's estimate. A frame estimate that rotates
more between frames than the hand does is noise the solver must follow (the wrist is free) or fight.
"""
import json
import sys

import numpy as np

sys.path.insert(0, __file__.rsplit("/", 1)[0])
from per_joint import SEQUENCES, canonical_input, points21, read_lines  # noqa: E402


def frames_of(lines, method):
    """Rotation (columns x, y, z of the canonical frame in the input frame) per line."""
    can = canonical_input(lines, method)
    out = []
    for l, c in zip(lines, can):
        p = np.asarray(points21(l), float) - np.asarray(points21(l)[0], float)
        q = np.asarray(c["points"], float)
        # p = q @ R.T  =>  R from least squares (exact up to rounding)
        r, *_ = np.linalg.lstsq(q, p, rcond=None)
        u, _, vt = np.linalg.svd(r.T)
        out.append(u @ vt)
    return out


def angle_deg(a, b):
    c = (np.trace(a.T @ b) - 1) / 2
    return float(np.degrees(np.arccos(np.clip(c, -1, 1))))


def main():
    for name in sys.argv[1:] or ["video", "hololens"]:
        lines = read_lines(SEQUENCES.get(name, name))
        t = np.array([l["t"] for l in lines])
        dt = np.diff(t)
        steps = dt < 0.1
        p = np.array([points21(l) for l in lines], float)
        palm = np.linalg.norm(p[:, 9] - p[:, 0], axis=1)
        res = dict(sequence=name, frames=len(lines), rate_hz=round(1 / float(np.median(dt)), 1),
                   palm_mm=dict(median=round(float(np.median(palm)) * 1000, 1),
                                p5=round(float(np.percentile(palm, 5)) * 1000, 1),
                                p95=round(float(np.percentile(palm, 95)) * 1000, 1),
                                step_jitter_mm=round(float(np.median(np.abs(np.diff(palm))[steps])) * 1000, 2)))
        bones = {}
        for f, chain in enumerate([[0, 1, 2, 3, 4], [0, 5, 6, 7, 8], [0, 9, 10, 11, 12],
                                   [0, 13, 14, 15, 16], [0, 17, 18, 19, 20]]):
            seg = np.linalg.norm(p[:, chain[1:]] - p[:, chain[:-1]], axis=2)
            bones[["thumb", "index", "middle", "ring", "little"][f]] = dict(
                segments_mm=(np.median(seg, axis=0) * 1000).round(1).tolist(),
                step_jitter_mm=round(float(np.median(np.abs(np.diff(seg, axis=0))[steps])) * 1000, 2))
        res["bones"] = bones
        methods = ["palm5", "dex3"] + (["metacarpal"] if lines[0]["format"] == "openxr26" else [])
        rots = {m: frames_of(lines, m) for m in methods}
        res["wrist_frame"] = {}
        for m in methods:
            step = np.array([angle_deg(a, b) for a, b in zip(rots[m], rots[m][1:])])[steps]
            # Jitter: angle between R_t and the midpoint of R_(t-1), R_(t+1) (both steps < 0.1 s): smooth
            # motion cancels to second order, frame-estimate noise does not.
            jit = []
            for k in range(1, len(rots[m]) - 1):
                if steps[k - 1] and steps[k]:
                    a, b = rots[m][k - 1], rots[m][k + 1]
                    u, _, vt = np.linalg.svd(a + b)
                    jit.append(angle_deg(u @ vt, rots[m][k]))
            res["wrist_frame"][m] = dict(
                step_deg_median=round(float(np.median(step)), 2), step_deg_p90=round(float(np.percentile(step, 90)), 2),
                jitter_deg_median=round(float(np.median(jit)), 2), jitter_deg_p90=round(float(np.percentile(jit, 90)), 2),
                to_palm5_deg_median=round(float(np.median([angle_deg(a, b) for a, b in zip(rots[m], rots["palm5"])])), 2))
        print(json.dumps(res))


if __name__ == "__main__":
    main()
