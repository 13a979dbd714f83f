import json

import numpy as np
import pytest

from transdexnet.evaluate import EvaluationError, evaluate, read_baseline
from transdexnet.metrics import THRESHOLDS, evaluate_predictions
from transdexnet.spec import load_joint_table

NAMES = load_joint_table().names


def test_metrics_on_constructed_predictions():
    truth = np.zeros((4, 22))
    pred = np.zeros((4, 22))
    pred[0] += 0.05  # every joint 0.05 off: mean 0.05, max 0.05
    pred[1, NAMES.index("THJ5")] = 0.44  # one joint 0.44 off: mean 0.02, max 0.44
    pred[2] -= 0.2  # mean 0.2, max 0.2
    # frame 3 exact
    r = evaluate_predictions(pred, truth, NAMES, thresholds=np.array([0.0, 0.03, 0.1, 0.3, 0.5]))
    assert r["frames"] == 4
    assert r["average_joint_error_rad"] == pytest.approx((0.05 * 22 + 0.44 + 0.2 * 22) / 88)
    # below the threshold, strictly: frame 3 (0) is not below 0.
    assert r["max_error_frame_accuracy"] == pytest.approx([0.0, 0.25, 0.5, 0.75, 1.0])
    assert r["mean_error_frame_accuracy"] == pytest.approx([0.0, 0.5, 0.75, 1.0, 1.0])
    assert r["per_joint_error_rad"]["THJ5"] == pytest.approx((0.05 + 0.44 + 0.2) / 4)
    assert r["per_joint_error_rad"]["FFJ4"] == pytest.approx((0.05 + 0.2) / 4)
    assert set(r["highlighted_joint_error_rad"]) == {"THJ5", "FFJ3", "LFJ3"}


def test_metrics_refuse_bad_predictions():
    with pytest.raises(ValueError, match="must both be"):
        evaluate_predictions(np.zeros((2, 21)), np.zeros((2, 22)), NAMES)
    bad = np.zeros((2, 22))
    bad[1, 3] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        evaluate_predictions(bad, np.zeros((2, 22)), NAMES)


def test_threshold_sweep():
    assert THRESHOLDS[0] == 0 and THRESHOLDS[-1] == pytest.approx(0.5) and len(THRESHOLDS) == 51


def test_evaluate_model_and_handik_baseline(exported, synthetic_data, tmp_path):
    from transdexnet.data import ShardDataset

    path, _ = exported
    ds = ShardDataset(synthetic_data, "test")
    base = tmp_path / "handik.jsonl"
    with open(base, "w") as f:
        for i in range(len(ds) - 1):  # the last frame: no hand found
            it = ds[i]
            q = it["joints"].numpy().astype(np.float64) + 0.1
            joints = dict(zip(NAMES, q.tolist())) if i % 2 else q.tolist()  # both forms
            f.write(json.dumps({"frame": it["frame"], "source": it["source"], "joints": joints}) + "\n")
    report = evaluate([path], synthetic_data, "test", base, tmp_path / "eval")
    hand = report["results"]["HandIK"]
    assert hand["missing_frames"] == 1 and hand["frames"] == len(ds) - 1
    assert hand["average_joint_error_rad"] == pytest.approx(0.1, abs=1e-6)
    assert hand["max_error_frame_accuracy"][10] == 0.0 and hand["max_error_frame_accuracy"][11] == 1.0
    model = report["results"]["tiny"]
    assert model["frames"] == len(ds) and 0 < model["average_joint_error_rad"] < 1.0
    for png in ("average_error.png", "max_error_accuracy.png", "mean_error_accuracy.png", "per_joint_error.png"):
        assert (tmp_path / "eval" / png).stat().st_size > 1000
    assert json.loads((tmp_path / "eval" / "report.json").read_text())["frames"] == len(ds)


def test_bad_baseline_lines_are_named(tmp_path):
    p = tmp_path / "b.jsonl"
    p.write_text('{"frame": 1, "source": "a", "joints": [0.1]}\n')
    with pytest.raises(EvaluationError, match=r"b.jsonl:1: joints must be 22"):
        read_baseline(p, NAMES)
    p.write_text('\n{"frame": 1}\n')
    with pytest.raises(EvaluationError, match=r"b.jsonl:2: expected"):
        read_baseline(p, NAMES)
