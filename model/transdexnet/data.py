"""Reader of the TransDexData-style shard format, and a small synthetic writer for tests.

Format (written by the dataset builder, transdexnet.dataset; documented in docs/TRANSDEXNET.md):

    DIR/meta.json                    joint names, limits, split sources, seed, builder version
    DIR/{train,val,test}/shard-NNNNN.npz
        human        u8  [N, 224, 224, 3]     RGB crop of the human hand
        robot        u8  [N, 9, 224, 224, 3]  the Shadow hand at those joints from nine cameras
        joints       f32 [N, 22]              radians, the order of transdexnet.spec (no wrist)
        source       str [N]                  clip / sequence id (splits never share a source)
        frame        i64 [N]                  frame index in the source
        residual_mm  f32 [N]                  the label's retarget residual

Reading is deterministic: shards in name order, rows in file order; ShardSampler shuffles shard
order and rows within a shard from (seed, epoch) only, so one shard is decoded at a time.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import Dataset, Sampler

from .spec import JointTable, load_joint_table

SPLITS = ("train", "val", "test")
N_VIEWS = 9
IMAGE_SIZE = 224
ARRAYS = {
    # name: (dtype kind check, shape after N)
    "human": (np.uint8, (IMAGE_SIZE, IMAGE_SIZE, 3)),
    "robot": (np.uint8, (N_VIEWS, IMAGE_SIZE, IMAGE_SIZE, 3)),
    "joints": (np.float32, (22,)),
    "frame": (np.int64, ()),
    "residual_mm": (np.float32, ()),
}


class DatasetFormatError(ValueError):
    """A dataset directory, shard or meta.json does not follow the format."""


def read_meta(root: Path | str) -> dict:
    path = Path(root) / "meta.json"
    try:
        meta = json.loads(path.read_text())
    except FileNotFoundError as e:
        raise DatasetFormatError(f"{path} not found: not a dataset directory") from e
    except json.JSONDecodeError as e:
        raise DatasetFormatError(f"{path} is not valid JSON: {e}") from e
    if not isinstance(meta, dict):
        raise DatasetFormatError(f"{path}: expected a JSON object")
    return meta


def check_meta_joints(meta: dict, joints: JointTable, where: str) -> None:
    names = meta.get("joint_names", meta.get("joints"))
    if names is None:
        raise DatasetFormatError(f"{where}: meta.json has no joint_names")
    if tuple(names) != joints.names:
        raise DatasetFormatError(
            f"{where}: meta.json joint_names {list(names)} differ from the hand spec's {list(joints.names)}"
        )


def check_shard(arrays: dict, path: Path, names: tuple[str, ...] = (*ARRAYS, "source")) -> int:
    """Checks names, dtypes and shapes of the given arrays of one shard; returns its row count."""
    missing = [k for k in names if k not in arrays]
    if missing:
        raise DatasetFormatError(f"{path}: missing arrays {missing}")
    n = arrays["joints"].shape[0] if arrays["joints"].ndim else -1
    for name, (dtype, shape) in ARRAYS.items():
        if name not in names:
            continue
        a = arrays[name]
        if a.dtype != dtype or a.shape != (n, *shape):
            raise DatasetFormatError(
                f"{path}: {name} is {a.dtype} {list(a.shape)}, expected {np.dtype(dtype)} {[n, *shape]}"
            )
    if arrays["source"].shape != (n,) or arrays["source"].dtype.kind not in "US":
        raise DatasetFormatError(f"{path}: source is {arrays['source'].dtype} {list(arrays['source'].shape)}, expected str [{n}]")
    if not np.isfinite(arrays["joints"]).all():
        raise DatasetFormatError(f"{path}: joints contain non-finite values")
    return n


@dataclass(frozen=True)
class Sample:
    human: torch.Tensor  # u8 [224,224,3]
    robot: torch.Tensor  # u8 [9,224,224,3]
    joints: torch.Tensor  # f32 [22]


class ShardDataset(Dataset):
    """One split of a dataset directory; items are dicts of u8 images (HWC) and f32 joints."""

    def __init__(self, root: Path | str, split: str = "train", joints: JointTable | None = None, load_robot: bool = True):
        if split not in SPLITS:
            raise ValueError(f"split {split!r}: one of {SPLITS}")
        self.root = Path(root)
        self.split = split
        self.load_robot = load_robot
        self.meta = read_meta(self.root)
        self.joints = joints or load_joint_table()
        check_meta_joints(self.meta, self.joints, str(self.root))
        self.shards = sorted((self.root / split).glob("shard-*.npz"))
        if not self.shards:
            raise DatasetFormatError(f"{self.root / split}: no shard-*.npz files")
        self.offsets = [0]
        for path in self.shards:
            with np.load(path, allow_pickle=False) as f:
                # Shapes are read from the .npy headers without decoding the images.
                n = f["joints"].shape[0]
            self.offsets.append(self.offsets[-1] + n)
        self._cached: tuple[int, dict] | None = None

    def __len__(self) -> int:
        return self.offsets[-1]

    def locate(self, index: int) -> tuple[int, int]:
        if not 0 <= index < len(self):
            raise IndexError(index)
        shard = int(np.searchsorted(self.offsets, index, side="right")) - 1
        return shard, index - self.offsets[shard]

    def shard_arrays(self, shard: int) -> dict:
        if self._cached is None or self._cached[0] != shard:
            path = self.shards[shard]
            # Without the robot views (a human-branch model's validation and evaluation), they are not
            # decoded at all: nine times the human crop's size.
            names = tuple(k for k in (*ARRAYS, "source") if k != "robot" or self.load_robot)
            with np.load(path, allow_pickle=False) as f:
                arrays = {k: f[k] for k in names if k in f.files}
            check_shard(arrays, path, names)
            self._cached = (shard, arrays)
        return self._cached[1]

    def __getitem__(self, index: int) -> dict:
        shard, row = self.locate(index)
        a = self.shard_arrays(shard)
        item = {
            "human": torch.from_numpy(a["human"][row]),
            "joints": torch.from_numpy(a["joints"][row]),
            "frame": int(a["frame"][row]),
            "source": str(a["source"][row]),
        }
        if self.load_robot:
            item["robot"] = torch.from_numpy(a["robot"][row])
        return item


class ShardSampler(Sampler[int]):
    """Deterministic shuffle that keeps one shard decoded at a time: shard order and rows within each
    shard are permuted from (seed, epoch)."""

    def __init__(self, dataset: ShardDataset, seed: int, shuffle: bool = True):
        self.dataset = dataset
        self.seed = seed
        self.shuffle = shuffle
        self.epoch = 0

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def __len__(self) -> int:
        return len(self.dataset)

    def __iter__(self):
        offsets = self.dataset.offsets
        n_shards = len(offsets) - 1
        if not self.shuffle:
            yield from range(len(self.dataset))
            return
        rng = np.random.default_rng([self.seed, self.epoch])
        for shard in rng.permutation(n_shards):
            lo, hi = offsets[shard], offsets[shard + 1]
            yield from (lo + rng.permutation(hi - lo)).tolist()


def images_to_input(images: torch.Tensor) -> torch.Tensor:
    """u8 [..., H, W, 3] -> float [..., 3, H, W] in [0, 1]: exactly what the network (and the daemon) feeds."""
    return images.movedim(-1, -3).float().div_(255.0)


# The synthetic images' code (write_synthetic). Each joint is a 2-D cosine on a 32-px tile, repeated
# over the whole image: every patch of any patch size that divides 32 (the tiny config's 32, the full
# and light configs' 16) sees the same mixture, so a linear patch embedding can read each joint from
# any patch and the backbone need not learn where a joint is drawn. Eight spatial frequencies per colour
# channel (orthogonal over the tile), 8 + 7 + 7 = 22 joints.
SYNTHETIC_TILE = 32
SYNTHETIC_FREQUENCIES = ((1, 0), (0, 1), (1, 1), (1, -1), (2, 0), (0, 2), (2, 1), (1, 2))
# Amplitude: grey 128 plus a channel's sum of 8 patterns, whose spread is 1.15 x the amplitude for
# uniform joints. 28 clips (|sum| > 127 - noise) at 3.6 sigma, ~0.03 % of the pixels, so the code stays
# practically linear in the joints. Measured with tiny: 7 and 14 (never clipping) take longer to learn
# (the decoder's plateau, docs/TRANSDEXNET.md "Tests"), 42 and 64 clip more and are slower again.
SYNTHETIC_AMPLITUDE = 28.0
SYNTHETIC_NOISE = 12  # per-pixel uniform integer noise, ± grey levels


def synthetic_patterns(robot: bool = False) -> np.ndarray:
    """f32 [22, 3, 224, 224]: joint j's pattern, a unit cosine in channel j % 3 with frequency
    SYNTHETIC_FREQUENCIES[j // 3] cycles per tile. The robot views use another channel (j + 1) % 3 and
    sines, so the two domains look different and either branch can learn its own."""
    yy, xx = np.mgrid[0:IMAGE_SIZE, 0:IMAGE_SIZE].astype(np.float64) / SYNTHETIC_TILE
    out = np.zeros((22, 3, IMAGE_SIZE, IMAGE_SIZE), np.float32)
    for j in range(22):
        kx, ky = SYNTHETIC_FREQUENCIES[j // 3]
        phase = 2 * np.pi * (kx * xx + ky * yy)
        out[j, (j + robot) % 3] = np.sin(phase) if robot else np.cos(phase)
    return out


def synthetic_images(u: np.ndarray, patterns: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """u [N, 22] in [0, 1] -> u8 [N, 224, 224, 3]: grey + sum_j (2 u_j - 1) * amplitude * pattern_j + noise."""
    signal = np.tensordot(2 * u - 1, patterns, axes=1) * SYNTHETIC_AMPLITUDE  # [N, 3, H, W]
    noise = rng.integers(-SYNTHETIC_NOISE, SYNTHETIC_NOISE + 1, signal.shape)
    return np.clip(np.rint(128 + signal) + noise, 0, 255).astype(np.uint8).transpose(0, 2, 3, 1)


def write_synthetic(root: Path | str, n: int, seed: int, joints: JointTable | None = None, shard_size: int = 16) -> Path:
    """A small dataset in the shard format whose images encode the joints, for tests.

    Joint j's position within its limits, u_j in [0, 1], is the signed amplitude (2 u_j - 1) of its own
    global pattern (synthetic_patterns): a tiny ViT learns every joint from it in a few CPU seconds
    (model/tests/test_train.py checks it beats the label mean by far). The robot views use their own
    patterns, one random noise draw per view. n samples for train, n // 4 (at least 2) for val and
    test, each split its own sources.
    """
    root = Path(root)
    joints = joints or load_joint_table()
    lo, hi = np.array(joints.lower, np.float32), np.array(joints.upper, np.float32)
    rng = np.random.default_rng(seed)
    human_patterns, robot_patterns = synthetic_patterns(), synthetic_patterns(robot=True)
    sizes = {"train": n, "val": max(2, n // 4), "test": max(2, n // 4)}
    split_sources = {}
    for split, count in sizes.items():
        u = rng.random((count, 22), dtype=np.float32)
        q = lo + u * (hi - lo)
        human = synthetic_images(u, human_patterns, rng)
        robot = np.stack([synthetic_images(u, robot_patterns, rng) for _ in range(N_VIEWS)], axis=1)
        sources = np.array([f"synthetic-{split}-{i // 8:03d}" for i in range(count)])
        frames = np.array([i % 8 for i in range(count)], np.int64)
        split_sources[split] = sorted(set(sources.tolist()))
        out = root / split
        out.mkdir(parents=True, exist_ok=True)
        for k, start in enumerate(range(0, count, shard_size)):
            sl = slice(start, start + shard_size)
            np.savez(
                out / f"shard-{k:05d}.npz",
                human=human[sl],
                robot=robot[sl],
                joints=q[sl].astype(np.float32),
                source=sources[sl],
                frame=frames[sl],
                residual_mm=np.zeros(len(q[sl]), np.float32),
            )
    meta = {
        "format": "transdexdata-shards",
        "format_version": 1,
        "joint_names": list(joints.names),
        "lower": list(joints.lower),
        "upper": list(joints.upper),
        "splits": split_sources,
        "seed": seed,
        "builder": "transdexnet.data.write_synthetic",
        "builder_version": "0.1.0",
    }
    (root / "meta.json").write_text(json.dumps(meta, indent=1) + "\n")
    return root
