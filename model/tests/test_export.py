import json

import numpy as np
import onnx
import pytest
import torch

from transdexnet import bench
from transdexnet.export import (
    ATOL,
    INPUT,
    OUTPUT,
    ExportError,
    load_checkpoint,
    main,
    ort_session,
    verify,
    weights_digest,
)
from transdexnet.model import CONFIGS, InferenceBranch, build
from transdexnet.spec import load_joint_table


def test_export_matches_pytorch_at_batch_1_and_3(exported, trained_run):
    path, report = exported
    run, _ = trained_run
    net, _ = load_checkpoint(run / "ckpt.pt")
    sess = ort_session(path)
    (inp,), (out,) = sess.get_inputs(), sess.get_outputs()
    assert (inp.name, inp.type, out.name, out.type) == (INPUT, "tensor(float)", OUTPUT, "tensor(float)")
    assert isinstance(inp.shape[0], str) and inp.shape[1:] == [3, 224, 224]  # dynamic batch
    assert out.shape[1] == 22
    rng = np.random.default_rng(11)
    for batch in (1, 3):
        x = rng.random((batch, 3, 224, 224), dtype=np.float32)
        got = sess.run([OUTPUT], {INPUT: x})[0]
        with torch.no_grad():
            want = InferenceBranch(net)(torch.from_numpy(x)).numpy()
        assert got.shape == (batch, 22)
        assert np.abs(got - want).max() <= ATOL
    assert set(report["max_abs_diff_vs_torch"]) == {"random_b1", "random_b3", "dataset"}
    assert max(report["max_abs_diff_vs_torch"].values()) <= ATOL


def test_export_metadata(exported):
    path, _ = exported
    meta = {p.key: p.value for p in onnx.load(str(path)).metadata_props}
    assert meta["transdexnet.joint_names"].split(",") == list(load_joint_table().names)
    assert meta["transdexnet.units"] == "rad"
    assert meta["transdexnet.input_domain"] == "human"
    assert "[0,1]" in meta["transdexnet.input"] and "u8/255" in meta["transdexnet.input"]
    assert json.loads(meta["transdexnet.config"])["name"] == "tiny"
    assert meta["transdexnet.version"] and len(meta["transdexnet.weights_sha256_16"]) == 16
    assert (path.with_suffix(".export.json")).is_file()


def test_int8_error_is_measured(exported):
    path, report = exported
    q = report["int8"]
    assert q["bytes"] < path.stat().st_size
    errs = q["error_vs_fp32"]
    # Quantisation changes the output (the error is real, not zero) and stays bounded on this small net.
    assert 0 < errs["dataset_mean_abs_rad"] < 0.2
    sess = ort_session(q["model"])
    assert sess.run([OUTPUT], {INPUT: np.zeros((2, 3, 224, 224), np.float32)})[0].shape == (2, 22)


def test_verify_refuses_a_model_that_differs(exported, trained_run):
    path, _ = exported
    run, _ = trained_run
    net, _ = load_checkpoint(run / "ckpt.pt")
    with torch.no_grad():
        net.head.fc.bias += 0.01  # PyTorch side moved: the ONNX file no longer matches
    with pytest.raises(ExportError, match="differs from PyTorch"):
        verify(net, path, {"x": np.zeros((1, 3, 224, 224), np.float32)})


def test_only_robot_exports_and_evaluates_its_robot_branch(tmp_path, synthetic_data):
    """OnlyRobot (the paper's reference) has no human branch: it is exported on robot images and
    evaluated on robot view 0."""
    from transdexnet.data import ShardDataset
    from transdexnet.evaluate import predict_onnx
    from transdexnet.export import export
    from transdexnet.train import parse_args, train

    run = tmp_path / "run"
    train(parse_args(["--config", "tiny", "--variant", "only-robot", "--data", str(synthetic_data), "--out", str(run),
                      "--epochs", "1", "--max-steps", "2", "--batch-size", "8", "--no-progress"]))
    path = tmp_path / "robot.onnx"
    report = export(run / "ckpt.pt", path, data=synthetic_data)
    assert report["metadata"]["transdexnet.input_domain"] == "robot"
    net, _ = load_checkpoint(run / "ckpt.pt")
    ds = ShardDataset(synthetic_data, "test", load_robot=False)
    pred, meta = predict_onnx(path, ds)
    views = np.stack([ShardDataset(synthetic_data, "test")[i]["robot"][0].numpy() for i in range(len(ds))])
    with torch.no_grad():
        want = net.branch("robot", torch.from_numpy(views).permute(0, 3, 1, 2).float() / 255)[0].numpy()
    assert np.abs(pred - want).max() <= ATOL


def test_random_init_export_for_benchmarks_and_its_timing(tmp_path, capsys):
    """`export --random-init`: seeded untrained weights with the real contract, labelled as untrained;
    `transdexnet.bench` times it."""
    path = tmp_path / "bench" / "tiny.onnx"
    assert main(["--random-init", "tiny", "--seed", "3", "--out", str(path)]) == 0
    meta = {p.key: p.value for p in onnx.load(str(path)).metadata_props}
    assert meta["transdexnet.joint_names"].split(",") == list(load_joint_table().names)
    assert meta["transdexnet.units"] == "rad" and meta["transdexnet.epoch"] == "0"
    assert "random initialisation, torch seed 3" in meta["transdexnet.weights"]
    assert json.loads(meta["transdexnet.config"])["name"] == "tiny"
    torch.manual_seed(3)
    assert meta["transdexnet.weights_sha256_16"] == weights_digest(build(CONFIGS["tiny"]))  # the seed's weights
    report = json.loads(path.with_suffix(".export.json").read_text())
    assert max(report["max_abs_diff_vs_torch"].values()) <= ATOL
    out = tmp_path / "bench.json"
    assert bench.main([str(path), "--threads", "1", "--runs", "3", "--repeats", "2", "--json", str(out)]) == 0
    (row,) = json.loads(out.read_text())
    assert row["threads"] == 1 and row["runs"] == 6 and len(row["block_medians_ms"]) == 2
    assert 0 < row["min_ms"] <= row["median_ms"] and row["bytes"] == path.stat().st_size
    assert "tiny.onnx" in capsys.readouterr().out
    # A checkpoint and --random-init together, or neither, is a usage error; a bad config is named.
    for argv in ([str(path), "--random-init", "tiny", "--out", str(path)], ["--out", str(path)]):
        with pytest.raises(SystemExit):
            main(argv)
    assert main(["--random-init", "huge", "--out", str(path)]) == 1
    assert "neither one of" in capsys.readouterr().err
