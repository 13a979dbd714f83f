"""The shipped model's evaluation report (run by scripts/train-shipped-model.sh):

    .venv-model/bin/python model/shipped/report.py --model model/shipped/transdexnet-tiny.onnx \
        --data DATASET --video data/video/human_hand.mp4 --work WORK --out model/shipped/eval

Scores the model on the dataset's test split with `transdexnet.evaluate`, next to HandIK (landmarks →
`teleopd retarget --mode position`) in the forms that can be computed on a dataset built from our own
video, and a constant predictor. On such a dataset the labels ARE HandIK's output (the full landmark
model's keypoints, retargeted, `joints_raw`), so no HandIK row here is an independent baseline; each
row says what it measures (`notes` in report.json, docs/MODEL_CARD.md).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from transdexnet.data import ShardDataset, read_meta
from transdexnet.dataset import human
from transdexnet.dataset.build import clip_source
from transdexnet.evaluate import evaluate, plot_report, predict_onnx
from transdexnet.metrics import evaluate_predictions
from transdexnet.spec import load_joint_table

ROOT = Path(__file__).resolve().parents[2]

NOTES = {
    "TransDexNet-tiny": "the shipped model (ONNX Runtime, CPU): human crop -> 22 joints",
    "HandIK raw (circular)": "full landmark model -> position-mode retarget, joints_raw, retargeted per "
    "test clip: this IS how the labels were made, so its error is ~0 by construction (only the "
    "solver's warm start at each clip's first frames differs from the whole-video run); not a baseline",
    "HandIK filtered": "the same keypoints and solver, but the daemon's filtered command (joints: "
    "low-pass + rate limit) against the raw labels: measures the filter's lag, not HandIK's accuracy",
    "HandIK lite": "the lite landmark model's keypoints -> the same retarget, joints_raw: how far the "
    "labels move when the keypoint detector changes (a scale of the labels' own noise), not an error "
    "against ground truth",
    "train mean": "a constant: the mean training label for every frame (what a model that ignores the "
    "image can reach)",
}


def landmarks(teleopd: Path, video: Path, work: Path, model: str) -> list[tuple[int, float, dict]]:
    """(frame, t, landmark line) of each frame's right hand, as the dataset builder keeps them."""
    work.mkdir(parents=True, exist_ok=True)
    lm, hands = work / f"lm-{model}.jsonl", work / f"hands-{model}.jsonl"
    cmd = [str(teleopd), "landmarks", "--input", str(video), "--output", str(lm), "--hands", str(hands),
           "--model", model, "--models", str(ROOT / "models" / "mediapipe")]
    r = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    if r.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed: {r.stderr[-2000:]}")
    lm_lines = [json.loads(x) for x in lm.read_text().splitlines() if x.strip()]
    hand_lines = [json.loads(x) for x in hands.read_text().splitlines() if x.strip()]
    if len(lm_lines) != len(hand_lines):
        raise SystemExit(f"{lm}: {len(lm_lines)} lines, {hands}: {len(hand_lines)}")
    out, seen = [], set()
    for line, h in zip(lm_lines, hand_lines):
        if h["side"] != "right" or h["frame"] in seen:
            continue
        seen.add(h["frame"])
        out.append((int(h["frame"]), float(h["t"]), line))
    return out


def handik(teleopd: Path, hands, sources: set[str], base: str, clip_seconds: float | None, work: Path,
           tag: str, names: tuple[str, ...]) -> dict[str, dict[tuple[str, int], list[float]]]:
    """Position-mode retarget of each wanted source's right hands alone (the baseline sees only its
    clip, as the model does): {"raw": {(source, frame): joints}, "filtered": {...}}."""
    by_source: dict[str, list] = {}
    for frame, t, line in hands:
        src = clip_source(base, t, clip_seconds)
        if src in sources:
            by_source.setdefault(src, []).append((frame, line))
    out = {"raw": {}, "filtered": {}}
    for src, rows in sorted(by_source.items()):
        stem = f"{tag}-{src.replace('@', '_').replace('.', '_')}"
        lm = work / f"{stem}.lm.jsonl"
        lm.write_text("".join(json.dumps(line) + "\n" for _, line in rows))
        joints = human.retarget(teleopd, lm, work / f"{stem}.joints.jsonl")
        if len(joints) != len(rows):
            raise SystemExit(f"{lm}: retarget wrote {len(joints)} lines for {len(rows)}")
        for (frame, _), j in zip(rows, joints):
            out["raw"][(src, frame)] = [float(j["joints_raw"][n]) for n in names]
            out["filtered"][(src, frame)] = [float(j["joints"][n]) for n in names]
    return out


def write_baseline(path: Path, preds: dict[tuple[str, int], list[float]]) -> Path:
    path.write_text("".join(json.dumps({"source": s, "frame": f, "joints": q}) + "\n"
                            for (s, f), q in sorted(preds.items())))
    return path


def split_truth(data: Path, split: str, joints):
    ds = ShardDataset(data, split, joints, load_robot=False)
    truth = np.stack([ds[i]["joints"].numpy() for i in range(len(ds))]).astype(np.float64)
    keys = [(ds[i]["source"], int(ds[i]["frame"])) for i in range(len(ds))]
    return ds, truth, keys


def scored(preds: dict, truth: np.ndarray, keys: list, names) -> dict:
    rows = [i for i, k in enumerate(keys) if k in preds]
    res = evaluate_predictions(np.stack([preds[keys[i]] for i in rows]), truth[rows], names)
    res["missing_frames"] = len(keys) - len(rows)
    return res


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--model", type=Path, required=True)
    p.add_argument("--data", type=Path, required=True)
    p.add_argument("--video", type=Path, required=True)
    p.add_argument("--work", type=Path, required=True, help="scratch folder (landmarks, baselines)")
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--teleopd", help="teleopd binary (default: target/release, target/debug)")
    a = p.parse_args(argv)

    joints = load_joint_table()
    names = joints.names
    meta = read_meta(a.data)
    if len(meta["inputs"]) != 1:
        raise SystemExit("report.py expects a dataset built from the one video")
    base, clip_seconds = meta["inputs"][0]["source"], meta["clip_seconds"]
    test_sources = set(meta["splits"]["test"])
    teleopd = human.find_teleopd(a.teleopd)
    work = a.work
    work.mkdir(parents=True, exist_ok=True)

    full = landmarks(teleopd, a.video, work, "full")
    lite = landmarks(teleopd, a.video, work, "lite")
    hk_full = handik(teleopd, full, test_sources, base, clip_seconds, work, "full", names)
    hk_lite = handik(teleopd, lite, test_sources, base, clip_seconds, work, "lite", names)
    baseline = write_baseline(work / "handik_raw.jsonl", hk_full["raw"])
    # The circularity, checked: the whole video's keypoints retargeted in one run give the labels.
    whole = handik(teleopd, full, {base}, base, None, work, "whole", names)["raw"]

    # The model and the circular HandIK row through transdexnet.evaluate itself.
    report = evaluate([a.model], a.data, "test", baseline, out=None, plots=False)
    ds, truth, keys = split_truth(a.data, "test", joints)
    # The model's row is named after its configuration (TransDexNet-tiny for the shipped model).
    entry = report["results"].pop(a.model.stem)
    config_name = (entry.get("config") or {}).get("name", "tiny")
    label = f"TransDexNet-{config_name}"
    NOTES.setdefault(label, f"the {config_name} configuration trained by this recipe (ONNX Runtime, CPU): "
                     "human crop -> 22 joints")
    results = {label: entry}
    results["HandIK raw (circular)"] = report["results"].pop("HandIK")
    results["HandIK filtered"] = scored(hk_full["filtered"], truth, keys, names)
    results["HandIK lite"] = scored(hk_lite["raw"], truth, keys, names)
    _, train_truth, _ = split_truth(a.data, "train", joints)
    mean = train_truth.mean(axis=0)
    results["train mean"] = evaluate_predictions(np.tile(mean, (len(truth), 1)), truth, names)
    frame_label = {}
    for split in ("train", "val", "test"):
        sds, st, sk = split_truth(a.data, split, joints)
        frame_label.update({f: st[i] for i, (_, f) in enumerate(sk)})
    reproduced = max(float(np.abs(np.asarray(q) - frame_label[f]).max()) for (_, f), q in whole.items()
                     if f in frame_label)
    # Per-clip HandIK starts cold at each clip's first frame; the smoothness term carries that start
    # for a while. Its error in each clip's first second against the rest shows it.
    fps = 30
    first = {s: min(f for (s2, f) in keys if s2 == s) for s in test_sources}
    e = np.abs(np.stack([hk_full["raw"][k] for k in keys]) - truth).mean(axis=1)
    early = np.array([f - first[s] < fps for s, f in keys])
    transient = {"first_second_mean_rad": float(e[early].mean()), "rest_mean_rad": float(e[~early].mean())}
    results[label]["model"] = a.model.name
    for k in ("HandIK raw (circular)",):
        results[k]["model"] = "landmarks (full) -> teleopd retarget --mode position, per test clip"
    for k, r in results.items():
        r["what_it_measures"] = NOTES[k]

    # The same model on the splits it trained / validated on: how far it only memorised.
    other = {}
    for split in ("train", "val"):
        sds, st, _ = split_truth(a.data, split, joints)
        if len(sds):
            pred, _ = predict_onnx(a.model, sds)
            other[split] = {"frames": len(sds), "average_joint_error_rad": float(np.abs(pred - st).mean())}

    report = {
        "data": "data/video/human_hand.mp4 through transdexnet.dataset.build "
        f"(seed {meta['seed']}, --clip-seconds {clip_seconds}); labels: {meta['labels']}",
        "split": "test",
        "test_sources": sorted(test_sources),
        "frames": len(truth),
        "counts": meta["counts"],
        "model_on_other_splits": other,
        "circularity": "The labels are teleopd's own HandIK (position-mode retarget of the full landmark "
        "model's keypoints). On this dataset HandIK cannot be compared with the model fairly: its 'error' "
        "is ~0 by construction. A fair comparison needs labels that do not come from HandIK's input, e.g. "
        "FreiHAND: labels from its annotated 3-D keypoints, HandIK from MediaPipe-detected ones "
        "(docs/MODEL_CARD.md).",
        "labels_vs_whole_video_handik_max_abs_rad": reproduced,
        "handik_per_clip_warm_start": transient,
        "results": results,
    }
    a.out.mkdir(parents=True, exist_ok=True)
    report["plots"] = plot_report(report, a.out)
    (a.out / "report.json").write_text(json.dumps(report, indent=1) + "\n")
    for name, r in results.items():
        hl = " ".join(f"{j}={v:.3f}" for j, v in r["highlighted_joint_error_rad"].items())
        miss = f", {r['missing_frames']} missing" if r.get("missing_frames") else ""
        print(f"{name}: {r['frames']} frames{miss}, average {r['average_joint_error_rad']:.4f} rad; {hl}")
    print(f"model on train/val: {json.dumps(other)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
