"""Shared fixtures of the transdexnet tests: CPU, one thread (a busy 2-core machine crawls with more),
tiny config only, synthetic data written by transdexnet.data.write_synthetic."""

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import pytest  # noqa: E402
import torch  # noqa: E402

torch.set_num_threads(1)


@pytest.fixture(scope="session")
def synthetic_data(tmp_path_factory):
    from transdexnet.data import write_synthetic

    return write_synthetic(tmp_path_factory.mktemp("data"), n=32, seed=3)


@pytest.fixture(scope="session")
def trained_run(tmp_path_factory, synthetic_data):
    """A tiny model trained for 24 steps; returns (run dir, train result)."""
    from transdexnet.train import parse_args, train

    out = tmp_path_factory.mktemp("run")
    args = parse_args(["--config", "tiny", "--data", str(synthetic_data), "--out", str(out), "--epochs", "6",
                       "--batch-size", "8", "--lr", "1e-3", "--seed", "0", "--no-progress", "--max-steps", "24"])
    return out, train(args)


@pytest.fixture(scope="session")
def exported(tmp_path_factory, trained_run, synthetic_data):
    from transdexnet.export import export

    run, _ = trained_run
    out = tmp_path_factory.mktemp("onnx") / "tiny.onnx"
    return out, export(run / "ckpt.pt", out, int8=True, data=synthetic_data)
