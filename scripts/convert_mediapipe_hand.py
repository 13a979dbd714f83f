#!/usr/bin/env python3
"""MediaPipe's hand models (PyPI wheel mediapipe==0.10.21) -> ONNX for daemon/hand-landmarker.

Run by scripts/hand-models.sh in .venv-convert (scripts/hand-models-requirements.txt).
Every input and output is checked against scripts/hand-models.sha256:

  convert_mediapipe_hand.py --wheel WHL --sums scripts/hand-models.sha256 --out models/mediapipe
  convert_mediapipe_hand.py ... --record   # (re)write the ONNX lines of the sums file instead

The outputs are written to a temporary folder next to --out and moved in only when
every sha256 matches, so a failed run leaves no half-made model behind.

tflite2onnx 0.4.1 converts the landmark models as they are but fails on the palm
detectors (IndexError in its layout pass): a PReLU slope there is an fp16 constant
of shape [1,1,C] behind a DEQUANTIZE. tflite2onnx pads the PReLU's own slope input
to rank 4 but not that fp16 source, then transposes the rank-3 source NHWC->NCHW.
The patch gives the source the same leading 1; tflite2onnx's fp16 folding then turns
every weight into fp32.
"""
import argparse
import hashlib
import logging
import os
import shutil
import sys
import tempfile
import time
import zipfile

WHEEL_NAME = "mediapipe-0.10.21-cp311-cp311-manylinux_2_28_x86_64.whl"
LICENSE_IN_WHEEL = "mediapipe-0.10.21.dist-info/LICENSE"
HANDEDNESS_IN_WHEEL = "mediapipe/modules/hand_landmark/handedness.txt"
# (ONNX file written, tflite file in the wheel); lite/full = model_complexity 0/1.
MODELS = [
    ("palm_detection_lite.onnx", "mediapipe/modules/palm_detection/palm_detection_lite.tflite"),
    ("palm_detection_full.onnx", "mediapipe/modules/palm_detection/palm_detection_full.tflite"),
    ("hand_landmark_lite.onnx", "mediapipe/modules/hand_landmark/hand_landmark_lite.tflite"),
    ("hand_landmark_full.onnx", "mediapipe/modules/hand_landmark/hand_landmark_full.tflite"),
]


class SetupError(Exception):
    """A step of the model set-up failed; the message names the file and what was wrong."""


def sha256_of(data):
    return hashlib.sha256(data).hexdigest()


def read_sums(path):
    """Lines `SHA256  NAME` (sha256sum's format); `#` starts a comment."""
    sums = {}
    try:
        with open(path, encoding="utf-8") as f:
            for n, line in enumerate(f, 1):
                line = line.strip()
                if not line or line.startswith("#"):
                    continue
                parts = line.split()
                if len(parts) != 2 or len(parts[0]) != 64:
                    raise SetupError(f"{path}:{n}: expected 'SHA256  NAME', found {line!r}")
                sums[parts[1]] = parts[0].lower()
    except OSError as e:
        raise SetupError(f"cannot read {path}: {e}") from e
    return sums


def check_sha(sums, name, data, where):
    want = sums.get(name)
    if want is None:
        raise SetupError(f"{name}: no sha256 for it in the sums file")
    found = sha256_of(data)
    if found != want:
        raise SetupError(f"sha256 mismatch: {where}: expected {want}, found {found}")


def patch_tflite2onnx():
    import tflite
    from tflite2onnx.op import activation

    original = activation.Activation.parse
    if getattr(original, "_teleopd_patched", False):
        return

    def parse(self):
        original(self)
        opcode = self.model.OperatorCodes(self.tflite.OpcodeIndex()).BuiltinCode()
        if opcode != tflite.BuiltinOperator.PRELU:
            return
        slope = self.inputs[1]
        for dequantize in slope.producers:
            for src in dequantize.inputs:
                if len(src.shape) == len(slope.shape) - 1:
                    src.shape.insert(0, 1)

    parse._teleopd_patched = True
    activation.Activation.parse = parse


def split_prelu(model):
    """PRelu(x, a) -> Relu(x) + Min(x, 0) * a: the same value bit for bit (x + 0
    for x >= 0, 0 + a*x below), but ONNX Runtime's CPU provider runs PRelu
    slowly and reorders the layout around each one; measured on the palm
    detectors, 16.1 -> 11.8 ms (lite) and 19.5 -> 13.7 ms (full) per run
    (docs/BENCHMARKS.md). The landmark models have no PRelu."""
    import onnx
    from onnx import helper, numpy_helper
    import numpy as np

    graph = model.graph
    if not any(n.op_type == "PRelu" for n in graph.node):
        return
    zero = "teleopd_prelu_zero"
    graph.initializer.append(numpy_helper.from_array(np.zeros((), np.float32), zero))
    nodes = []
    for i, n in enumerate(graph.node):
        if n.op_type != "PRelu":
            nodes.append(n)
            continue
        x, a = n.input
        (y,) = n.output
        base = n.name or f"prelu_{i}"
        pos, neg, scaled = f"{base}_pos", f"{base}_neg", f"{base}_scaled"
        nodes += [
            helper.make_node("Relu", [x], [pos], name=pos),
            helper.make_node("Min", [x, zero], [neg], name=neg),
            helper.make_node("Mul", [neg, a], [scaled], name=scaled),
            helper.make_node("Add", [pos, scaled], [y], name=base),
        ]
    del graph.node[:]
    graph.node.extend(nodes)
    onnx.checker.check_model(model)


def canonical_onnx(path):
    """tflite2onnx emits initializers and value_info in set-iteration order, which
    changes from run to run; sorted by name, the same input gives the same bytes.
    PRelu nodes are split first (split_prelu)."""
    import onnx

    model = onnx.load(path)
    split_prelu(model)
    for field in (model.graph.initializer, model.graph.value_info):
        items = sorted(field, key=lambda t: t.name)
        del field[:]
        field.extend(items)
    return model.SerializeToString(deterministic=True)


def convert(tflite_bytes, work, stem):
    import tflite2onnx

    src = os.path.join(work, stem + ".tflite")
    dst = os.path.join(work, stem + ".raw.onnx")
    with open(src, "wb") as f:
        f.write(tflite_bytes)
    try:
        tflite2onnx.convert(src, dst)
    except Exception as e:  # tflite2onnx raises bare exceptions of many kinds
        raise SetupError(f"tflite2onnx failed on {stem}.tflite: {type(e).__name__}: {e}") from e
    data = canonical_onnx(dst)
    os.remove(src)
    os.remove(dst)
    return data


def notice(wheel_sha, sums, license_text):
    import onnx
    import tflite2onnx

    rows = "\n".join(
        f"  {onnx_name:<26} <- {tfl}\n  {'':<26}    sha256 {sums[tfl]}" for onnx_name, tfl in MODELS
    )
    return f"""MediaPipe hand models, converted to ONNX for teleopd
====================================================

The files in this folder were made by teleopd's scripts/hand-models.sh
(scripts/convert_mediapipe_hand.py) from the PyPI wheel

  {WHEEL_NAME}
  sha256 {wheel_sha}

of MediaPipe 0.10.21 (github.com/google-ai-edge/mediapipe, by The MediaPipe
Authors), licensed under the Apache License, Version 2.0. That wheel's licence
file is reproduced in full below.

What comes from where:
{rows}
  {'handedness.txt':<26} <- {HANDEDNESS_IN_WHEEL} (copied unchanged)

Changes (Apache-2.0 section 4(b)): each .tflite model was converted to ONNX
(opset 11) with tflite2onnx {tflite2onnx.__version__} and onnx {onnx.__version__}, patched so that
the palm detectors' fp16 PReLU slopes convert. In the conversion the fp16
weights became fp32, the input layout became NCHW (1x3xHxW, RGB in [0,1])
instead of NHWC, each PRelu node was split into Relu(x) + Min(x, 0) * slope
(the same values, faster on ONNX Runtime), and the graph's initializers and
value_info were sorted by name so that the bytes are reproducible. The networks and their weights are
otherwise those of the original models; their outputs agree with the tflite
models to float rounding.

------------------------------------------------------------------------------
{LICENSE_IN_WHEEL}:
------------------------------------------------------------------------------
{license_text}"""


def run(args):
    sums = read_sums(args.sums)
    try:
        with open(args.wheel, "rb") as f:
            wheel_bytes = f.read()
    except OSError as e:
        raise SetupError(f"cannot read the mediapipe wheel {args.wheel}: {e}") from e
    check_sha(sums, WHEEL_NAME, wheel_bytes, args.wheel)
    with zipfile.ZipFile(args.wheel) as wheel:
        def member(name):
            try:
                data = wheel.read(name)
            except KeyError as e:
                raise SetupError(f"{args.wheel}: has no {name}") from e
            return data

        tflites = {}
        for _, tfl in MODELS:
            tflites[tfl] = member(tfl)
            check_sha(sums, tfl, tflites[tfl], f"{tfl} in {args.wheel}")
        handedness = member(HANDEDNESS_IN_WHEEL)
        check_sha(sums, HANDEDNESS_IN_WHEEL, handedness, f"{HANDEDNESS_IN_WHEEL} in {args.wheel}")
        license_text = member(LICENSE_IN_WHEEL).decode("utf-8")

    if not args.verbose:
        # tflite2onnx warns about every fp16 tensor and empty tensor; both are expected.
        logging.getLogger("tflite2onnx").setLevel(logging.ERROR)
    patch_tflite2onnx()

    out = os.path.abspath(args.out)
    os.makedirs(os.path.dirname(out), exist_ok=True)
    work = tempfile.mkdtemp(prefix=".hand-models.", dir=os.path.dirname(out))
    try:
        outputs = {}
        for onnx_name, tfl in MODELS:
            t0 = time.perf_counter()
            outputs[onnx_name] = convert(tflites[tfl], work, os.path.splitext(onnx_name)[0])
            print(f"  {onnx_name}: {len(outputs[onnx_name])} B in {time.perf_counter() - t0:.2f} s")
        if args.record:
            record_sums(args.sums, {n: sha256_of(d) for n, d in outputs.items()})
            sums = read_sums(args.sums)
        for onnx_name, tfl in MODELS:
            check_sha(sums, onnx_name, outputs[onnx_name],
                      f"{onnx_name} converted from {tfl} (tflite2onnx output changed: "
                      "check .venv-convert against scripts/hand-models-requirements.txt)")
        outputs["handedness.txt"] = handedness
        outputs["NOTICE"] = notice(sums[WHEEL_NAME], sums, license_text).encode("utf-8")
        for name, data in outputs.items():
            with open(os.path.join(work, name), "wb") as f:
                f.write(data)
        os.makedirs(out, exist_ok=True)
        for name in outputs:
            os.replace(os.path.join(work, name), os.path.join(out, name))
    finally:
        shutil.rmtree(work, ignore_errors=True)


def record_sums(path, onnx_sums):
    """Rewrites the ONNX lines of the sums file (the rest stays as it is)."""
    with open(path, encoding="utf-8") as f:
        lines = [line for line in f.read().splitlines()
                 if not (line.split() and line.split()[-1] in onnx_sums)]
    lines += [f"{sha}  {name}" for name, sha in onnx_sums.items()]
    with open(path, "w", encoding="utf-8") as f:
        f.write("\n".join(lines) + "\n")
    print(f"  recorded the ONNX sha256 in {path}")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--wheel", required=True, help=f"path of {WHEEL_NAME}")
    ap.add_argument("--sums", required=True, help="scripts/hand-models.sha256")
    ap.add_argument("--out", required=True, help="output folder (models/mediapipe)")
    ap.add_argument("--record", action="store_true",
                    help="write the ONNX sha256 into --sums instead of checking them")
    ap.add_argument("--verbose", action="store_true", help="show tflite2onnx's warnings")
    args = ap.parse_args()
    try:
        run(args)
    except SetupError as e:
        print(f"hand-models: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
