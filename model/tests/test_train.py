import csv

import numpy as np
import torch

from transdexnet.data import ShardDataset, images_to_input, write_synthetic
from transdexnet.export import load_checkpoint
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
    data = write_synthetic(tmp_path / "d", 4, seed=2)
    for f in (data / "val").glob("*.npz"):
        f.unlink()
    result = train(parse_args(["--config", "tiny", "--variant", "only-human", "--data", str(data), "--out",
                               str(tmp_path / "r"), "--epochs", "1", "--batch-size", "4", "--no-progress"]))
    assert result["steps"] == 1
    row = next(csv.DictReader(open(tmp_path / "r" / "log.csv")))
    assert row["val_mae_rad"] == "" and float(row["train_joint_human"]) > 0


def mae_over_mean_predictor(run, data, split: str) -> float:
    """The run's mean absolute joint error on a split, over that of predicting every joint's mean
    training label: 1 for a model that learnt only the label mean, 0 for a perfect one."""
    net, _ = load_checkpoint(run / "ckpt.pt")
    train_set = ShardDataset(data, "train", load_robot=False)
    mean = torch.stack([train_set[i]["joints"] for i in range(len(train_set))]).mean(0)
    ds = ShardDataset(data, split, load_robot=False)
    images = images_to_input(torch.stack([ds[i]["human"] for i in range(len(ds))]))
    truth = torch.stack([ds[i]["joints"] for i in range(len(ds))])
    with torch.no_grad():
        pred = net.branch("human", images)[0]
    return float((pred - truth).abs().mean() / (mean - truth).abs().mean())


def test_tiny_training_learns_each_joint_not_the_label_mean(tmp_path):
    """A falling loss does not show that a model reads the image: one that learns each joint's mean
    label cuts the loss as much (on the old synthetic images tiny did only that: ratio 1.0). Here the
    trained model's error must be well under the mean predictor's, on its training images and on
    held-out ones, and the same run with lr 0 (its initial weights) must not be."""
    data = write_synthetic(tmp_path / "d", 96, seed=4)
    # --query-init-std 1: with the model's 0.02 the decoder needs 600-900 steps to leave its
    # plateau, over a minute here; from N(0, 1) 400 steps reach a ratio of 0.2-0.3 (seeds 0-2;
    # docs/TRANSDEXNET.md, "Tests").
    common = ["--config", "tiny", "--variant", "only-human", "--data", str(data), "--batch-size", "8",
              "--seed", "0", "--threads", "1", "--no-progress", "--query-init-std", "1", "--epochs", "40"]
    train(parse_args(common + ["--out", str(tmp_path / "trained"), "--lr", "1e-3", "--max-steps", "400"]))
    train(parse_args(common + ["--out", str(tmp_path / "lr0"), "--lr", "0", "--max-steps", "1"]))
    ratios = {(run, split): mae_over_mean_predictor(tmp_path / run, data, split)
              for run in ("trained", "lr0") for split in ("train", "val")}
    assert ratios["trained", "train"] < 0.5, ratios
    # Not only memorised: held-out images (their own sources) are read too.
    assert ratios["trained", "val"] < 0.6, ratios
    assert ratios["lr0", "train"] > 0.9 and ratios["lr0", "val"] > 0.9, ratios
