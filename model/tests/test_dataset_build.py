"""The dataset builder end to end on a few frames of data/video/human_hand.mp4 (teleopd landmarks +
retarget as subprocesses, MuJoCo on the CPU), and its pure parts: the rotated crop, splits by
source, label checks, deterministic shards.

teleopd: TELEOPD_BIN, else target/release/teleopd, else target/debug/teleopd (whichever the
checkout has; `cargo build --release -p teleopd` makes one). The landmark models come from
scripts/hand-models.sh (models/mediapipe)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from transdexnet.dataset import build, human, kinematics  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
VIDEO = ROOT / "data" / "video" / "human_hand.mp4"


def test_rotated_crop_is_the_landmark_models_mapping():
    rng = np.random.default_rng(0)
    img = rng.integers(0, 256, (300, 400, 3), dtype=np.uint8)
    # Upright: output pixel (u, v) samples the frame at top_left + (u, v), exactly.
    out = human.rotated_crop(img, (50 + 112, 20 + 112, 224, 224, 0.0))
    assert np.array_equal(out, img[20:244, 50:274])
    # A quarter turn: top_left is (cx + h/2, cy - w/2), u runs down the frame, v to its left.
    cx, cy = 150 + 112, 30 + 112
    out = human.rotated_crop(img, (cx, cy, 224, 224, np.pi / 2))
    tl = (cx + 112, cy - 112)
    for u, v in [(0, 1), (5, 7), (100, 3), (223, 222), (60, 200)]:
        assert np.array_equal(out[v, u], img[tl[1] + u, tl[0] - v]), (u, v)
    # Half a pixel is the average of the two neighbours (bilinear), edges replicated.
    half = human.rotated_crop(img, (50.5 + 112, 20 + 112, 224, 224, 0.0))
    want = np.rint((img[20:244, 50:274].astype(float) + img[20:244, 51:275]) / 2)
    assert np.abs(half.astype(float) - want).max() <= 1
    edge = human.rotated_crop(img, (0.0, 0.0, 224, 224, 0.0))
    assert np.array_equal(edge[0, 0], img[0, 0])


def test_splits_are_whole_sources():
    one = build.assign_splits(["a"], 0, 0.1, 0.1)
    assert one == {"train": ["a"], "val": [], "test": []}
    two = build.assign_splits(["a", "b", "a"], 0, 0.1, 0.1)
    assert len(two["train"]) == len(two["test"]) == 1 and two["val"] == []
    srcs = [f"v{i}" for i in range(20)]
    s = build.assign_splits(srcs, 4, 0.1, 0.2)
    assert len(s["test"]) == 4 and len(s["val"]) == 2 and len(s["train"]) == 14
    assert sorted(s["train"] + s["val"] + s["test"]) == sorted(srcs)
    assert build.assign_splits(list(reversed(srcs)), 4, 0.1, 0.2) == s, "independent of input order"
    assert build.assign_splits(srcs, 5, 0.1, 0.2) != s, "the seed shuffles"


def test_labels_outside_the_limits_or_non_finite_are_refused():
    spec = kinematics.load_spec()
    ok = dict(zip(spec.label_names, spec.label_limits.mean(1)))
    assert build.label_vector(spec, ok, "x").shape == (22,)
    for bad in ({**ok, "FFJ3": 2.0}, {**ok, "THJ5": float("nan")}):
        with pytest.raises(build.BuildError):
            build.label_vector(spec, bad, "x")
    missing = dict(ok)
    del missing["LFJ5"]
    with pytest.raises(build.BuildError, match="LFJ5"):
        build.label_vector(spec, missing, "x")


def test_the_label_joints_are_the_spec_without_the_wrist():
    spec = kinematics.load_spec()
    names = spec.label_names
    assert len(names) == 22 and "WRJ1" not in names and "WRJ2" not in names
    assert names[:4] == ("FFJ4", "FFJ3", "FFJ2", "FFJ1") and names[-5:] == tuple(f"THJ{k}" for k in (5, 4, 3, 2, 1))


@pytest.fixture(scope="module")
def teleopd():
    if not (ROOT / "models" / "mediapipe" / "hand_landmark_full.onnx").is_file():
        pytest.fail("models/mediapipe is missing: run scripts/hand-models.sh")
    return human.find_teleopd()


def test_human_crops_hold_the_hand_upright(teleopd, tmp_path):
    labels = human.label_input(teleopd, VIDEO, tmp_path, 4)
    assert [lab.frame for lab in labels] == [0, 1, 2, 3]
    hands = [json.loads(x) for x in (tmp_path / "hands.jsonl").read_text().splitlines()]
    for lab, h in zip(labels, hands):
        tl, tr, bl = human.crop_corners(lab.crop_px)
        basis = np.stack([(tr - tl) / 224, (bl - tl) / 224], 1)
        uv = np.linalg.solve(basis, (np.array(h["landmarks_px"])[:, :2] - tl).T).T
        assert np.all((uv > 0) & (uv < 224)), "all 21 landmarks inside the crop"
        assert uv[0, 1] > uv[12, 1] and uv[0, 1] > uv[9, 1], "wrist below the middle finger"
        assert np.isfinite(lab.residual_mm) and lab.residual_mm >= 0


def test_build_end_to_end_and_deterministic(teleopd, tmp_path):
    spec = kinematics.load_spec()
    args = dict(max_frames=6, seed=3, teleopd=str(teleopd), shard_size=2, clip_seconds=0.1, progress=False)
    meta = build.build([VIDEO], tmp_path / "a", **args)
    # 6 frames at 30 fps in 0.1 s clips: two sources of three frames, one to train and one to test.
    assert meta["counts"] == {"train": 3, "val": 0, "test": 3}
    assert meta["joint_names"] == list(spec.label_names)
    assert np.allclose(meta["joint_limits"], spec.label_limits)
    on_disk = json.loads((tmp_path / "a" / "meta.json").read_text())
    assert on_disk["splits"] == meta["splits"] and on_disk["cameras"]["views"] == 9
    seen = {}
    for split in ("train", "test"):
        shards = sorted((tmp_path / "a" / split).glob("shard-*.npz"))
        assert [p.name for p in shards] == ["shard-00000.npz", "shard-00001.npz"]
        for p in shards:
            z = np.load(p, allow_pickle=False)
            n = len(z["frame"])
            assert z["human"].shape == (n, 224, 224, 3) and z["human"].dtype == np.uint8
            assert z["robot"].shape == (n, 9, 224, 224, 3) and z["robot"].dtype == np.uint8
            assert z["joints"].shape == (n, 22) and z["joints"].dtype == np.float32
            assert z["frame"].dtype == np.int64 and z["residual_mm"].dtype == np.float32
            assert z["source"].dtype.kind == "U"
            lim = spec.label_limits.astype(np.float32)
            assert np.all(z["joints"] >= lim[:, 0]) and np.all(z["joints"] <= lim[:, 1])
            assert np.all(np.isfinite(z["residual_mm"]))
            for s, f in zip(z["source"], z["frame"]):
                assert s in meta["splits"][split]
                seen[int(f)] = str(s)
            # Nine different views, a hand-sized object in each, a real crop (not flat).
            r = z["robot"][0].reshape(9, -1).astype(np.int16)
            assert all(np.abs(r[i] - r[j]).mean() > 5 for i in range(9) for j in range(i))
            assert z["human"][0].std() > 10
    assert sorted(seen) == [0, 1, 2, 3, 4, 5]
    assert len({seen[f] for f in (0, 1, 2)}) == 1 and seen[0] != seen[3], "a clip stays in one split"
    # The same inputs and seed give the same bytes; another seed other views of the same labels.
    build.build([VIDEO], tmp_path / "b", **args)
    for split in ("train", "test"):
        for name in ("shard-00000.npz", "shard-00001.npz"):
            a = (tmp_path / "a" / split / name).read_bytes()
            assert a == (tmp_path / "b" / split / name).read_bytes(), (split, name)
    build.build([VIDEO], tmp_path / "c", **{**args, "seed": 4})
    za = np.load(tmp_path / "a" / "train" / "shard-00000.npz")
    zc_all = {p.parent.name: np.load(p) for p in (tmp_path / "c").glob("*/shard-00000.npz")}
    frames_c = {int(f): (k, i) for k, z in zc_all.items() for i, f in enumerate(z["frame"])}
    k, i = frames_c[int(za["frame"][0])]
    assert np.array_equal(za["joints"][0], zc_all[k]["joints"][i])
    assert not np.array_equal(za["robot"][0], zc_all[k]["robot"][i])


def write_jpeg(path: Path, rgb: np.ndarray) -> None:
    import subprocess

    h, w = rgb.shape[:2]
    subprocess.run(
        ["ffmpeg", "-v", "error", "-y", "-f", "rawvideo", "-pix_fmt", "rgb24", "-s", f"{w}x{h}", "-i", "-",
         "-q:v", "2", str(path)],
        input=rgb.tobytes(), check=True,
    )


def test_freihand_layout_goes_the_same_path(teleopd, tmp_path):
    """A FreiHAND-shaped folder (2 poses x 2 backgrounds, made from the shipped video: its landmarks
    as training_xyz.json, its crops as training_rgb/*.jpg): every version of a pose is one source
    with one label, and pose 0's label is the video's first-frame solution (both solved from the
    solver's own start)."""
    labels = human.label_input(teleopd, VIDEO, tmp_path / "video", 2)
    lm = [json.loads(x) for x in (tmp_path / "video" / "lm.jsonl").read_text().splitlines()]
    root = tmp_path / "FreiHAND_pub_v2"
    (root / "training_rgb").mkdir(parents=True)
    (root / "training_xyz.json").write_text(json.dumps([lm[0]["points"], lm[1]["points"]]))
    crops = {f: human.rotated_crop(img, labels[f].crop_px) for f, img in human.frames(VIDEO, {0, 1})}
    for k in range(4):
        write_jpeg(root / "training_rgb" / f"{k:08d}.jpg", crops[k % 2])
    meta = build.build([root], tmp_path / "out", seed=1, teleopd=str(teleopd), progress=False)
    assert meta["input_kinds"] == ["freihand"]
    assert sum(meta["counts"].values()) == 4
    rows = {}
    for p in (tmp_path / "out").glob("*/shard-*.npz"):
        z = np.load(p)
        assert z["human"].shape[1:] == (224, 224, 3)
        for i, f in enumerate(z["frame"]):
            rows[int(f)] = (p.parent.name, str(z["source"][i]), z["joints"][i])
    assert sorted(rows) == [0, 1, 2, 3]
    for k in (0, 1):
        assert rows[k][0] == rows[k + 2][0] and rows[k][1] == rows[k + 2][1] == f"FreiHAND_pub_v2:{k:08d}"
        assert np.array_equal(rows[k][2], rows[k + 2][2])
    spec = kinematics.load_spec()
    first = np.array([labels[0].joints_raw[n] for n in spec.label_names], np.float32)
    assert np.abs(rows[0][2] - first).max() < 1e-6
    # A converted HO-3D sequence: the whole folder is one source.
    meta = build.build([root], tmp_path / "seq", seed=1, teleopd=str(teleopd), progress=False,
                       freihand_sources="folder")
    assert meta["splits"]["train"] == ["FreiHAND_pub_v2"] and meta["counts"]["train"] == 4


def test_a_freihand_folder_with_missing_images_is_refused(teleopd, tmp_path):
    from transdexnet.dataset import freihand

    root = tmp_path / "fh"
    (root / "training_rgb").mkdir(parents=True)
    (root / "training_xyz.json").write_text(json.dumps([[[0.0, 0.0, 0.5]] * 21] * 2))
    write_jpeg(root / "training_rgb" / "00000000.jpg", np.zeros((224, 224, 3), np.uint8))
    with pytest.raises(human.HumanSideError, match="not a multiple of 2 poses"):
        freihand.label_layout(teleopd, root, tmp_path / "w", None)


def test_the_command_line_names_a_missing_input(tmp_path, capsys):
    assert build.main(["--input", str(tmp_path / "nope.mp4"), "--out", str(tmp_path / "o"), "--no-progress"]) == 1
    err = capsys.readouterr().err
    assert "input not found" in err and "nope.mp4" in err
