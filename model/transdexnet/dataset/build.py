"""Build a TransDexData-style dataset: ``python -m transdexnet.dataset.build --input VIDEO_OR_DIR
[--input ...] --out DIR [--max-frames N] [--seed S] [--teleopd PATH]``. docs/DATASET.md has the
format; every shard is byte-identical for the same inputs, seed and machine."""

from __future__ import annotations

import argparse
import hashlib
import io
import json
import sys
import tempfile
import time
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import BUILDER_VERSION, freihand, human, kinematics, render

SPLITS = ("train", "val", "test")


class BuildError(RuntimeError):
    pass


@dataclass(frozen=True)
class Sample:
    input_index: int
    source: str
    frame: int
    joints: dict[str, float]
    residual_mm: float
    crop_px: tuple | None  # the rotated crop of a video / folder frame; None: the image is the crop
    image: Path | None = None  # FreiHAND: the image file


def stable_u32(text: str) -> int:
    return int.from_bytes(hashlib.sha256(text.encode()).digest()[:4], "little")


def source_ids(inputs: list[Path]) -> list[str]:
    """The input's file name, made unique by a #n suffix (the dataset does not keep local paths)."""
    ids, seen = [], {}
    for p in inputs:
        name = p.name or str(p)
        n = seen.get(name, 0)
        seen[name] = n + 1
        ids.append(name if n == 0 else f"{name}#{n}")
    return ids


def clip_source(base: str, t: float, clip_seconds: float | None) -> str:
    if not clip_seconds:
        return base
    return f"{base}@{int(t // clip_seconds):04d}"


def assign_splits(sources: list[str], seed: int, val: float, test: float) -> dict[str, list[str]]:
    """Whole sources to splits, never frames of one source to two: sources are shuffled by the seed;
    one source is train only, two are train + test, from three on val and test get at least one."""
    order = sorted(set(sources))
    rng = np.random.default_rng(seed)
    order = [order[i] for i in rng.permutation(len(order))]
    n = len(order)
    if n == 1:
        n_val = n_test = 0
    elif n == 2:
        n_val, n_test = 0, 1
    else:
        n_test = max(1, round(n * test))
        n_val = max(1, round(n * val))
        if n_val + n_test >= n:
            n_val, n_test = 1, 1
    return {
        "test": sorted(order[:n_test]),
        "val": sorted(order[n_test : n_test + n_val]),
        "train": sorted(order[n_test + n_val :]),
    }


def write_npz(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """np.savez_compressed's layout with a fixed zip timestamp, so the same data gives the same bytes."""
    tmp = path.with_suffix(".tmp")
    with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_DEFLATED) as z:
        for name, arr in arrays.items():
            info = zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            buf = io.BytesIO()
            np.lib.format.write_array(buf, np.ascontiguousarray(arr), allow_pickle=False)
            z.writestr(info, buf.getvalue())
    tmp.replace(path)


class ShardWriter:
    def __init__(self, folder: Path, shard_size: int):
        self.folder, self.shard_size = folder, shard_size
        folder.mkdir(parents=True, exist_ok=True)
        self.rows: list[dict] = []
        self.count = 0
        self.shards = 0

    def add(self, row: dict) -> None:
        self.rows.append(row)
        if len(self.rows) >= self.shard_size:
            self.flush()

    def flush(self) -> None:
        if not self.rows:
            return
        r = self.rows
        write_npz(
            self.folder / f"shard-{self.shards:05d}.npz",
            {
                "human": np.stack([x["human"] for x in r]).astype(np.uint8),
                "robot": np.stack([x["robot"] for x in r]).astype(np.uint8),
                "joints": np.stack([x["joints"] for x in r]).astype(np.float32),
                "source": np.array([x["source"] for x in r], dtype=str),
                "frame": np.array([x["frame"] for x in r], dtype=np.int64),
                "residual_mm": np.array([x["residual_mm"] for x in r], dtype=np.float32),
            },
        )
        self.count += len(r)
        self.shards += 1
        self.rows = []


def label_vector(spec: kinematics.HandSpec, joints: dict[str, float], where: str) -> np.ndarray:
    """The 22 label joints in spec order, checked finite and inside the spec's limits."""
    names, lim = spec.label_names, spec.label_limits
    try:
        q = np.array([float(joints[n]) for n in names])
    except KeyError as e:
        raise BuildError(f"{where}: retarget output has no joint {e.args[0]}") from e
    if not np.all(np.isfinite(q)):
        raise BuildError(f"{where}: non-finite joint value")
    tol = 1e-6  # retarget clamps to the limits; this only absorbs JSON rounding
    bad = [(n, v) for n, v, (lo, hi) in zip(names, q, lim) if not lo - tol <= v <= hi + tol]
    if bad:
        raise BuildError(f"{where}: joints outside the spec's limits: {bad}")
    return np.clip(q, lim[:, 0], lim[:, 1])


def camera_meta() -> dict:
    return {
        "size_px": render.SIZE,
        "views": render.N_VIEWS,
        "frame": "hand spec palm link: x towards the index side, -y the palm normal, z wrist -> fingers",
        "fovy_deg": render.FOVY_DEG,
        "distance_m": render.DISTANCE_M,
        "look_at_palm_m": list(render.LOOK_AT_PALM),
        "nominal": render.nominal_views(),
        "jitter_uniform_plus_minus": render.JITTER,
        "lighting": "headlight ambient U(0.1,0.4), diffuse U(0.2,0.6); directional key light from the "
        "camera side, direction -view_axis + U(-0.9,0.9)^3, diffuse U(0.3,0.9) x tint U(0.85,1)^3",
        "background": "composited through the segmentation mask: flat colour, linear gradient, "
        "checkerboard (3-12 squares) or smooth colour noise (3-8 grid), one per view",
        "hidden": "forearm geoms (geom group 5)",
    }


def versions() -> dict:
    from importlib import metadata

    out = {}
    for pkg in ("mujoco", "gymnasium-robotics", "numpy"):
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            out[pkg] = None
    return out


def build(
    inputs: list[Path],
    out: Path,
    max_frames: int | None = None,
    seed: int = 0,
    teleopd: str | None = None,
    shard_size: int = 64,
    clip_seconds: float | None = None,
    val: float = 0.1,
    test: float = 0.1,
    assets: str | None = None,
    progress: bool = True,
    labels: str = "raw",
    freihand_set: str = "training",
    freihand_sources: str = "pose",
) -> dict:
    from tqdm import tqdm

    if labels not in ("filtered", "raw"):
        raise BuildError(f"labels must be filtered or raw, not {labels!r}")
    spec = kinematics.load_spec()
    binary = human.find_teleopd(teleopd)
    for p in inputs:
        if not p.exists():
            raise BuildError(f"input not found: {p}")
    bases = source_ids(inputs)
    t0 = time.perf_counter()
    samples: list[Sample] = []
    kinds = []
    with tempfile.TemporaryDirectory(prefix="transdexdata-") as tmp:
        for i, p in enumerate(inputs):
            work = Path(tmp) / str(i)
            if p.is_dir() and freihand.is_layout(p):
                kinds.append("freihand")
                for f in freihand.label_layout(binary, p, work, max_frames, freihand_set):
                    # Each image is its own pose: the per-frame solution, never a filter across images.
                    src = f"{bases[i]}:{f.pose:08d}" if freihand_sources == "pose" else bases[i]
                    samples.append(Sample(i, src, f.index, f.joints_raw, f.residual_mm, None, f.image))
                continue
            kinds.append("video" if p.is_file() else "folder")
            for lab in human.label_input(binary, p, work, max_frames):
                q = lab.joints if labels == "filtered" else lab.joints_raw
                src = clip_source(bases[i], lab.t, clip_seconds)
                samples.append(Sample(i, src, lab.frame, q, lab.residual_mm, lab.crop_px))
    t_label = time.perf_counter() - t0
    if not samples:
        raise BuildError("no right hand found in any input")
    splits = assign_splits([s.source for s in samples], seed, val, test)
    split_of = {src: name for name, srcs in splits.items() for src in srcs}
    out.mkdir(parents=True, exist_ok=True)
    writers = {name: ShardWriter(out / name, shard_size) for name in SPLITS}
    renderer = render.Renderer(assets)
    t1 = time.perf_counter()
    bar = tqdm(total=len(samples), desc="samples", unit="frame", disable=not progress, file=sys.stderr)
    try:
        for i, p in enumerate(inputs):
            mine = {s.frame: s for s in samples if s.input_index == i}
            if kinds[i] == "freihand":
                decoded = ((f, human.decode_image(mine[f].image)) for f in sorted(mine))
            else:
                decoded = human.frames(p, set(mine))
            for frame, image in decoded:
                s = mine[frame]
                where = f"{s.source} frame {frame}"
                q = label_vector(spec, s.joints, where)
                rng = np.random.default_rng([seed, stable_u32(s.source), frame])
                views = renderer.render_views(dict(zip(spec.label_names, q)), rng)
                if s.crop_px is not None:
                    crop = human.rotated_crop(image, s.crop_px)
                elif image.shape[:2] == (human.CROP, human.CROP):
                    crop = image
                else:  # the whole image, resampled
                    h, w = image.shape[:2]
                    crop = human.rotated_crop(image, (w / 2, h / 2, w, h, 0.0))
                writers[split_of[s.source]].add(
                    {
                        "human": crop,
                        "robot": views,
                        "joints": q,
                        "source": s.source,
                        "frame": frame,
                        "residual_mm": s.residual_mm,
                    }
                )
                bar.update(1)
    finally:
        bar.close()
        renderer.close()
    for w in writers.values():
        w.flush()
    t_samples = time.perf_counter() - t1
    meta = {
        "builder_version": BUILDER_VERSION,
        "seed": seed,
        "joint_names": list(spec.label_names),
        "joint_limits": spec.label_limits.tolist(),
        "joint_units": "rad",
        "labels": f"teleopd retarget --hand shadow_right --mode position (wrist fixed): "
        f"{'joints (the filtered command)' if labels == 'filtered' else 'joints_raw (per frame)'} "
        "for videos and folders, joints_raw for FreiHAND images",
        "input_kinds": kinds,
        "splits": splits,
        "counts": {name: w.count for name, w in writers.items()},
        "shards": {name: w.shards for name, w in writers.items()},
        "inputs": [{"source": b, "file": p.name} for b, p in zip(bases, inputs)],
        "max_frames": max_frames,
        "label_source": labels,
        "freihand_sources": freihand_sources,
        "clip_seconds": clip_seconds,
        "cameras": camera_meta(),
        "human_crop": "224x224 rotated crop_px of teleopd landmarks --hands, bilinear, edges replicated",
        "versions": versions(),
        "seconds": {"labels": round(t_label, 2), "crops_and_renders": round(t_samples, 2)},
    }
    (out / "meta.json").write_text(json.dumps(meta, indent=2) + "\n")
    return meta


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m transdexnet.dataset.build", description=__doc__)
    ap.add_argument("--input", action="append", required=True, type=Path,
                    help="a video, a folder of PNG/JPEG frames (one source each) or a FreiHAND "
                    "folder (one source per pose); repeatable")
    ap.add_argument("--out", required=True, type=Path)
    ap.add_argument("--max-frames", type=int, help="frames read from each input (from the start)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--teleopd", help="teleopd binary (default: TELEOPD_BIN, target/release, target/debug)")
    ap.add_argument("--shard-size", type=int, default=64)
    ap.add_argument("--clip-seconds", type=float,
                    help="cut each input into sources of this many seconds (splits by clip)")
    ap.add_argument("--val", type=float, default=0.1, help="fraction of sources for validation")
    ap.add_argument("--test", type=float, default=0.1, help="fraction of sources for test")
    ap.add_argument("--shadow-assets", help="gymnasium-robotics envs/assets folder (default: the wheel's)")
    ap.add_argument("--labels", choices=("filtered", "raw"), default="raw",
                    help="videos / folders: retarget's filtered command (joints) or its per-frame "
                    "solution (joints_raw); docs/DATASET.md")
    ap.add_argument("--freihand-set", choices=("training", "evaluation"), default="training",
                    help="which set of a FreiHAND folder given as --input")
    ap.add_argument("--freihand-sources", choices=("pose", "folder"), default="pose",
                    help="a FreiHAND-layout folder: one source per pose (FreiHAND) or the whole "
                    "folder one source (a converted HO-3D sequence)")
    ap.add_argument("--no-progress", action="store_true")
    a = ap.parse_args(argv)
    try:
        meta = build(a.input, a.out, a.max_frames, a.seed, a.teleopd, a.shard_size, a.clip_seconds,
                     a.val, a.test, a.shadow_assets, not a.no_progress, a.labels, a.freihand_set,
                     a.freihand_sources)
    except (BuildError, human.HumanSideError, kinematics.SpecError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    print(json.dumps({"counts": meta["counts"], "seconds": meta["seconds"]}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
