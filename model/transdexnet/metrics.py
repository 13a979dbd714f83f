"""The paper's evaluation metrics (section V-A), pure numpy.

For predictions P and ground truth G, both [frames, 22] radians, e = |P - G|:
- average joint angle error: mean of e over frames and joints (rad);
- maximum-error frame accuracy at t: fraction of frames whose largest joint error is below t (max_j e < t);
- mean-error frame accuracy at t: fraction of frames whose mean joint error is below t (mean_j e < t);
- per-joint error: mean of e over frames, for each joint.
"""

from __future__ import annotations

import numpy as np

# Threshold sweep, 0 .. 0.5 rad in 0.01 rad steps: 0.5 rad (29 deg) is past HandIK's error in the paper's
# Fig. 4 (0.076 + 0.09 rad average), so every curve reaches its plateau inside the sweep.
THRESHOLDS = np.round(np.arange(0.0, 0.5001, 0.01), 4)
# The joints the paper singles out (highest errors): thumb base rotation, index and little MCP flexion.
HIGHLIGHT = ("THJ5", "FFJ3", "LFJ3")


def abs_errors(pred: np.ndarray, truth: np.ndarray) -> np.ndarray:
    pred, truth = np.asarray(pred, np.float64), np.asarray(truth, np.float64)
    if pred.shape != truth.shape or pred.ndim != 2:
        raise ValueError(f"predictions {pred.shape} and truth {truth.shape} must both be [frames, joints]")
    if not np.isfinite(pred).all():
        raise ValueError("predictions contain non-finite values")
    return np.abs(pred - truth)


def frame_accuracy(per_frame: np.ndarray, thresholds: np.ndarray) -> np.ndarray:
    return (per_frame[None, :] < np.asarray(thresholds)[:, None]).mean(axis=1)


def evaluate_predictions(pred, truth, joint_names, thresholds=THRESHOLDS) -> dict:
    e = abs_errors(pred, truth)
    per_joint = e.mean(axis=0)
    return {
        "frames": int(e.shape[0]),
        "average_joint_error_rad": float(e.mean()),
        "thresholds_rad": [float(t) for t in thresholds],
        "max_error_frame_accuracy": frame_accuracy(e.max(axis=1), thresholds).tolist(),
        "mean_error_frame_accuracy": frame_accuracy(e.mean(axis=1), thresholds).tolist(),
        "per_joint_error_rad": {n: float(v) for n, v in zip(joint_names, per_joint)},
        "highlighted_joint_error_rad": {n: float(per_joint[list(joint_names).index(n)]) for n in HIGHLIGHT},
    }
