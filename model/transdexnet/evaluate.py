"""Evaluation: python -m transdexnet.evaluate --model model.onnx [--model B.onnx ...] --data DIR
[--split test] [--baseline handik.jsonl] [--out REPORT_DIR]

Runs each ONNX model (ONNX Runtime, CPU) on a split, and optionally scores a baseline's predictions
(HandIK: landmarks -> position-mode retarget) given as JSON Lines {"frame", "source", "joints"} with
joints a list of 22 radians in the model order (or an object name -> radians). Writes report.json and
Fig. 4-style PNGs: average joint error, max- and mean-error frame accuracy over thresholds, per-joint error.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from .data import ShardDataset
from .export import INPUT, OUTPUT, ort_session
from .metrics import HIGHLIGHT, evaluate_predictions
from .spec import load_joint_table


class EvaluationError(ValueError):
    pass


def model_metadata(sess) -> dict:
    return dict(sess.get_modelmeta().custom_metadata_map)


def predict_onnx(path: Path, ds: ShardDataset, batch: int = 16, threads: int = 1) -> tuple[np.ndarray, dict]:
    sess = ort_session(path, threads)
    meta = model_metadata(sess)
    names = meta.get("transdexnet.joint_names")
    if names is not None and tuple(names.split(",")) != ds.joints.names:
        raise EvaluationError(f"{path}: outputs joints {names}, the dataset has {','.join(ds.joints.names)}")
    domain = meta.get("transdexnet.input_domain", "human")
    if domain == "robot" and not ds.load_robot:
        ds = ShardDataset(ds.root, ds.split, ds.joints, load_robot=True)
    preds = []
    for start in range(0, len(ds), batch):
        items = [ds[i] for i in range(start, min(start + batch, len(ds)))]
        # OnlyRobot is scored on robot view 0, as the paper's reference (it cannot see human images).
        imgs = np.stack([(it["human"] if domain == "human" else it["robot"][0]).numpy() for it in items])
        x = imgs.transpose(0, 3, 1, 2).astype(np.float32) / 255.0
        preds.append(sess.run([OUTPUT], {INPUT: x})[0])
    return np.concatenate(preds), meta


def read_baseline(path: Path, names: tuple[str, ...]) -> dict[tuple[str, int], np.ndarray]:
    out = {}
    with open(path) as f:
        for lineno, line in enumerate(f, 1):
            if not line.strip():
                continue
            try:
                rec = json.loads(line)
                key = (str(rec["source"]), int(rec["frame"]))
                j = rec["joints"]
            except (json.JSONDecodeError, KeyError, TypeError, ValueError) as e:
                raise EvaluationError(f"{path}:{lineno}: expected {{\"frame\", \"source\", \"joints\"}}: {e}") from e
            if isinstance(j, dict):
                missing = [n for n in names if n not in j]
                if missing:
                    raise EvaluationError(f"{path}:{lineno}: joints lack {missing}")
                j = [j[n] for n in names]
            q = np.asarray(j, np.float64)
            if q.shape != (len(names),) or not np.isfinite(q).all():
                raise EvaluationError(f"{path}:{lineno}: joints must be {len(names)} finite numbers, got {j!r}")
            out[key] = q
    return out


def plot_report(report: dict, out: Path) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    entries = report["results"]
    names = list(entries)
    written = []
    fig, ax = plt.subplots(figsize=(max(4, 1.2 * len(names) + 2), 3.5))
    ax.bar(names, [entries[n]["average_joint_error_rad"] for n in names], color="tab:blue")
    ax.set_ylabel("average joint angle error (rad)")
    ax.set_title("(a) average joint angle error")
    ax.tick_params(axis="x", labelrotation=20)
    fig.tight_layout()
    fig.savefig(out / "average_error.png", dpi=100)
    written.append("average_error.png")
    plt.close(fig)
    for key, title, fname in (("max_error_frame_accuracy", "(b) maximum error frame accuracy", "max_error_accuracy.png"),
                              ("mean_error_frame_accuracy", "(c) mean error frame accuracy", "mean_error_accuracy.png")):
        fig, ax = plt.subplots(figsize=(5, 3.5))
        for n in names:
            ax.plot(entries[n]["thresholds_rad"], entries[n][key], label=n)
        ax.set_xlabel("threshold (rad)")
        ax.set_ylabel("fraction of frames")
        ax.set_ylim(0, 1.02)
        ax.set_title(title)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(out / fname, dpi=100)
        written.append(fname)
        plt.close(fig)
    joints = list(next(iter(entries.values()))["per_joint_error_rad"])
    fig, ax = plt.subplots(figsize=(10, 3.5))
    width = 0.8 / len(names)
    for k, n in enumerate(names):
        ax.bar(np.arange(len(joints)) + k * width, [entries[n]["per_joint_error_rad"][j] for j in joints], width, label=n)
    ax.set_xticks(np.arange(len(joints)) + 0.4 - width / 2, joints, rotation=60, fontsize=7)
    for label in ax.get_xticklabels():
        if label.get_text() in HIGHLIGHT:
            label.set_fontweight("bold")
    ax.set_ylabel("mean error (rad)")
    ax.set_title("per-joint error")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "per_joint_error.png", dpi=100)
    written.append("per_joint_error.png")
    plt.close(fig)
    return written


def evaluate(models: list[Path], data: Path, split: str = "test", baseline: Path | None = None,
             out: Path | None = None, plots: bool = True) -> dict:
    joints = load_joint_table()
    ds = ShardDataset(data, split, joints, load_robot=False)
    truth = np.stack([ds[i]["joints"].numpy() for i in range(len(ds))]).astype(np.float64)
    keys = [(ds[i]["source"], ds[i]["frame"]) for i in range(len(ds))]
    report = {"data": str(data), "split": split, "frames": len(ds), "results": {}}
    for path in models:
        pred, meta = predict_onnx(path, ds)
        label = path.stem
        while label in report["results"]:  # same file name in two folders
            label += "'"
        res = evaluate_predictions(pred, truth, joints.names)
        res["model"] = str(path)
        res["config"] = json.loads(meta["transdexnet.config"]) if "transdexnet.config" in meta else None
        report["results"][label] = res
    if baseline is not None:
        base = read_baseline(baseline, joints.names)
        rows = [i for i, k in enumerate(keys) if k in base]
        if not rows:
            raise EvaluationError(f"{baseline}: no (source, frame) of the {split} split")
        res = evaluate_predictions(np.stack([base[keys[i]] for i in rows]), truth[rows], joints.names)
        # HandIK gives nothing for a frame where no hand was found: those frames are counted, not scored.
        res["missing_frames"] = len(ds) - len(rows)
        res["model"] = str(baseline)
        report["results"]["HandIK"] = res
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        if plots:
            report["plots"] = plot_report(report, out)
        (out / "report.json").write_text(json.dumps(report, indent=1) + "\n")
    return report


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m transdexnet.evaluate", description=__doc__.splitlines()[0])
    p.add_argument("--model", type=Path, action="append", default=[], help="ONNX model (repeatable)")
    p.add_argument("--data", type=Path, required=True)
    p.add_argument("--split", default="test", choices=("train", "val", "test"))
    p.add_argument("--baseline", type=Path, help="HandIK predictions, JSON Lines {frame, source, joints}")
    p.add_argument("--out", type=Path, default=Path("evaluation"), help="directory for report.json and the PNGs")
    args = p.parse_args(argv)
    if not args.model and args.baseline is None:
        p.error("give at least one --model or a --baseline")
    try:
        report = evaluate(args.model, args.data, args.split, args.baseline, args.out)
    except EvaluationError as e:
        print(f"evaluate: {e}", file=sys.stderr)
        return 1
    for name, r in report["results"].items():
        hl = " ".join(f"{j}={v:.3f}" for j, v in r["highlighted_joint_error_rad"].items())
        print(f"{name}: {r['frames']} frames, average joint error {r['average_joint_error_rad']:.4f} rad; {hl}")
    print(f"report: {args.out / 'report.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
