"""Tests for kinpoly.motion.bvh (BVH reading, forward kinematics, writing)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from kinpoly.errors import KinpolyError
from kinpoly.geometry.rotations import axis_angle_to_matrix
from kinpoly.motion.bvh import (
    CHANNEL_NAMES,
    BvhMotion,
    BvhSkeleton,
    format_bvh,
    parse_bvh,
    read_bvh,
    write_bvh,
)

BANDAI_DIR = Path(__file__).resolve().parents[2] / "shared" / "data" / "bandai" / "dataset-1"

# Root Hips (6 channels), Chest -> Head chain (ZXY), Leg (XYZ) with an End Site.
# Columns: Hips 0-5, Chest 6-8, Head 9-11, Leg 12-14.
SIMPLE = """\
HIERARCHY
ROOT Hips
{
  OFFSET 1 2 3
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT Chest
  {
    OFFSET 0 10 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    JOINT Head
    {
      OFFSET 0 5 0
      CHANNELS 3 Zrotation Xrotation Yrotation
      End Site
      {
        OFFSET 0 2 0
      }
    }
  }
  JOINT Left Leg
  {
    OFFSET 3 0 0
    CHANNELS 3 Xrotation Yrotation Zrotation
    End Site
    {
      OFFSET 0 -4 0
    }
  }
}
MOTION
Frames: 3
Frame Time: 0.04
0 0 0 0 0 0 0 0 0 0 0 0 0 0 0
10 20 30 90 0 0 0 0 0 0 0 0 0 0 0
0 0 0 0 0 0 0 90 0 0 0 0 0 0 0
"""


def _write(tmp_path: Path, text: str, name: str = "clip.bvh") -> Path:
    p = tmp_path / name
    p.write_text(text, newline="")
    return p


# --------------------------------------------------------------------------------------
# Parsing and forward kinematics
# --------------------------------------------------------------------------------------


def test_parse_simple_structure():
    m = parse_bvh(SIMPLE)
    sk = m.skeleton
    assert sk.names == ["Hips", "Chest", "Head", "Left Leg"]
    assert sk.parents.tolist() == [-1, 0, 1, 0]
    np.testing.assert_array_equal(sk.offsets, [[1, 2, 3], [0, 10, 0], [0, 5, 0], [3, 0, 0]])
    assert sk.channels[0] == ["Xposition", "Yposition", "Zposition", "Zrotation", "Xrotation", "Yrotation"]
    assert sk.channels[3] == ["Xrotation", "Yrotation", "Zrotation"]
    assert sorted(sk.end_sites) == [2, 3]
    np.testing.assert_array_equal(sk.end_sites[3], [0, -4, 0])
    assert m.num_frames == 3
    assert m.values.shape == (3, 15)
    assert m.frame_time == 0.04
    assert m.fps == pytest.approx(25.0)


def test_world_positions_hand_computed():
    m = parse_bvh(SIMPLE)
    pos, rot = m.world_transforms()
    assert pos.shape == (3, 4, 3) and rot.shape == (3, 4, 3, 3)
    # Frame 0: identity rotations; the root position channels (0, 0, 0) replace OFFSET (1, 2, 3).
    np.testing.assert_allclose(pos[0], [[0, 0, 0], [0, 10, 0], [0, 15, 0], [3, 0, 0]], atol=1e-12)
    # Frame 1: root at (10, 20, 30), rotated 90 deg about Z: (x, y, z) -> (-y, x, z).
    np.testing.assert_allclose(
        pos[1], [[10, 20, 30], [0, 20, 30], [-5, 20, 30], [10, 23, 30]], atol=1e-12
    )
    np.testing.assert_allclose(rot[1, 0], [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-12)
    # Frame 2: Chest rotated 90 deg about X: (x, y, z) -> (x, -z, y); Head offset (0,5,0) -> (0,0,5).
    np.testing.assert_allclose(pos[2, 2], [0, 10, 5], atol=1e-12)
    ends = m.end_site_positions()
    np.testing.assert_allclose(ends[2][2], [0, 10, 7], atol=1e-12)
    # Leg at (10, 23, 30) rotated 90 about Z: End Site (0, -4, 0) -> (4, 0, 0).
    np.testing.assert_allclose(ends[3][1], [14, 23, 30], atol=1e-12)


def test_local_rotation_matrix_is_channel_product():
    m = parse_bvh(SIMPLE)
    loc = m.local_rotations()
    assert loc.shape == (3, 4, 3, 3)
    np.testing.assert_allclose(loc[1, 0], [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-12)
    np.testing.assert_allclose(loc[2, 1], [[1, 0, 0], [0, 0, -1], [0, 1, 0]], atol=1e-12)
    np.testing.assert_allclose(loc[0], np.broadcast_to(np.eye(3), (4, 3, 3)), atol=1e-12)


def _two_joint(channels: str, values: str, child_offset: str = "1 0 0") -> str:
    n = len(channels.split())
    return f"""HIERARCHY
ROOT A
{{
  OFFSET 0 0 0
  CHANNELS {n} {channels}
  JOINT B
  {{
    OFFSET {child_offset}
    CHANNELS 0
  }}
}}
MOTION
Frames: 1
Frame Time: 0.1
{values}
"""


@pytest.mark.parametrize(
    "channels, values, expected",
    [
        # R = Ry(0) Rx(90) Rz(90): (1,0,0) -Rz-> (0,1,0) -Rx-> (0,0,1)
        ("Yrotation Xrotation Zrotation", "0 90 90", [0, 0, 1]),
        # R = Rz(90) Rx(90) Ry(0): (1,0,0) -Rx-> (1,0,0) -Rz-> (0,1,0)
        ("Zrotation Xrotation Yrotation", "90 90 0", [0, 1, 0]),
        # R = Rx(90) Rz(90), only two rotation channels
        ("Xrotation Zrotation", "90 90", [0, 0, 1]),
        # R = Rz(90) Rx(90)
        ("Zrotation Xrotation", "90 90", [0, 1, 0]),
        # R = Ry(-90): (1,0,0) -> (0,0,1)
        ("Yrotation", "-90", [0, 0, 1]),
        # Rotation channels interleaved with position channels (root moves to (5, 6, 7))
        ("Xrotation Xposition Zrotation Yposition Zposition", "90 5 90 6 7", [0, 0, 1]),
        # R = Rx(90) Ry(90) Rz(0): (1,0,0) -Ry-> (0,0,-1) -Rx-> (0,1,0)
        ("Xrotation Yrotation Zrotation", "90 90 0", [0, 1, 0]),
        # R = Rz(0) Ry(90) Rx(90): (1,0,0) -Rx-> (1,0,0) -Ry-> (0,0,-1)
        ("Zrotation Yrotation Xrotation", "0 90 90", [0, 0, -1]),
    ],
)
def test_channel_orders_are_intrinsic(channels, values, expected):
    m = parse_bvh(_two_joint(channels, values))
    pos = m.world_positions()
    np.testing.assert_allclose(pos[0, 1] - pos[0, 0], expected, atol=1e-12)


def test_position_channels_on_non_root_joint_replace_offset():
    text = """HIERARCHY
ROOT Root
{
  OFFSET 0 0 0
  CHANNELS 3 Zrotation Xrotation Yrotation
  JOINT Mid
  {
    OFFSET 100 200 300
    CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
    JOINT Tip
    {
      OFFSET 1 0 0
      CHANNELS 2 Yposition Zrotation
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.5
0 0 0  1 2 3 0 0 0  7 0
0 0 0  4 5 6 90 0 0  -7 0
"""
    m = parse_bvh(text)
    lt = m.local_translations()
    # Mid: all three components from the channels, OFFSET ignored.
    np.testing.assert_allclose(lt[:, 1], [[1, 2, 3], [4, 5, 6]])
    # Tip: only Yposition; X and Z come from OFFSET (1, ., 0).
    np.testing.assert_allclose(lt[:, 2], [[1, 7, 0], [1, -7, 0]])
    pos = m.world_positions()
    np.testing.assert_allclose(pos[0], [[0, 0, 0], [1, 2, 3], [2, 9, 3]], atol=1e-12)
    # Frame 1: Mid rotated 90 about Z maps Tip's (1, -7, 0) to (7, 1, 0).
    np.testing.assert_allclose(pos[1], [[0, 0, 0], [4, 5, 6], [11, 6, 6]], atol=1e-12)


def test_whitespace_tabs_crlf_blank_lines_tolerated():
    messy = "\r\n\r\n" + SIMPLE.replace("  ", "\t").replace(" ", " \t ").replace("\n", "\r\n\r\n")
    messy = messy.replace("{", "  {  ") + "\r\n   \r\n"
    a, b = parse_bvh(SIMPLE), parse_bvh(messy)
    assert a.skeleton.names == b.skeleton.names
    np.testing.assert_array_equal(a.values, b.values)
    np.testing.assert_array_equal(a.world_positions(), b.world_positions())


def test_braces_on_header_lines_and_no_channels_line():
    text = """HIERARCHY
ROOT r {
 OFFSET 0 0 0
 CHANNELS 1 Zrotation
 JOINT c { OFFSET 2 0 0 }
}
MOTION
Frames: 1
Frame Time: 0.1
90
"""
    m = parse_bvh(text)
    assert m.skeleton.channels == [["Zrotation"], []]
    np.testing.assert_allclose(m.world_positions()[0, 1], [0, 2, 0], atol=1e-12)


def test_zero_frames():
    text = SIMPLE.split("MOTION")[0] + "MOTION\nFrames: 0\nFrame Time: 0.1\n"
    m = parse_bvh(text)
    assert m.num_frames == 0 and m.values.shape == (0, 15)
    assert m.world_positions().shape == (0, 4, 3)


# --------------------------------------------------------------------------------------
# Writing
# --------------------------------------------------------------------------------------


def test_write_read_round_trip(tmp_path):
    m = parse_bvh(SIMPLE)
    m.values[1, 4] = 12.3456789  # more digits than printed
    p = tmp_path / "out.bvh"
    write_bvh(p, m, precision=6)
    back = read_bvh(p)
    assert back.skeleton.names == m.skeleton.names
    assert back.skeleton.channels == m.skeleton.channels
    assert back.skeleton.parents.tolist() == m.skeleton.parents.tolist()
    assert sorted(back.skeleton.end_sites) == sorted(m.skeleton.end_sites)
    assert back.frame_time == m.frame_time
    np.testing.assert_allclose(back.values, m.values, atol=0.5e-6 + 1e-12)
    assert back.values[1, 4] == 12.345679
    # Exact to the printed precision: writing what was read gives the same text.
    assert format_bvh(back) == p.read_text()
    assert [f.name for f in tmp_path.iterdir()] == ["out.bvh"]


def test_write_is_atomic_and_errors_name_file(tmp_path):
    p = tmp_path / "keep.bvh"
    m = parse_bvh(SIMPLE)
    write_bvh(p, m)
    before = p.read_text()
    bad = BvhMotion(m.skeleton, m.frame_time, m.values.copy())
    bad.values[2, 3] = np.nan
    with pytest.raises(KinpolyError, match="NaN") as e:
        write_bvh(p, bad)
    assert str(p) in str(e.value)
    assert p.read_text() == before
    assert [f.name for f in tmp_path.iterdir()] == ["keep.bvh"]
    missing = tmp_path / "nope" / "x.bvh"
    with pytest.raises(KinpolyError, match="does not exist") as e:
        write_bvh(missing, m)
    assert str(missing) in str(e.value)


def test_write_non_depth_first_joint_order(tmp_path):
    # Joint order 0, 1, 2, 3 with parents [-1, 0, 0, 1] is not depth-first (3 belongs under 1).
    sk = BvhSkeleton(
        names=["root", "a", "b", "a_child"],
        parents=np.array([-1, 0, 0, 1]),
        offsets=np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float),
        channels=[["Xposition", "Yposition", "Zposition", "Zrotation", "Yrotation", "Xrotation"],
                  ["Zrotation"], ["Xrotation"], ["Yrotation"]],
    )
    m = BvhMotion(sk, 1 / 30, np.array([[1, 2, 3, 10, 20, 30, 40, 50, 60]], float))
    p = tmp_path / "order.bvh"
    write_bvh(p, m)
    back = read_bvh(p)
    assert back.skeleton.names == ["root", "a", "a_child", "b"]
    idx = [back.skeleton.names.index(n) for n in sk.names]
    np.testing.assert_allclose(back.world_positions()[:, idx], m.world_positions(), atol=1e-5)
    assert back.frame_time == 1 / 30


def test_from_local_reproduces_rotations(tmp_path):
    rng = np.random.default_rng(0)
    sk = BvhSkeleton(
        names=["pelvis", "spine", "head", "hip"],
        parents=np.array([-1, 0, 1, 0]),
        offsets=rng.normal(size=(4, 3)),
        channels=[["Xposition", "Yposition", "Zposition", "Zrotation", "Yrotation", "Xrotation"],
                  ["Zrotation", "Yrotation", "Xrotation"],
                  ["Xrotation", "Zrotation", "Yrotation"],
                  ["Yrotation", "Xrotation", "Zrotation"]],
        end_sites={2: np.array([0.0, 0.1, 0.0])},
    )
    T = 7
    rot = axis_angle_to_matrix(rng.normal(size=(T, 4, 3)))
    root = rng.normal(size=(T, 3))
    m = BvhMotion.from_local(sk, rot, root, 1 / 30)
    assert m.values.shape == (T, 15)
    np.testing.assert_allclose(m.local_rotations(), rot, atol=1e-9)
    np.testing.assert_allclose(m.world_positions()[:, 0], root, atol=1e-12)
    p = tmp_path / "smpl_like.bvh"
    write_bvh(p, m)
    back = read_bvh(p)
    np.testing.assert_allclose(back.local_rotations(), rot, atol=1e-5)
    np.testing.assert_allclose(back.world_positions(), m.world_positions(), atol=1e-5)


def test_from_local_rejects_unrepresentable_rotation():
    sk = BvhSkeleton(["r", "c"], np.array([-1, 0]), np.zeros((2, 3)), [["Zrotation"], ["Xrotation"]])
    rot = np.broadcast_to(np.eye(3), (1, 2, 3, 3)).copy()
    rot[0, 1] = axis_angle_to_matrix(np.array([0.0, 0.5, 0.0]))  # about Y, but only an X channel
    with pytest.raises(KinpolyError, match="cannot express"):
        BvhMotion.from_local(sk, rot, None, 0.1)
    rot[0, 1] = axis_angle_to_matrix(np.array([0.5, 0.0, 0.0]))
    m = BvhMotion.from_local(sk, rot, None, 0.1)
    np.testing.assert_allclose(m.values, [[0.0, np.rad2deg(0.5)]], atol=1e-9)


# --------------------------------------------------------------------------------------
# Property test: random skeletons survive write -> read
# --------------------------------------------------------------------------------------


@st.composite
def random_motions(draw):
    num = draw(st.integers(1, 5))
    parents = [-1] + [draw(st.integers(0, j - 1)) for j in range(1, num)]
    channels = []
    for _ in range(num):
        perm = draw(st.permutations(list(CHANNEL_NAMES)))
        channels.append(list(perm[: draw(st.integers(0, 6))]))
    offsets = draw(hnp.arrays(np.float64, (num, 3), elements=st.floats(-10, 10, width=64)))
    leaves = [j for j in range(num) if j not in parents]
    end_sites = {
        j: np.array(draw(st.lists(st.floats(-5, 5), min_size=3, max_size=3)))
        for j in leaves
        if draw(st.booleans())
    }
    sk = BvhSkeleton([f"j{j}" for j in range(num)], np.array(parents), offsets, channels, end_sites)
    frames = draw(st.integers(1, 4))
    cols = [c for chans in channels for c in chans]
    values = np.zeros((frames, len(cols)))
    for k, c in enumerate(cols):
        lim = 180.0 if c.endswith("rotation") else 10.0
        values[:, k] = draw(hnp.arrays(np.float64, frames, elements=st.floats(-lim, lim, width=64)))
    frame_time = draw(st.floats(1e-3, 1.0))
    return BvhMotion(sk, frame_time, values)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(random_motions())
def test_property_write_read_same_world_positions(motion):
    text = format_bvh(motion, precision=6)
    back = parse_bvh(text)
    sk = motion.skeleton
    assert sorted(back.skeleton.names) == sorted(sk.names)
    idx = [back.skeleton.names.index(n) for n in sk.names]
    for j, bj in enumerate(idx):
        assert back.skeleton.channels[bj] == sk.channels[j]
        p = sk.parents[j]
        assert back.skeleton.parents[bj] == (-1 if p < 0 else idx[p])
    assert back.frame_time == motion.frame_time
    np.testing.assert_allclose(
        back.world_positions()[:, idx], motion.world_positions(), atol=1e-4, rtol=0
    )
    assert format_bvh(back, precision=6) == text


# --------------------------------------------------------------------------------------
# Errors: each names the file and the problem
# --------------------------------------------------------------------------------------


def _expect_error(tmp_path: Path, text: str, pattern: str) -> KinpolyError:
    p = _write(tmp_path, text)
    with pytest.raises(KinpolyError, match=pattern) as e:
        read_bvh(p)
    assert str(p) in str(e.value)
    assert e.value.path == p
    return e.value


def test_error_file_missing(tmp_path):
    p = tmp_path / "missing.bvh"
    with pytest.raises(KinpolyError, match="not found") as e:
        read_bvh(p)
    assert str(p) in str(e.value)


def test_error_empty_file(tmp_path):
    _expect_error(tmp_path, "", "empty")
    _expect_error(tmp_path, " \n\r\n\t\n", "empty")


def test_error_missing_hierarchy(tmp_path):
    _expect_error(tmp_path, SIMPLE.replace("HIERARCHY\n", ""), "missing HIERARCHY")


def test_error_missing_motion(tmp_path):
    _expect_error(tmp_path, SIMPLE.split("MOTION")[0], "missing MOTION")


def test_error_unbalanced_braces_missing_close(tmp_path):
    text = SIMPLE.replace("      }\n    }\n  }\n", "      }\n    }\n", 1)
    err = _expect_error(tmp_path, text, "unbalanced braces")
    assert "line" in str(err)


def test_error_unbalanced_braces_extra_close(tmp_path):
    _expect_error(tmp_path, SIMPLE.replace("}\nMOTION", "}\n}\nMOTION"), r"line 30: unbalanced braces")


def test_error_offset_wrong_count(tmp_path):
    _expect_error(tmp_path, SIMPLE.replace("OFFSET 0 10 0", "OFFSET 0 10"), r"line 8: OFFSET .*needs 3 numbers, got 2")


def test_error_offset_non_numeric(tmp_path):
    _expect_error(tmp_path, SIMPLE.replace("OFFSET 0 10 0", "OFFSET 0 ten 0"), r"line 8: .*non-numeric value 'ten'")


def test_error_unknown_channel(tmp_path):
    _expect_error(
        tmp_path, SIMPLE.replace("3 Xrotation Yrotation Zrotation", "3 Xrotation Wrotation Zrotation"),
        r"line 23: unknown channel 'Wrotation'",
    )


def test_error_channel_count_mismatch(tmp_path):
    _expect_error(
        tmp_path, SIMPLE.replace("CHANNELS 3 Zrotation Xrotation Yrotation", "CHANNELS 3 Zrotation Xrotation", 1),
        r"line 9: CHANNELS .*says 3 channels but lists 2",
    )


def test_error_frames_does_not_match_data_lines(tmp_path):
    truncated = SIMPLE.rsplit("0 0 0 0 0 0 0 90", 1)[0]  # last frame cut off entirely
    _expect_error(tmp_path, truncated, r"'Frames: 3' but .* 2 data lines.*truncated")
    _expect_error(tmp_path, SIMPLE.replace("Frames: 3", "Frames: 2"), r"'Frames: 2' but .* 3 data lines")


def test_error_data_line_wrong_value_count(tmp_path):
    text = SIMPLE.replace("10 20 30 90 0 0 0 0 0 0 0 0 0 0 0", "10 20 30 90 0 0 0 0 0 0 0 0 0 0")
    _expect_error(tmp_path, text, r"line 34: frame 1 has 14 values, expected 15")
    cut = SIMPLE.rstrip("\n")[:-6]  # truncated in the middle of the last line
    _expect_error(tmp_path, cut, r"line 35: frame 2 has 12 values, expected 15")


def test_error_non_numeric_value(tmp_path):
    text = SIMPLE.replace("10 20 30 90 0 0", "10 20 30 abc 0 0")
    _expect_error(tmp_path, text, r"line 34: frame 1 has a non-numeric value 'abc'")


@pytest.mark.parametrize("bad", ["nan", "inf", "-inf", "NaN"])
def test_error_nan_inf_values(tmp_path, bad):
    text = SIMPLE.replace("10 20 30 90 0 0", f"10 20 30 90 {bad} 0")
    _expect_error(tmp_path, text, r"line 34: frame 1 has a NaN or infinite value .*Hips Xrotation")


def test_error_zero_joints(tmp_path):
    _expect_error(tmp_path, "HIERARCHY\nMOTION\nFrames: 0\nFrame Time: 0.1\n", "no joints")


def test_error_bad_frames_and_frame_time_lines(tmp_path):
    _expect_error(tmp_path, SIMPLE.replace("Frames: 3", "Frames: three"), r"line 31: frame count 'three'")
    _expect_error(tmp_path, SIMPLE.replace("Frames: 3\n", ""), r"line 31: expected 'Frames: N'")
    _expect_error(tmp_path, SIMPLE.replace("Frame Time: 0.04", "Frame Time: 0"), r"line 32: frame time must be positive")


def test_error_duplicate_joint_and_second_root(tmp_path):
    _expect_error(tmp_path, SIMPLE.replace("JOINT Head", "JOINT Chest"), r"line 10: duplicate joint name 'Chest'")
    two_roots = SIMPLE.replace("}\nMOTION", "}\nROOT Other\n{\n OFFSET 0 0 0\n}\nMOTION")
    _expect_error(tmp_path, two_roots, r"line 30: more than one ROOT")


def test_parse_error_without_path():
    with pytest.raises(KinpolyError, match="^missing MOTION"):
        parse_bvh(SIMPLE.split("MOTION")[0])


# --------------------------------------------------------------------------------------
# Real data: the Bandai Namco motion dataset (if present)
# --------------------------------------------------------------------------------------


def test_bandai_dataset_files_read():
    if not BANDAI_DIR.is_dir():
        pytest.skip(f"Bandai dataset not found at {BANDAI_DIR}")
    files = sorted(BANDAI_DIR.glob("*.bvh"))
    if not files:
        pytest.skip(f"no .bvh files in {BANDAI_DIR}")
    subset = files[:: max(1, len(files) // 10)][:10]
    for f in subset:
        m = read_bvh(f)
        sk = m.skeleton
        # 22 joints: the 'joint_Root' ROOT plus 21 body joints from Hips down.
        assert sk.num_joints == 22, f.name
        assert sk.names[0] == "joint_Root" and sk.names[1] == "Hips", f.name
        assert all(len(c) == 6 for c in sk.channels), f.name
        assert m.num_frames > 0, f.name
        assert m.fps == pytest.approx(30.0, abs=1e-3), f.name
        pos = m.world_positions()
        assert pos.shape == (m.num_frames, 22, 3)
        assert np.all(np.isfinite(pos)), f.name
