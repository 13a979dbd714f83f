"""The ctypes mirrors must match the Rust ipc-schemas crate byte for byte.

Runs `cargo run -p teleopd-client --example schema_layouts` (test profile, so
it reuses `cargo test`'s build) and compares sizes, alignments, field names
and offsets (padding fields aside), iceoryx2 type names and joint names.
"""

from __future__ import annotations

import ctypes
import json

import pytest
from conftest import cargo_run

import teleopd_client as tc
from teleopd_client import messages, service, specs


@pytest.fixture(scope="module")
def rust():
    out = cargo_run(
        ["run", "--quiet", "--profile", "test", "-p", "teleopd-client", "--example", "schema_layouts"]
    )
    return json.loads(out)


def test_every_rust_type_is_mirrored(rust):
    rust_names = {t["name"] for t in rust["types"]}
    assert rust_names == set(messages.ALL), "Python mirrors ≠ layouts::all() (+ Name)"


def test_constants(rust):
    assert rust["schema_version"] == tc.SCHEMA_VERSION
    for k, v in rust["constants"].items():
        assert getattr(messages, k) == v, k


@pytest.mark.parametrize("name", sorted(messages.ALL))
def test_layout_matches(rust, name):
    t = next(t for t in rust["types"] if t["name"] == name)
    cls = messages.ALL[name]
    assert ctypes.sizeof(cls) == t["size"], "size"
    assert ctypes.alignment(cls) == t["align"], "alignment"
    assert cls.type_name() == t["type_name"], "iceoryx2 type name"
    py = {f: getattr(cls, f).offset for f, _ in cls._fields_}
    rs = dict(t["fields"])
    for f, off in rs.items():
        assert f in py, f"{name}.{f} missing in Python"
        assert py[f] == off, f"{name}.{f}: Python offset {py[f]} ≠ Rust {off}"
    extra = set(py) - set(rs)
    assert all(f.startswith("_pad") for f in extra), f"{name}: unknown Python fields {extra}"
    # Rust `layouts` lists every field but padding, in declaration order.
    assert [f for f, _ in cls._fields_ if not f.startswith("_pad")] == [f for f, _ in t["fields"]]
    # The fields tile the struct with no implicit padding.
    end = 0
    for f, ty in cls._fields_:
        assert getattr(cls, f).offset == end, f"{name}.{f}: implicit padding before it"
        end += ctypes.sizeof(ty)
    assert end == ctypes.sizeof(cls), f"{name}: implicit tail padding"


def test_service_names(rust):
    s = rust["services"]
    assert service.landmarks("right") == s["landmarks"]
    assert service.wrist_pose("right") == s["wrist_pose"]
    assert service.targets("right", "shadow") == s["targets"]
    assert service.command("right", "shadow") == s["command"]
    assert service.state("right", "shadow") == s["state"]
    assert service.predicted("right", "shadow") == s["predicted"]
    assert service.stage_status("hand-shadow_right") == s["stage_status"]
    assert service.camera_frames("front") == s["camera_frames"]
    assert service.camera_hands("front") == s["camera_hands"]


def test_joint_names(rust):
    for spec, names in rust["joint_names"].items():
        assert specs.state_joint_names(spec) == names["state"], spec
        assert specs.command_joint_names(spec) == names["command"], spec
    assert len(specs.state_joint_names("shadow_right")) == 24
    assert len(specs.state_joint_names("inspire_right")) == 12


def test_views_and_copies():
    m = messages.HandState()
    m.count = 3
    m.hand_spec.bytes[:6] = list(b"shadow")
    for i in range(32):
        m.position[i] = i * 0.5
    v = tc.views.positions(m)
    assert v.shape == (3,) and list(v) == [0.0, 0.5, 1.0]
    v[0] = 7.0  # a view: writes through
    assert m.position[0] == 7.0
    c = tc.views.copy_message(m)
    m.position[0] = 1.0
    assert c.position[0] == 7.0 and c.hand_spec.as_str() == "shadow"
    j = tc.views.joints_copy(m)
    assert set(j) == {"position", "velocity", "effort"} and j["position"][0] == 1.0
    assert m.to_dict()["hand_spec"] == "shadow"
    assert messages.source_id("a") == 0x640C292C
