"""Tests for xrobotoolkit_bridge.py (run: python3 -m pytest clients/bridges)."""

from __future__ import annotations

import json
import math
import struct
import sys
import types
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
import xrobotoolkit_bridge as bridge  # noqa: E402


def fake_sdk(left_state, right_state, left_active=1, right_active=1, timestamps=(123,)):
    """Stand-in for the xrobotoolkit_sdk extension module (same function names)."""
    calls = []
    ts = list(timestamps)
    mod = types.ModuleType("xrobotoolkit_sdk")
    mod.init = lambda: calls.append("init")
    mod.close = lambda: calls.append("close")
    mod.get_left_hand_tracking_state = lambda: left_state
    mod.get_right_hand_tracking_state = lambda: right_state
    mod.get_left_hand_is_active = lambda: left_active
    mod.get_right_hand_is_active = lambda: right_active
    mod.get_time_stamp_ns = lambda: ts.pop(0) if len(ts) > 1 else ts[0]
    mod.calls = calls
    return mod


def sdk_bridge(monkeypatch, sdk, binary=False):
    monkeypatch.setitem(sys.modules, "xrobotoolkit_sdk", sdk)
    return bridge.Bridge(bridge.SdkSource(), "pico-xrt", binary=binary)


def test_sdk_frame_encodes_json(monkeypatch):
    left = bridge.synthetic_hand("left", 0.3)
    # Before any data the binding returns 26 x 7 zeros: not a valid hand.
    right = [[0.0] * 7 for _ in range(26)]
    sdk = fake_sdk(left, right, left_active=1, right_active=1, timestamps=(1757412672621746176,))
    b = sdk_bridge(monkeypatch, sdk)
    datagram = b.step()
    assert sdk.calls == ["init"]
    assert len(datagram) < bridge.MAX_DATAGRAM
    msg = json.loads(datagram)
    assert msg["version"] == 1
    assert msg["source"] == "pico-xrt"
    assert msg["sequence"] == 0
    assert msg["timestamp_ns"] == 1757412672621746176
    assert isinstance(msg["send_time_ns"], int)
    assert [h["side"] for h in msg["hands"]] == ["left", "right"]
    lh, rh = msg["hands"]
    assert lh["active"] is True and rh["active"] is False
    assert lh["status"] == 0
    assert len(lh["joints"]) == 26 and all(len(j) == 7 for j in lh["joints"])
    for got, want in zip(lh["joints"], left):
        assert got == pytest.approx(want, abs=1e-6)
    assert rh["joints"] == [[0.0] * 7] * 26
    b.source.close()
    assert sdk.calls == ["init", "close"]


def test_unchanged_timestamp_is_not_resent(monkeypatch):
    hand = bridge.synthetic_hand("right", 0.0)
    sdk = fake_sdk(hand, hand, timestamps=(0, 10, 10, 20))
    b = sdk_bridge(monkeypatch, sdk)
    assert b.step() is None  # timestamp 0: no data yet
    first = json.loads(b.step())
    assert b.step() is None  # same headset frame
    second = json.loads(b.step())
    assert (first["sequence"], second["sequence"]) == (0, 1)
    assert (first["timestamp_ns"], second["timestamp_ns"]) == (10, 20)


def test_non_finite_or_malformed_hand_becomes_inactive(monkeypatch):
    bad = bridge.synthetic_hand("left", 0.0)
    bad[4] = [float("nan")] + bad[4][1:]
    short = bridge.synthetic_hand("right", 0.0)[:21]
    b = sdk_bridge(monkeypatch, fake_sdk(bad, short))
    msg = json.loads(b.step())  # would raise on NaN (allow_nan=False)
    assert [h["active"] for h in msg["hands"]] == [False, False]
    assert all(len(h["joints"]) == 26 for h in msg["hands"])


def test_binary_layout(monkeypatch):
    left = bridge.synthetic_hand("left", 1.0)
    right = bridge.synthetic_hand("right", 1.0)
    b = sdk_bridge(monkeypatch, fake_sdk(left, right, right_active=0, timestamps=(77,)), binary=True)
    d = b.step()
    assert len(d) == 64 + 2 * 872 == 1808
    magic, ver, flags, n, src_len, seq, ts, send, src = bridge.HEADER.unpack_from(d, 0)
    assert (magic, ver, flags, n, src_len, seq, ts) == (b"TLOP", 1, 0x03, 2, 8, 0, 77)
    assert src[:src_len] == b"pico-xrt" and src[src_len:] == bytes(32 - src_len)
    assert send > 0
    for k, (want, active) in enumerate([(left, 1), (right, 0)]):
        base = 64 + 872 * k
        side, hflags, reserved, status = bridge.HAND_HEAD.unpack_from(d, base)
        assert (side, hflags, reserved, status) == (k, active, 0, 0)
        wrist = struct.unpack_from("<7f", d, base + 12)
        assert wrist == pytest.approx(want[1], abs=1e-6)
        for i in range(26):
            vals = struct.unpack_from("<8f", d, base + 40 + 32 * i)
            assert vals[:7] == pytest.approx(want[i], abs=1e-6)
            assert vals[7] == 0.0


def test_numeric_source_id():
    d = bridge.encode_binary(7, 1, 2, [])
    assert len(d) == 64
    assert struct.unpack_from("<I", d, 32)[0] == 7 and d[5] == 0 and d[7] == 0
    assert json.loads(bridge.encode_json(7, 1, 2, []))["source"] == 7
    with pytest.raises(ValueError):
        bridge.encode_json("x" * 33, 1, 2, [])


def test_synthetic_hand_is_plausible():
    for t in (0.0, 0.7, 2.5):
        for side in bridge.SIDES:
            j = bridge.synthetic_hand(side, t)
            assert bridge.joints_valid(j)
            for q in j:
                assert math.sqrt(sum(c * c for c in q[3:])) == pytest.approx(1.0, abs=1e-9)
            wrist = j[1][:3]
            for tip in (5, 10, 15, 20, 25):
                assert 0.05 < math.dist(wrist, j[tip][:3]) < 0.25
            # Bones: every joint-to-next distance within 1.5 .. 7 cm.
            chains = [range(2, 6)] + [range(6 + 5 * f, 11 + 5 * f) for f in range(4)]
            for chain in chains:
                for a, b in zip(chain, list(chain)[1:]):
                    assert 0.015 < math.dist(j[a][:3], j[b][:3]) < 0.07
    # Thumb on the correct side (palm down: right thumb towards -x).
    r, l = bridge.synthetic_hand("right", 0.0), bridge.synthetic_hand("left", 0.0)
    assert r[5][0] < r[1][0] and l[5][0] > l[1][0]


def test_main_writes_datagrams(tmp_path):
    out = tmp_path / "d.json"
    assert bridge.main(["--synthetic", "--count", "2", "--rate", "200", "--output", str(out)]) == 0
    msg = json.loads(out.read_bytes())
    assert msg["source"] == "synthetic" and msg["sequence"] == 1
    out = tmp_path / "d.bin"
    assert bridge.main(["--synthetic", "--binary", "--count", "1", "--source", "9", "--output", str(out)]) == 0
    assert out.read_bytes()[:4] == b"TLOP" and len(out.read_bytes()) == 1808


def test_rust_fixtures_are_bridge_output():
    fixtures = Path(__file__).resolve().parents[2] / "daemon/tracker-protocol/tests/fixtures"
    msg = json.loads((fixtures / "bridge_synthetic.json").read_bytes())
    assert msg["version"] == bridge.PROTOCOL_VERSION and len(msg["hands"]) == 2
    assert (fixtures / "bridge_synthetic.bin").read_bytes()[:4] == bridge.BINARY_MAGIC
