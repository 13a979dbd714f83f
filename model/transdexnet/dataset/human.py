"""The human side: teleopd's own landmark stage and position-mode retargeting as subprocesses, the
frames decoded by FFmpeg (rgb24, as the camera stage does), and MediaPipe's rotated 224x224 hand crop
cut out of each frame in numpy."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path

import numpy as np

CROP = 224
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")


class HumanSideError(RuntimeError):
    """A tool failed or its output does not line up."""


def find_teleopd(explicit: str | os.PathLike | None = None) -> Path:
    """`explicit`, TELEOPD_BIN, or the checkout's target/release then target/debug build."""
    if explicit is None:
        explicit = os.environ.get("TELEOPD_BIN")
    if explicit is not None:
        p = Path(explicit)
        if not p.is_file():
            raise HumanSideError(f"teleopd binary not found: {p}")
        return p
    root = Path(__file__).resolve().parents[3]
    for p in (root / "target/release/teleopd", root / "target/debug/teleopd"):
        if p.is_file():
            return p
    found = shutil.which("teleopd")
    if found:
        return Path(found)
    raise HumanSideError("no teleopd binary: run `cargo build --release -p teleopd` or pass --teleopd")


def _run(cmd: list[str], what: str) -> None:
    r = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    if r.returncode != 0:
        raise HumanSideError(f"{what} failed (exit {r.returncode}): {' '.join(cmd)}\n{r.stderr[-2000:]}")


@dataclass(frozen=True)
class Label:
    frame: int
    t: float
    crop_px: tuple[float, float, float, float, float]  # cx, cy, w, h (px), rotation (rad)
    joints: dict[str, float]  # the filtered command (radians, all spec joints)
    joints_raw: dict[str, float]  # the solver's own result for this frame alone
    residual_mm: float


def label_input(teleopd: Path, src: Path, work: Path, max_frames: int | None) -> list[Label]:
    """Landmarks (right hand, one per frame) -> position-mode Shadow joints, one Label per frame
    with a right hand. Work files go to `work`."""
    work.mkdir(parents=True, exist_ok=True)
    lm, hands, joints = work / "lm.jsonl", work / "hands.jsonl", work / "joints.jsonl"
    cmd = [str(teleopd), "landmarks", "--input", str(src), "--output", str(lm), "--hands", str(hands)]
    models = Path(__file__).resolve().parents[3] / "models" / "mediapipe"
    if models.is_dir():
        cmd += ["--models", str(models)]
    if max_frames is not None:
        cmd += ["--frames", str(max_frames)]
    _run(cmd, "teleopd landmarks")
    lm_lines = [json.loads(x) for x in lm.read_text().splitlines() if x.strip()]
    hand_lines = [json.loads(x) for x in hands.read_text().splitlines() if x.strip()]
    if len(lm_lines) != len(hand_lines):
        raise HumanSideError(f"{src}: {len(lm_lines)} landmark lines but {len(hand_lines)} --hands lines")
    # shadow_right is a right hand: a left hand would need the mirrored spec, so it is left out.
    keep = [i for i, h in enumerate(hand_lines) if h["side"] == "right"]
    right = work / "lm-right.jsonl"
    right.write_text("".join(json.dumps(lm_lines[i]) + "\n" for i in keep))
    if not keep:
        return []
    out_lines = retarget(teleopd, right, joints)
    if len(out_lines) != len(keep):
        raise HumanSideError(f"{src}: retarget wrote {len(out_lines)} lines for {len(keep)} hands")
    labels, seen = [], set()
    for i, j in zip(keep, out_lines):
        h = hand_lines[i]
        if abs(float(j["t"]) - float(h["t"])) > 1e-4:
            raise HumanSideError(f"{src}: frame {h['frame']}: joint t {j['t']} != hand t {h['t']}")
        if h["frame"] in seen:  # two right hands in one frame (--max-hands 1 makes this rare)
            continue
        seen.add(h["frame"])
        labels.append(
            Label(int(h["frame"]), float(h["t"]), tuple(h["crop_px"]), j["joints"], j["joints_raw"],
                  float(j["residual_mm"]))
        )
    return labels


def retarget(teleopd: Path, landmarks: Path, joints: Path) -> list[dict]:
    """`teleopd retarget --hand shadow_right --mode position` (eq. 9 with the eq. 10 collision term,
    wrist fixed): one output line per input line."""
    _run(
        [str(teleopd), "retarget", "--hand", "shadow_right", "--mode", "position",
         "--input", str(landmarks), "--output", str(joints)],
        "teleopd retarget",
    )
    return [json.loads(x) for x in joints.read_text().splitlines() if x.strip()]


def probe_size(path: Path) -> tuple[int, int]:
    r = subprocess.run(
        ["ffprobe", "-v", "error", "-select_streams", "v:0", "-show_entries", "stream=width,height",
         "-of", "csv=p=0", str(path)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    if r.returncode != 0:
        raise HumanSideError(f"ffprobe {path}: {r.stderr.strip()}")
    w, h = r.stdout.strip().splitlines()[0].split(",")[:2]
    return int(w), int(h)


def frames(src: Path, wanted: set[int]):
    """Yields (index, u8 [H, W, 3]) for the wanted frame indices: a video decoded by FFmpeg to
    rgb24 in order (as teleopd's video camera does, so the indices are teleopd's), or the images of
    a folder in file-name order."""
    if src.is_dir():
        files = sorted(p for p in src.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
        for i, f in enumerate(files):
            if i in wanted:
                yield i, decode_image(f)
        return
    w, h = probe_size(src)
    last = max(wanted) if wanted else -1
    proc = subprocess.Popen(
        ["ffmpeg", "-nostdin", "-v", "error", "-i", str(src), "-map", "0:v:0", "-f", "rawvideo",
         "-pix_fmt", "rgb24", "-"],
        stdout=subprocess.PIPE,
    )
    try:
        n = w * h * 3
        for i in range(last + 1):
            buf = proc.stdout.read(n)
            if len(buf) < n:
                raise HumanSideError(f"{src}: video ended at frame {i}, before frame {last}")
            if i in wanted:
                yield i, np.frombuffer(buf, np.uint8).reshape(h, w, 3)
    finally:
        proc.kill()
        proc.wait()


def decode_image(path: Path) -> np.ndarray:
    """One image file -> u8 [H, W, 3] RGB through FFmpeg (PNG, JPEG)."""
    w, h = probe_size(path)
    r = subprocess.run(
        ["ffmpeg", "-nostdin", "-v", "error", "-i", str(path), "-f", "rawvideo", "-pix_fmt", "rgb24", "-"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE,
    )
    if r.returncode != 0 or len(r.stdout) != w * h * 3:
        raise HumanSideError(f"ffmpeg could not decode {path}: {r.stderr.decode()[-500:]}")
    return np.frombuffer(r.stdout, np.uint8).reshape(h, w, 3)


def crop_corners(rect) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Top-left, top-right, bottom-left corners of a rotated rect (cx, cy, w, h, rotation),
    cv::RotatedRect::points' geometry as teleopd's crop.rs uses it (the hand's fingers end up
    towards the top of the crop)."""
    cx, cy, w, h, rot = rect
    b, a = np.cos(rot) * 0.5, np.sin(rot) * 0.5
    bottom_left = np.array([cx - a * h - b * w, cy + b * h - a * w])
    top_left = np.array([cx + a * h - b * w, cy - b * h - a * w])
    top_right = np.array([2 * cx - bottom_left[0], 2 * cy - bottom_left[1]])
    return top_left, top_right, bottom_left


def rotated_crop(image: np.ndarray, rect, side: int = CROP) -> np.ndarray:
    """Bilinear resample of the rotated rect into u8 [side, side, 3] (edge pixels replicated), with
    the landmark model's mapping: output pixel (u, v) <- top_left + u·(tr - tl)/side + v·(bl - tl)/side."""
    tl, tr, bl = crop_corners(rect)
    du, dv = (tr - tl) / side, (bl - tl) / side
    v, u = np.mgrid[0:side, 0:side].astype(np.float64)
    sx = tl[0] + du[0] * u + dv[0] * v
    sy = tl[1] + du[1] * u + dv[1] * v
    hgt, wid = image.shape[:2]
    x0, y0 = np.floor(sx).astype(int), np.floor(sy).astype(int)
    fx, fy = (sx - x0)[..., None], (sy - y0)[..., None]

    def px(x, y):
        return image[np.clip(y, 0, hgt - 1), np.clip(x, 0, wid - 1)].astype(np.float64)

    out = (
        px(x0, y0) * (1 - fx) * (1 - fy)
        + px(x0 + 1, y0) * fx * (1 - fy)
        + px(x0, y0 + 1) * (1 - fx) * fy
        + px(x0 + 1, y0 + 1) * fx * fy
    )
    return np.clip(np.rint(out), 0, 255).astype(np.uint8)
