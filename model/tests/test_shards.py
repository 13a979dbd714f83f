import json

import numpy as np
import pytest

from transdexnet.data import DatasetFormatError, ShardDataset, ShardSampler, images_to_input, write_synthetic
from transdexnet.spec import load_joint_table


def test_synthetic_dataset_reads_back(synthetic_data):
    ds = ShardDataset(synthetic_data, "train")
    assert len(ds) == 32 and len(ds.shards) == 2
    item = ds[20]
    assert item["human"].shape == (224, 224, 3) and str(item["human"].dtype) == "torch.uint8"
    assert item["robot"].shape == (9, 224, 224, 3)
    assert item["joints"].shape == (22,)
    t = load_joint_table()
    q = np.stack([ds[i]["joints"].numpy() for i in range(len(ds))])
    assert (q >= np.array(t.lower, np.float32)).all() and (q <= np.array(t.upper, np.float32)).all()
    meta = json.loads((synthetic_data / "meta.json").read_text())
    # Splits never share a source.
    assert not set(meta["splits"]["train"]) & set(meta["splits"]["test"])
    x = images_to_input(item["human"][None])
    assert x.shape == (1, 3, 224, 224) and 0 <= x.min() and x.max() <= 1


def test_synthetic_writer_is_deterministic(tmp_path):
    a = write_synthetic(tmp_path / "a", 4, seed=7)
    b = write_synthetic(tmp_path / "b", 4, seed=7)
    for split in ("train", "val", "test"):
        for fa in sorted((a / split).glob("*.npz")):
            with np.load(fa) as x, np.load(b / split / fa.name) as y:
                for k in x.files:
                    assert np.array_equal(x[k], y[k]), (split, k)


def test_sampler_is_a_seeded_permutation_shard_by_shard(synthetic_data):
    ds = ShardDataset(synthetic_data, "train")
    s = ShardSampler(ds, seed=5)
    first = list(s)
    assert sorted(first) == list(range(len(ds)))
    assert list(ShardSampler(ds, seed=5)) == first
    s.set_epoch(1)
    assert list(s) != first
    # Rows of one shard come together (one shard decoded at a time).
    shards = [ds.locate(i)[0] for i in first]
    assert sum(a != b for a, b in zip(shards, shards[1:])) == len(ds.shards) - 1


def test_malformed_datasets_are_refused(tmp_path, synthetic_data):
    with pytest.raises(DatasetFormatError, match="meta.json not found"):
        ShardDataset(tmp_path, "train")
    root = write_synthetic(tmp_path / "d", 4, seed=1)
    meta = json.loads((root / "meta.json").read_text())
    meta["joint_names"] = meta["joint_names"][::-1]
    (root / "meta.json").write_text(json.dumps(meta))
    with pytest.raises(DatasetFormatError, match="differ from the hand spec"):
        ShardDataset(root, "train")
    root = write_synthetic(tmp_path / "e", 4, seed=1)
    shard = root / "train" / "shard-00000.npz"
    with np.load(shard) as f:
        arrays = {k: f[k] for k in f.files}
    arrays["joints"] = arrays["joints"][:, :21]
    np.savez(shard, **arrays)
    with pytest.raises(DatasetFormatError, match=r"joints is float32 \[4, 21\], expected float32 \[4, 22\]"):
        ShardDataset(root, "train")[0]
    arrays["joints"] = np.full((4, 22), np.nan, np.float32)
    np.savez(shard, **arrays)
    with pytest.raises(DatasetFormatError, match="non-finite"):
        ShardDataset(root, "train")[0]
    del arrays["residual_mm"]
    np.savez(shard, **arrays)
    with pytest.raises(DatasetFormatError, match="missing arrays"):
        ShardDataset(root, "train")[0]
    for f in (root / "val").glob("*.npz"):
        f.unlink()
    with pytest.raises(DatasetFormatError, match="no shard"):
        ShardDataset(root, "val")


def test_human_only_reading_skips_the_robot_views(synthetic_data):
    ds = ShardDataset(synthetic_data, "val", load_robot=False)
    item = ds[0]
    assert "robot" not in item and item["human"].shape == (224, 224, 3)
    assert "robot" not in ds.shard_arrays(0)
