"""Export: python -m transdexnet.export RUN/ckpt.pt --out model.onnx [--int8] [--data DIR]

The inference branch (human; the robot branch for OnlyRobot) as one ONNX file: input `image` f32
[B,3,224,224], RGB in [0,1] (u8 / 255, NCHW; the mean/std normalisation is inside the graph), output
`joints` f32 [B,22] radians in the order of the metadata's joint_names. Dynamic batch. The file is
checked against PyTorch with ONNX Runtime on random and on dataset-like images (atol 1e-4) before the
command succeeds. --int8: also writes MODEL.int8.onnx (dynamic per-channel int8 weights) and reports
its error against the fp32 model on the same images.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import logging
import sys
import warnings
from pathlib import Path

import numpy as np
import torch

from . import __version__
from .model import InferenceBranch, ModelConfig, build, inference_parameters, load_config
from .spec import load_joint_table

INPUT = "image"
OUTPUT = "joints"
INPUT_CONVENTION = "RGB float32 NCHW [B,3,224,224] in [0,1] = u8/255; normalisation (ImageNet mean/std) inside the graph"
ATOL = 1e-4


class ExportError(RuntimeError):
    pass


def load_checkpoint(path: Path) -> tuple[torch.nn.Module, dict]:
    ck = torch.load(path, map_location="cpu", weights_only=False)
    cfg = ModelConfig(**ck["config"])
    net = build(cfg)
    net.load_state_dict(ck["model"])
    return net.eval(), ck


def weights_digest(module: torch.nn.Module) -> str:
    h = hashlib.sha256()
    for name, tensor in sorted(module.state_dict().items()):
        h.update(name.encode())
        h.update(tensor.detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()[:16]


def export_onnx(net, path: Path, metadata: dict[str, str]) -> None:
    import onnx

    branch = InferenceBranch(net).eval()
    size = net.cfg.image_size
    example = (torch.rand(2, 3, size, size, generator=torch.Generator().manual_seed(0)),)
    # The exporter logs missing torchvision/triton kernels, which this network does not use.
    logging.getLogger("torch.onnx").setLevel(logging.ERROR)
    logging.getLogger("torch.utils.flop_counter").setLevel(logging.ERROR)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        program = torch.onnx.export(
            branch,
            example,
            dynamo=True,
            input_names=[INPUT],
            output_names=[OUTPUT],
            dynamic_shapes={"image": {0: torch.export.Dim("batch", min=1, max=1024)}},
            external_data=False,
            verbose=False,
        )
    # One file: the full model's 648 MB stay well under protobuf's 2 GB limit.
    program.save(str(path), external_data=False)
    model = onnx.load(str(path))
    del model.metadata_props[:]
    for k, v in metadata.items():
        entry = model.metadata_props.add()
        entry.key, entry.value = k, v
    model.doc_string = "TransDexNet inference branch (teleopd): hand image -> 22 Shadow joint angles (rad)"
    onnx.checker.check_model(model)
    onnx.save(model, str(path))


def sample_inputs(size: int, data: Path | None, seed: int = 0) -> dict[str, np.ndarray]:
    """Random images at batch 1 and 3, plus real(-ish) ones: dataset test images when --data is given,
    else smooth image-like patterns (not noise)."""
    rng = np.random.default_rng(seed)
    inputs = {
        "random_b1": rng.random((1, 3, size, size), dtype=np.float32),
        "random_b3": rng.random((3, 3, size, size), dtype=np.float32),
    }
    if data is not None:
        from .data import ShardDataset

        ds = ShardDataset(data, "test", load_robot=False)
        imgs = np.stack([ds[i]["human"].numpy() for i in range(min(4, len(ds)))])
        inputs["dataset"] = (imgs.transpose(0, 3, 1, 2).astype(np.float32) / 255.0).copy()
    else:
        yy, xx = np.mgrid[0:size, 0:size] / size
        img = np.stack([0.5 + 0.4 * np.sin(6 * xx + 2 * yy), 0.4 + 0.3 * np.cos(5 * yy), 0.3 + 0.2 * xx])
        inputs["pattern"] = img[None].astype(np.float32)
    return inputs


def ort_session(path: Path, threads: int = 1):
    import onnxruntime as ort

    opts = ort.SessionOptions()
    opts.intra_op_num_threads = threads
    opts.inter_op_num_threads = 1
    return ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])


def verify(net, path: Path, inputs: dict[str, np.ndarray]) -> dict[str, float]:
    """Max abs difference ORT vs PyTorch per input set; raises ExportError beyond ATOL."""
    sess = ort_session(path)
    branch = InferenceBranch(net).eval()
    diffs = {}
    for name, x in inputs.items():
        with torch.no_grad():
            want = branch(torch.from_numpy(x)).numpy()
        got = sess.run([OUTPUT], {INPUT: x})[0]
        if got.shape != want.shape:
            raise ExportError(f"{path}: output shape {got.shape} for input {name}, PyTorch gives {want.shape}")
        diffs[name] = float(np.abs(got - want).max())
        if not diffs[name] <= ATOL:
            raise ExportError(f"{path}: ONNX Runtime differs from PyTorch by {diffs[name]:.3g} > {ATOL} on {name}")
    return diffs


def quantize_int8(src: Path, dst: Path, inputs: dict[str, np.ndarray]) -> dict[str, float]:
    from onnxruntime.quantization import QuantType, quantize_dynamic

    quantize_dynamic(str(src), str(dst), weight_type=QuantType.QInt8, per_channel=True)
    fp32, int8 = ort_session(src), ort_session(dst)
    err = {}
    for name, x in inputs.items():
        a = fp32.run([OUTPUT], {INPUT: x})[0]
        b = int8.run([OUTPUT], {INPUT: x})[0]
        err[f"{name}_max_abs_rad"] = float(np.abs(a - b).max())
        err[f"{name}_mean_abs_rad"] = float(np.abs(a - b).mean())
    return err


def export(ckpt: Path, out: Path, int8: bool = False, data: Path | None = None) -> dict:
    net, ck = load_checkpoint(ckpt)
    joints = load_joint_table()
    if ck.get("joint_names", list(joints.names)) != list(joints.names):
        raise ExportError(f"{ckpt}: trained for joints {ck['joint_names']}, the hand spec has {list(joints.names)}")
    return export_net(net, out, int8, data, epoch=str(ck.get("epoch", "")))


def export_random(cfg: ModelConfig, out: Path, seed: int = 0, int8: bool = False) -> dict:
    """The inference branch of `cfg` with its seeded random initial weights: a model with the real
    graph, size and contract for speed benchmarks (scripts/bench-models.sh), no hand model. Its
    metadata says so (transdexnet.weights)."""
    torch.manual_seed(seed)
    net = build(cfg).eval()
    return export_net(net, out, int8, None, epoch="0",
                      weights=f"random initialisation, torch seed {seed}: for speed benchmarks only, not trained")


def export_net(net, out: Path, int8: bool = False, data: Path | None = None, epoch: str = "",
               weights: str | None = None) -> dict:
    joints = load_joint_table()
    cfg = net.cfg
    metadata = {
        "transdexnet.joint_names": ",".join(joints.names),
        "transdexnet.joint_order": "Shadow hand-specs/shadow_right.toml order without the wrist (WRJ2, WRJ1 fixed)",
        "transdexnet.units": "rad",
        "transdexnet.input": INPUT_CONVENTION,
        "transdexnet.input_domain": net.inference_domain,
        "transdexnet.output": f"{OUTPUT}: float32 [B,{cfg.n_joints}] joint angles",
        "transdexnet.config": json.dumps(cfg.to_dict(), sort_keys=True),
        "transdexnet.version": __version__,
        "transdexnet.weights_sha256_16": weights_digest(net),
        "transdexnet.epoch": epoch,
        "transdexnet.parameters": str(inference_parameters(net)),
    }
    if weights is not None:
        metadata["transdexnet.weights"] = weights
    out.parent.mkdir(parents=True, exist_ok=True)
    export_onnx(net, out, metadata)
    inputs = sample_inputs(cfg.image_size, data)
    report = {"model": str(out), "bytes": out.stat().st_size, "max_abs_diff_vs_torch": verify(net, out, inputs),
              "atol": ATOL, "metadata": metadata}
    if int8:
        q = out.with_suffix(".int8.onnx")
        report["int8"] = {"model": str(q), "bytes": None, "error_vs_fp32": quantize_int8(out, q, inputs)}
        report["int8"]["bytes"] = q.stat().st_size
    out.with_suffix(".export.json").write_text(json.dumps(report, indent=1) + "\n")
    return report


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m transdexnet.export", description=__doc__.splitlines()[0])
    p.add_argument("checkpoint", type=Path, nargs="?", help="RUN/ckpt.pt (or --random-init)")
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--int8", action="store_true", help="also write OUT.int8.onnx (dynamic per-channel int8)")
    p.add_argument("--data", type=Path, help="dataset directory: verify on its test images too")
    p.add_argument("--random-init", metavar="CONFIG",
                   help="no checkpoint: export CONFIG (tiny, light, full or a JSON file) with seeded random "
                   "weights, for speed benchmarks")
    p.add_argument("--seed", type=int, default=0, help="torch seed of --random-init's weights")
    args = p.parse_args(argv)
    if (args.checkpoint is None) == (args.random_init is None):
        p.error("give a checkpoint or --random-init CONFIG, not both")
    try:
        if args.random_init is not None:
            try:
                cfg = load_config(args.random_init)
            except ValueError as e:
                raise ExportError(str(e)) from e
            report = export_random(cfg, args.out, args.seed, args.int8)
        else:
            report = export(args.checkpoint, args.out, args.int8, args.data)
    except ExportError as e:
        print(f"export failed: {e}", file=sys.stderr)
        return 1
    print(json.dumps({k: v for k, v in report.items() if k != "metadata"}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
