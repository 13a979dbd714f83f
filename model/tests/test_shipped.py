"""The shipped tiny model (model/shipped/, made by scripts/train-shipped-model.sh):
its bytes are the recorded ones, its metadata names the spec's joints in the spec's
order, and it runs in ONNX Runtime with the documented contract."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import onnx
import onnxruntime as ort

from transdexnet.spec import load_joint_table

SHIPPED = Path(__file__).resolve().parents[1] / "shipped"
MODEL = SHIPPED / "transdexnet-tiny.onnx"


def test_bytes_are_the_recorded_ones():
    want = (SHIPPED / "transdexnet-tiny.onnx.sha256").read_text().split()[0]
    assert hashlib.sha256(MODEL.read_bytes()).hexdigest() == want


def test_metadata_names_the_specs_joints_in_order():
    meta = {p.key: p.value for p in onnx.load(str(MODEL)).metadata_props}
    names = meta["transdexnet.joint_names"].split(",")
    assert names == list(load_joint_table().names)
    assert len(names) == 22


def test_runs_with_the_documented_contract():
    so = ort.SessionOptions()
    so.intra_op_num_threads = 1
    s = ort.InferenceSession(str(MODEL), so, providers=["CPUExecutionProvider"])
    (inp,) = s.get_inputs()
    assert inp.name == "image" and inp.shape[1:] == [3, 224, 224]
    rng = np.random.default_rng(0)
    x = rng.random((2, 3, 224, 224), dtype=np.float32)
    (y,) = s.run(None, {"image": x})
    assert y.shape == (2, 22) and np.isfinite(y).all()
