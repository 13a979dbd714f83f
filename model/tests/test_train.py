import csv

import numpy as np
import torch

from transdexnet.train import parse_args, train


def test_tiny_training_loss_falls_by_more_than_half(trained_run):
    run, result = trained_run
    losses = result["step_losses"]
    assert result["steps"] == 24 == len(losses)
    first, last = np.mean(losses[:2]), np.mean(losses[-5:])
    assert last < 0.5 * first, (first, last)
    rows = list(csv.DictReader(open(run / "log.csv")))
    assert [int(r["epoch"]) for r in rows] == list(range(1, 7))
    assert float(rows[-1]["val_mae_rad"]) < float(rows[0]["val_mae_rad"])
    assert (run / "loss.png").stat().st_size > 1000
    assert (run / "ckpt.pt").is_file()


def test_resume_continues_exactly(tmp_path, synthetic_data):
    """Two epochs + --resume for a third give the same weights as three epochs in one go."""
    common = ["--config", "tiny", "--data", str(synthetic_data), "--batch-size", "16", "--lr", "1e-3",
              "--seed", "1", "--no-progress", "--variant", "post-align-nonshared"]
    train(parse_args(common + ["--out", str(tmp_path / "a"), "--epochs", "3"]))
    train(parse_args(common + ["--out", str(tmp_path / "b"), "--epochs", "2"]))
    train(parse_args(common + ["--out", str(tmp_path / "b"), "--epochs", "3", "--resume"]))
    a = torch.load(tmp_path / "a" / "ckpt.pt", weights_only=False)
    b = torch.load(tmp_path / "b" / "ckpt.pt", weights_only=False)
    assert a["epoch"] == b["epoch"] == 3 and a["step"] == b["step"] == 6
    for k in a["model"]:
        assert torch.equal(a["model"][k], b["model"][k]), k
    assert len(list(csv.DictReader(open(tmp_path / "b" / "log.csv")))) == 3


def test_trains_without_a_validation_split(tmp_path):
    from transdexnet.data import write_synthetic

    data = write_synthetic(tmp_path / "d", 4, seed=2)
    for f in (data / "val").glob("*.npz"):
        f.unlink()
    result = train(parse_args(["--config", "tiny", "--variant", "only-human", "--data", str(data), "--out",
                               str(tmp_path / "r"), "--epochs", "1", "--batch-size", "4", "--no-progress"]))
    assert result["steps"] == 1
    row = next(csv.DictReader(open(tmp_path / "r" / "log.csv")))
    assert row["val_mae_rad"] == "" and float(row["train_joint_human"]) > 0
