import pytest

from transdexnet.spec import HandSpecError, default_spec_path, load_joint_table


def test_joint_order_and_limits_from_the_hand_spec():
    t = load_joint_table()
    assert len(t.names) == 22
    assert t.names[:4] == ("FFJ4", "FFJ3", "FFJ2", "FFJ1")
    assert t.names[12:17] == ("LFJ5", "LFJ4", "LFJ3", "LFJ2", "LFJ1")
    assert t.names[17:] == ("THJ5", "THJ4", "THJ3", "THJ2", "THJ1")
    assert "WRJ1" not in t.names and "WRJ2" not in t.names
    assert (t.lower[t.index("FFJ3")], t.upper[t.index("FFJ3")]) == (-0.261799, 1.5708)
    assert (t.lower[t.index("THJ5")], t.upper[t.index("THJ5")]) == (-1.0472, 1.0472)
    assert (t.lower[t.index("LFJ5")], t.upper[t.index("LFJ5")]) == (0.0, 0.785398)
    assert default_spec_path().name == "shadow_right.toml"


def test_bad_specs_are_refused(tmp_path):
    with pytest.raises(HandSpecError, match="not found"):
        load_joint_table(tmp_path / "none.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[[joint]\n")
    with pytest.raises(HandSpecError, match="not valid TOML"):
        load_joint_table(bad)
    few = tmp_path / "few.toml"
    few.write_text('[[joint]]\nname = "FFJ4"\nlower = -0.3\nupper = 0.3\n')
    with pytest.raises(HandSpecError, match="expected 22"):
        load_joint_table(few)
    inverted = tmp_path / "inv.toml"
    inverted.write_text('[[joint]]\nname = "FFJ4"\nlower = 0.3\nupper = -0.3\n')
    with pytest.raises(HandSpecError, match="lower 0.3 >= upper"):
        load_joint_table(inverted)
