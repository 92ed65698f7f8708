"""Motion file formats on the real data: AMASS npz, the original Kin_poly pickle, SAMP world joints, Bandai
BVH retargeting, our SMPL BVH, and ``motion.io``'s dispatch and atomic writes."""

from __future__ import annotations

import pickle
import struct
import zlib
from pathlib import Path

import joblib
import numpy as np
import pytest

from conftest import bandai_files, quat_close_up_to_sign, random_qpos
from kinpoly.errors import KinpolyError
from kinpoly.geometry import rotations as rot
from kinpoly.humanoid.hinges import HINGE_ORDERS
from kinpoly.humanoid.skeleton import MUJOCO_NAMES, NUM_JOINTS, SMPL_NAMES, SMPLX_NAMES, body_offsets
from kinpoly.motion.amass import C_SMPL_TO_OURS, PELVIS_REST, read_amass, smpl_pose_to_qpos, write_amass
from kinpoly.motion.bvh import read_bvh
from kinpoly.motion.clip import MotionClip
from kinpoly.motion.io import load_motion, save_motion
from kinpoly.motion.kinpoly_pkl import original_qpos_to_ours, read_kinpoly_pkl
from kinpoly.motion.retarget import Y_UP_TO_Z_UP, read_bvh_clip
from kinpoly.motion.world_joints import read_world_joints, write_world_joints

IDX = {n: i for i, n in enumerate(MUJOCO_NAMES)}
WALKS = ("dataset-1/dataset-1_walk_normal_001.bvh", "dataset-2/dataset-2_walk_normal_001.bvh")


def hinges(clip: MotionClip, body: str) -> np.ndarray:
    """(T, 3) angles of one body's hinges about x, y, z (reordered from the body's nesting order)."""
    angles = clip.qpos[:, 7:].reshape(-1, NUM_JOINTS, 3)[:, IDX[body] - 1]
    return angles[:, [HINGE_ORDERS[body].index(a) for a in "xyz"]]


def assert_same_pose(a: MotionClip, b: MotionClip, pos_atol: float, quat_atol: float) -> None:
    assert a.num_frames == b.num_frames
    np.testing.assert_allclose(a.joint_positions(), b.joint_positions(), atol=pos_atol, rtol=0)
    assert quat_close_up_to_sign(a.joint_quaternions(), b.joint_quaternions(), quat_atol)


# ===== AMASS ===================================================================================
@pytest.mark.parametrize("name", ["amass_sample", "dmpl_sample"])
def test_amass_real_files(data_dir, name):
    path = data_dir / "amass" / f"{name}.npz"
    src_frames = len(np.load(path)["poses"])
    clip = read_amass(path)
    assert clip.fps == 30.0 and clip.source_format == "amass"
    assert clip.num_frames == (src_frames - 1) // 4 + 1
    assert np.all(np.isfinite(clip.qpos))
    assert clip.meta["surface_model"] == "smplh"
    assert clip.meta["gender"] in ("male", "female", "neutral")
    # Both captures stand or sit on the floor: the feet are near z = 0 (AMASS's world is Z-up).
    assert abs(clip.foot_lowest_z()[0]) < 0.05
    if name == "dmpl_sample":
        p = clip.joint_positions()
        assert np.all(p[:, IDX["Head"], 2] > p[:, IDX["Pelvis"], 2] + 0.3)


def test_amass_gender_is_plain_text(data_dir):
    # dmpl_sample stores gender as bytes; the meta must say 'female', not "b'female'".
    assert read_amass(data_dir / "amass" / "dmpl_sample.npz").meta["gender"] == "female"


def test_amass_write_read_round_trip(data_dir, tmp_path):
    clip = read_amass(data_dir / "amass" / "dmpl_sample.npz")
    out = tmp_path / "rt.npz"
    write_amass(out, clip)
    z = np.load(out)
    assert z["poses"].shape == (clip.num_frames, 72) and z["trans"].shape == (clip.num_frames, 3)
    assert float(z["mocap_framerate"]) == 30.0
    back = read_amass(out)
    assert back.fps == 30.0
    assert_same_pose(back, clip, 1e-6, 1e-6)
    np.testing.assert_allclose(rot.wrap_angle(back.qpos[:, 7:] - clip.qpos[:, 7:]), 0.0, atol=1e-6)


def test_amass_random_pose_round_trip(tmp_path):
    clip = MotionClip(random_qpos(np.random.default_rng(10), 12), fps=30.0)
    write_amass(tmp_path / "r.npz", clip)
    assert_same_pose(read_amass(tmp_path / "r.npz"), clip, 1e-6, 1e-6)


def _standing_smpl_poses(n: int) -> np.ndarray:
    """SMPL (n, 72) axis-angle: root orientation = C (our rest frame faces +x), left knee flexed 0.5 rad
    about SMPL's x (its left axis), everything else zero."""
    poses = np.zeros((n, 72))
    poses[:, :3] = rot.matrix_to_axis_angle(C_SMPL_TO_OURS)
    poses[:, 3 * SMPL_NAMES.index("L_Knee"):][:, :3] = [0.5, 0.0, 0.0]
    return poses


def test_synthetic_smpl_72_convention(tmp_path):
    n = 9
    poses = _standing_smpl_poses(n)
    trans = np.zeros((n, 3))
    trans[:, 0] = np.linspace(0.0, 0.8, n)
    path = tmp_path / "smpl72.npz"
    np.savez(path, poses=poses, trans=trans, mocap_framerate=np.float64(60.0))
    clip = load_motion(path)
    assert clip.source_format == "amass" and clip.meta["surface_model"] == "smpl"
    assert clip.num_frames == 5 and clip.fps == 30.0
    np.testing.assert_allclose(clip.qpos[:, :3], trans[::2] + PELVIS_REST, atol=1e-9)
    assert quat_close_up_to_sign(clip.qpos[:, 3:7], np.tile([1.0, 0, 0, 0], (5, 1)), 1e-9)
    knee = hinges(clip, "L_Knee")
    np.testing.assert_allclose(knee, np.tile([0.0, 0.5, 0.0], (5, 1)), atol=1e-9)  # flexion = +y hinge
    others = np.delete(clip.qpos[:, 7:].reshape(5, NUM_JOINTS, 3), IDX["L_Knee"] - 1, axis=1)
    np.testing.assert_allclose(others, 0.0, atol=1e-9)
    p = clip.joint_positions()[0]
    assert p[IDX["L_Ankle"], 0] < p[IDX["L_Knee"], 0] - 0.1  # the shank swings backwards


def test_synthetic_smpl_root_orientation_in_z_up_world(tmp_path):
    # The usual AMASS root: +90 deg about x lifts SMPL's Y-up body into the Z-up world, facing -y.
    poses = np.zeros((3, 72))
    poses[:, 0] = np.pi / 2
    np.savez(tmp_path / "a.npz", poses=poses, trans=np.zeros((3, 3)), mocap_framerate=30.0)
    clip = read_amass(tmp_path / "a.npz")
    expected = np.array([np.cos(-np.pi / 4), 0.0, 0.0, np.sin(-np.pi / 4)])  # yaw -90 deg
    assert quat_close_up_to_sign(clip.qpos[:, 3:7], np.tile(expected, (3, 1)), 1e-9)
    p = clip.joint_positions()[0]
    assert p[IDX["Head"], 2] > p[IDX["Pelvis"], 2] + 0.5


def test_synthetic_smplh_156(tmp_path):
    n = 4
    rng = np.random.default_rng(11)
    body = _standing_smpl_poses(n)
    poses = np.zeros((n, 156))
    poses[:, :66] = body[:, :66]
    poses[:, 66:] = rng.uniform(-0.5, 0.5, size=(n, 90))  # fingers: ignored
    trans = rng.normal(size=(n, 3))
    np.savez(tmp_path / "h.npz", poses=poses, trans=trans, mocap_framerate=30.0, gender="male")
    clip = read_amass(tmp_path / "h.npz")
    assert clip.meta["surface_model"] == "smplh" and clip.meta["gender"] == "male"
    expected = smpl_pose_to_qpos(body.reshape(n, 24, 3), trans)
    assert_same_pose(clip, MotionClip(expected), 1e-9, 1e-9)
    np.testing.assert_allclose(hinges(clip, "L_Hand"), 0.0, atol=1e-12)
    np.testing.assert_allclose(hinges(clip, "R_Hand"), 0.0, atol=1e-12)


def _good_amass(n=6):
    return {"poses": np.zeros((n, 72)), "trans": np.zeros((n, 3)), "mocap_framerate": np.float64(30.0)}


@pytest.mark.parametrize("case", ["missing_trans", "missing_poses", "poses_shape", "trans_shape", "nan",
                                  "no_rate", "no_frames"])
def test_amass_bad_content_raises_naming_file(tmp_path, case):
    d = _good_amass()
    if case == "missing_trans":
        del d["trans"]
    elif case == "missing_poses":
        del d["poses"]
    elif case == "poses_shape":
        d["poses"] = np.zeros((6, 70))
    elif case == "trans_shape":
        d["trans"] = np.zeros((5, 3))
    elif case == "nan":
        d["poses"][3, 7] = np.nan
    elif case == "no_rate":
        del d["mocap_framerate"]
    elif case == "no_frames":
        d = {"poses": np.zeros((0, 72)), "trans": np.zeros((0, 3)), "mocap_framerate": 30.0}
    path = tmp_path / f"bad_{case}.npz"
    np.savez(path, **d)
    with pytest.raises(KinpolyError, match=f"bad_{case}.npz"):
        read_amass(path)


def test_amass_broken_archives_raise(data_dir, tmp_path):
    raw = (data_dir / "amass" / "dmpl_sample.npz").read_bytes()
    half = tmp_path / "half.npz"
    half.write_bytes(raw[: len(raw) // 2])
    text = tmp_path / "text.npz"
    text.write_text("poses, trans\n1 2 3\n")
    empty = tmp_path / "empty.npz"
    empty.write_bytes(b"")
    for path in (half, text, empty):
        with pytest.raises(KinpolyError, match=path.name):
            read_amass(path)
        with pytest.raises(KinpolyError, match=path.name):
            load_motion(path)
    with pytest.raises(KinpolyError, match="not found"):
        read_amass(tmp_path / "nope.npz")


def test_corrupt_compressed_npz_raises(tmp_path):
    # A damaged deflate stream inside a compressed npz (zlib.error, not a zip CRC error) is a user error.
    path = tmp_path / "c.npz"
    rng = np.random.default_rng(22)
    np.savez_compressed(path, poses=np.round(rng.normal(size=(200, 72)), 2), trans=np.zeros((200, 3)),
                        mocap_framerate=30.0)
    raw = bytearray(path.read_bytes())
    name_len, extra_len = struct.unpack("<HH", raw[26:30])  # first zip member's local header
    raw[30 + name_len + extra_len + 1] ^= 0xFF  # inside the first deflate block header
    bad = tmp_path / "corrupt.npz"
    bad.write_bytes(bytes(raw))
    with pytest.raises(zlib.error):
        with np.load(bad) as z:
            [z[k] for k in z.files]
    with pytest.raises(KinpolyError, match="corrupt.npz"):
        load_motion(bad)


# ===== the original Kin_poly pickle =============================================================
def test_kinpoly_pkl_standing(data_dir):
    clip = read_kinpoly_pkl(data_dir / "kinpoly" / "standing_neutral.pkl")
    assert clip.num_frames == 187 and clip.fps == 30.0 and clip.source_format == "kinpoly_pkl"
    assert np.all(np.isfinite(clip.qpos))
    p = clip.joint_positions()
    assert np.all(p[:, IDX["Head"], 2] > p[:, IDX["Pelvis"], 2] + 0.4)
    np.testing.assert_allclose(clip.qpos[:, 2], 0.914, atol=1e-3)  # the file's root height
    assert abs(clip.foot_lowest_z()[0]) < 0.05  # it stands on the floor
    assert load_motion(data_dir / "kinpoly" / "standing_neutral.pkl").num_frames == 187


def test_kinpoly_original_qpos_matches_pose_aa_frame_10(data_dir):
    """Cross-check of our SMPL convention against the original release: its stored 76-d qpos (its own
    humanoid's frames and Euler order) is frame 10 of its pose_aa."""
    d = joblib.load(data_dir / "kinpoly" / "standing_neutral.pkl")
    q = np.asarray(d["qpos"], dtype=np.float64)[None]
    ours = MotionClip(original_qpos_to_ours(q))
    aa = np.asarray(d["pose_aa"], dtype=np.float64)
    ref = MotionClip(smpl_pose_to_qpos(aa[10:11].reshape(1, 24, 3), q[:, :3] - PELVIS_REST))
    assert quat_close_up_to_sign(ours.joint_quaternions(), ref.joint_quaternions(), 1e-6)
    np.testing.assert_allclose(ours.joint_positions(), ref.joint_positions(), atol=1e-5)  # file: ~float32
    # ... and the match is specific to frame 10 (frame 0 differs by more than the tolerance).
    other = MotionClip(smpl_pose_to_qpos(aa[0:1].reshape(1, 24, 3), q[:, :3] - PELVIS_REST))
    assert not quat_close_up_to_sign(ours.joint_quaternions(), other.joint_quaternions(), 1e-4)


@pytest.mark.parametrize("content", [b"not a pickle at all", b"", b"\x80\x04\x95\x10\x00\x00",
                                     b"\x80\x04\x95\x1d\x00\x00\x00\x00\x00\x00\x00\x8c\x0bnosuchmodul"
                                     b"\x94\x8c\x03Foo\x94\x93\x94."])
def test_kinpoly_pkl_unreadable(tmp_path, content):
    path = tmp_path / "bad.pkl"
    path.write_bytes(content)
    with pytest.raises(KinpolyError, match="bad.pkl"):
        load_motion(path)


def test_kinpoly_pkl_wrong_content(data_dir, tmp_path):
    raw = (data_dir / "kinpoly" / "standing_neutral.pkl").read_bytes()
    (tmp_path / "half.pkl").write_bytes(raw[: len(raw) // 2])
    with open(tmp_path / "list.pkl", "wb") as f:
        pickle.dump([1, 2, 3], f)
    joblib.dump({"pose_aa": np.zeros((3, 72))}, tmp_path / "noqpos.pkl")
    joblib.dump({"qpos": np.zeros((3, 70))}, tmp_path / "shape.pkl")
    q = np.zeros(76)
    q[3] = np.nan
    joblib.dump({"qpos": q}, tmp_path / "nan.pkl")
    for name, msg in [("half.pkl", "pickle"), ("list.pkl", "dict"), ("noqpos.pkl", "qpos"),
                      ("shape.pkl", "qpos"), ("nan.pkl", "NaN")]:
        with pytest.raises(KinpolyError, match=msg) as exc:
            read_kinpoly_pkl(tmp_path / name)
        assert name in str(exc.value)


def test_kinpoly_pkl_multi_frame_qpos(tmp_path):
    # A (T, 76) original-release qpos: rest pose (identity local rotations in SMPL's frames) maps to
    # our rest pose with the root turned by C^T.
    q = np.zeros((5, 76))
    q[:, 3] = 1.0
    q[:, 2] = 0.9
    joblib.dump({"qpos": q}, tmp_path / "t.pkl")
    clip = read_kinpoly_pkl(tmp_path / "t.pkl")
    assert clip.num_frames == 5
    np.testing.assert_allclose(clip.qpos[:, 7:], 0.0, atol=1e-9)
    np.testing.assert_allclose(rot.quat_to_matrix(clip.qpos[0, 3:7]), C_SMPL_TO_OURS.T, atol=1e-9)


# ===== SAMP / world joints =====================================================================
@pytest.fixture(scope="module")
def samp_clips(data_dir):
    files = sorted((data_dir / "samp").glob("*.npz"))
    return {f.stem: load_motion(f) for f in files}


def test_samp_all_clips(samp_clips):
    assert len(samp_clips) == 59
    classes = set()
    for name, clip in samp_clips.items():
        assert clip.source_format == "world_joints" and clip.fps == 30.0, name
        assert np.all(np.isfinite(clip.qpos)), name
        assert abs(clip.foot_lowest_z(slice(0, 30)).min()) < 0.02, name  # on the floor at the start
        for key in ("object_class", "object_pos", "object_quat"):
            assert key in clip.meta, (name, key)
        assert len(clip.meta["object_pos"]) == 3 and len(clip.meta["object_quat"]) == 4
        classes.add(clip.meta["object_class"])
        pelvis_z = clip.qpos[:, 2]
        assert 0.3 < pelvis_z.min() < 0.9, (name, pelvis_z.min())  # they sit down ...
        assert pelvis_z.max() > 0.85, name  # ... from standing
        p = clip.joint_positions()
        assert np.median(p[:, IDX["Head"], 2] - pelvis_z) > 0.4, name
    assert classes == {"armchair", "chair", "high_stool", "low_step_seat", "sofa", "table_edge"}


def test_samp_seat_heights_follow_the_object(samp_clips):
    low = [c.qpos[:, 2].min() for n, c in samp_clips.items() if c.meta["object_class"] == "low_step_seat"]
    high = [c.qpos[:, 2].min() for n, c in samp_clips.items() if c.meta["object_class"] == "high_stool"]
    assert max(low) + 0.2 < min(high)


def test_world_joints_round_trip(samp_clips, tmp_path):
    clip = samp_clips["chair_mo001"].trimmed(0, 90)  # read_world_joints ground-aligns; so is this clip
    path = tmp_path / "wj.npz"
    write_world_joints(path, clip)
    back = read_world_joints(path)
    assert back.meta["retarget_scale"] == pytest.approx(1.0)
    assert back.num_frames == 90
    np.testing.assert_allclose(back.joint_positions(), clip.joint_positions(), atol=1e-5)
    assert quat_close_up_to_sign(back.joint_quaternions(), clip.joint_quaternions(), 1e-6)
    # Through save_motion / load_motion as well.
    save_motion(clip, tmp_path / "wj2.npz", fmt="world_joints")
    np.testing.assert_allclose(load_motion(tmp_path / "wj2.npz").joint_positions(), clip.joint_positions(),
                               atol=1e-5)


def test_world_joints_unknown_skeleton(tmp_path):
    clip = MotionClip(random_qpos(np.random.default_rng(12), 3))
    write_world_joints(tmp_path / "ok.npz", clip)
    d = dict(np.load(tmp_path / "ok.npz"))
    names = list(SMPLX_NAMES)
    names[3], names[4] = names[4], names[3]
    d["joint_names"] = np.array(names)
    np.savez(tmp_path / "names.npz", **d)
    with pytest.raises(KinpolyError, match="unknown skeleton") as exc:
        load_motion(tmp_path / "names.npz")
    assert "names.npz" in str(exc.value)
    d = dict(np.load(tmp_path / "ok.npz"))
    d["parents"] = np.zeros(24, dtype=np.int64)
    np.savez(tmp_path / "parents.npz", **d)
    with pytest.raises(KinpolyError, match="unknown skeleton"):
        load_motion(tmp_path / "parents.npz")
    d = dict(np.load(tmp_path / "ok.npz"))
    d["world_pos"] = d["world_pos"][:, :22]
    np.savez(tmp_path / "shape.npz", **d)
    with pytest.raises(KinpolyError, match="world_pos"):
        load_motion(tmp_path / "shape.npz")


# ===== Bandai BVH retargeting ==================================================================
def test_every_bandai_clip_retargets(data_dir):
    files = bandai_files(data_dir)
    assert len(files) > 600
    frames = 0
    for path in files:
        clip = load_motion(path)
        frames += clip.num_frames
        assert clip.fps == 30.0 and clip.source_format == "bvh" and clip.meta["skeleton"] == "bandai", path
        assert np.all(np.isfinite(clip.qpos)), path
        assert abs(clip.foot_lowest_z(slice(0, 30)).min()) < 0.02, path  # on the floor at the start
        assert clip.foot_lowest_z().min() > -0.05, path  # and never far below it
        assert 0.5 < clip.qpos[0, 2] < 1.2, path  # pelvis height in the first frame
    assert frames > 80_000


@pytest.fixture(scope="module", params=WALKS, ids=["dataset-1", "dataset-2"])
def walk(request, data_dir):
    return load_motion(data_dir / "bandai" / request.param)


def test_walk_is_upright_and_faces_where_it_goes(walk):
    p = walk.joint_positions()
    assert np.all(p[:, IDX["Head"], 2] > p[:, IDX["Pelvis"], 2] + 0.4)
    yaw = rot.quat_yaw(walk.qpos[:, 3:7])
    mean_heading = np.angle(np.exp(1j * yaw).mean())
    travel = p[-1, 0, :2] - p[0, 0, :2]
    assert np.linalg.norm(travel) > 3.0  # several metres of walking
    off = np.angle(np.exp(1j * (np.arctan2(travel[1], travel[0]) - mean_heading)))
    assert abs(off) < np.deg2rad(30)


def test_walk_toes_point_forward(walk):
    p = walk.joint_positions()
    yaw = rot.quat_yaw(walk.qpos[:, 3:7])
    for side in "LR":
        d = p[:, IDX[f"{side}_Toe"], :2] - p[:, IDX[f"{side}_Ankle"], :2]
        flat = np.linalg.norm(d, axis=1) > 0.07  # frames where the foot is roughly flat
        assert flat.mean() > 0.4
        off = np.abs(np.angle(np.exp(1j * (np.arctan2(d[:, 1], d[:, 0]) - yaw))))[flat]
        assert (off < np.deg2rad(60)).mean() > 0.85, side
        assert np.median(off) < np.deg2rad(30), side


def test_walk_knees_flex_about_y(walk):
    for side in "LR":
        k = np.abs(hinges(walk, f"{side}_Knee")).mean(axis=0)
        assert k[1] > k[0] and k[1] > k[2], (side, k)
        assert k[1] > 0.2


def test_walk_left_knee_and_hip_flex_with_the_model_signs(walk):
    # Knee flexion is +y (limits -15..170 deg), hip flexion -y; the left leg retargets this way.
    assert hinges(walk, "L_Knee")[:, 1].mean() > 0.2
    assert hinges(walk, "L_Hip")[:, 1].mean() < -0.1


def test_walk_leg_hinges_within_joint_limits(walk):
    """Both legs flex with the model's signs and stay inside its joint limits. The Bandai zero pose has the
    left leg along +x and the right leg along -x; a calibration that fixed only bone directions left the
    right thigh twisted ~180 deg about its bone (R_Hip z ~ 3.07 rad, R_Knee flexing about -y)."""
    from kinpoly.humanoid.mjcf import JOINT_LIMITS_DEG

    assert hinges(walk, "R_Knee")[:, 1].mean() > 0.2  # flexion is +y for both knees
    assert hinges(walk, "R_Hip")[:, 1].mean() < -0.1
    assert np.abs(hinges(walk, "R_Hip")[:, 2]).max() < 1.0  # no half-turn twist of the thigh
    for body in ("L_Hip", "R_Hip", "L_Knee", "R_Knee", "L_Ankle", "R_Ankle"):
        lim = np.deg2rad(np.array(JOINT_LIMITS_DEG[body]))
        h = hinges(walk, body)
        inside = (h >= lim[:, 0] - 1e-6) & (h <= lim[:, 1] + 1e-6)
        assert inside.mean() > 0.95, (body, inside.mean(axis=0))


def _bvh_text(joints, frames=2, frame_time=1 / 30, values=None) -> str:
    """BVH text for ``joints``: (name, parent index, offset, channels) tuples; zero motion by default."""
    kids = {i: [j for j, jt in enumerate(joints) if jt[1] == i] for i in range(len(joints))}
    lines = ["HIERARCHY"]

    def emit(i, depth):
        name, parent, off, chans = joints[i]
        ind = "  " * depth
        lines.append(f"{ind}{'ROOT' if parent < 0 else 'JOINT'} {name}")
        lines.append(ind + "{")
        lines.append(f"{ind}  OFFSET {off[0]:.6f} {off[1]:.6f} {off[2]:.6f}")
        lines.append(f"{ind}  CHANNELS {len(chans)} {' '.join(chans)}")
        for k in kids[i]:
            emit(k, depth + 1)
        if not kids[i]:
            lines.extend([f"{ind}  End Site", ind + "  {", f"{ind}    OFFSET 0 0 0", ind + "  }"])
        lines.append(ind + "}")

    emit(0, 0)
    ncols = sum(len(j[3]) for j in joints)
    if values is None:
        values = np.zeros((frames, ncols))
        values[:, :3] = joints[0][2]
    lines += ["MOTION", f"Frames: {len(values)}", f"Frame Time: {frame_time!r}"]
    lines += [" ".join(f"{v:.6f}" for v in row) for row in values]
    return "\n".join(lines) + "\n"


ROOT6 = ["Xposition", "Yposition", "Zposition", "Zrotation", "Yrotation", "Xrotation"]
ROT3 = ["Zrotation", "Yrotation", "Xrotation"]


def test_unknown_rig_raises(tmp_path):
    joints = [("Root", -1, (0, 90, 0), ROOT6), ("Thigh", 0, (10, -5, 0), ROT3), ("Shin", 1, (0, -40, 0), ROT3)]
    path = tmp_path / "alien.bvh"
    path.write_text(_bvh_text(joints))
    read_bvh(path)  # a valid BVH ...
    with pytest.raises(KinpolyError, match="unknown skeleton") as exc:
        load_motion(path)  # ... of a rig we do not know
    assert "alien.bvh" in str(exc.value)
    with pytest.raises(KinpolyError, match="unknown skeleton"):
        read_bvh_clip(path, skeleton="mixamo")


def _cmu_joints(rng) -> list:
    """A CMU-named rig (inches, Y-up, facing +z, left = +x) whose zero pose is our rest pose up to a
    small, random change of proportions and bone directions."""
    C = Y_UP_TO_Z_UP
    off = body_offsets() @ C * (100 / 2.54) * 1.07  # our rest offsets in BVH axes, inches, a bit taller

    def o(name, frac=1.0):
        v = off[IDX[name]] * frac
        return tuple(v + rng.normal(scale=0.02 * np.linalg.norm(v) + 1e-9, size=3))

    j = [("Hips", -1, (0.0, 36.0, 0.0), ROOT6)]

    def add(name, parent, offset):
        j.append((name, [x[0] for x in j].index(parent), offset, ROT3))

    for s, side in (("L", "Left"), ("R", "Right")):
        add(f"{s}HipJoint", "Hips", o(f"{s}_Hip", 0.5))
        add(f"{side}UpLeg", f"{s}HipJoint", o(f"{s}_Hip", 0.5))
        add(f"{side}Leg", f"{side}UpLeg", o(f"{s}_Knee"))
        add(f"{side}Foot", f"{side}Leg", o(f"{s}_Ankle"))
        add(f"{side}ToeBase", f"{side}Foot", o(f"{s}_Toe"))
    add("LowerBack", "Hips", o("Torso"))
    add("Spine", "LowerBack", o("Spine"))
    add("Spine1", "Spine", o("Chest"))
    add("Neck", "Spine1", o("Neck"))
    add("Neck1", "Neck", o("Head", 0.5))
    add("Head", "Neck1", o("Head", 0.5))
    for s, side in (("L", "Left"), ("R", "Right")):
        add(f"{side}Shoulder", "Spine1", o(f"{s}_Thorax"))
        add(f"{side}Arm", f"{side}Shoulder", o(f"{s}_Shoulder"))
        add(f"{side}ForeArm", f"{side}Arm", o(f"{s}_Elbow"))
        add(f"{side}Hand", f"{side}ForeArm", o(f"{s}_Wrist"))
    return j


def test_cmu_rig_zero_pose_is_our_rest_pose(tmp_path):
    path = tmp_path / "cmu_tpose.bvh"
    path.write_text(_bvh_text(_cmu_joints(np.random.default_rng(13)), frames=3, frame_time=1 / 120))
    clip = load_motion(path)
    assert clip.meta["skeleton"] == "cmu" and clip.num_frames == 1  # 3 frames at 120 Hz -> 1 at 30 Hz
    assert np.abs(clip.qpos[:, 7:]).max() < 0.15
    assert rot.quat_angle_between(clip.qpos[0, 3:7], np.array([1.0, 0, 0, 0])).max() < 0.1  # faces +x
    assert abs(clip.foot_lowest_z()[0]) < 1e-6
    assert clip.meta["retarget_scale"] == pytest.approx(2.54 / 100 / 1.07, rel=0.05)


def test_cmu_rig_knee_bend_is_y_flexion(tmp_path):
    joints = _cmu_joints(np.random.default_rng(14))
    ncols = sum(len(j[3]) for j in joints)
    values = np.zeros((1, ncols))
    values[:, :3] = joints[0][2]
    names = [j[0] for j in joints]
    start = 6 + 3 * (names.index("LeftLeg") - 1)
    values[0, start + 2] = 40.0  # Xrotation of LeftLeg: BVH x is the subject's left, so a knee bend
    path = tmp_path / "cmu_knee.bvh"
    path.write_text(_bvh_text(joints, values=values))
    clip = load_motion(path)
    knee = hinges(clip, "L_Knee")[0]
    assert knee[1] == pytest.approx(np.deg2rad(40), abs=0.1)
    assert abs(knee[0]) < 0.15 and abs(knee[2]) < 0.15


# ===== our SMPL BVH ============================================================================
def test_smpl_bvh_round_trip_bandai(data_dir, tmp_path):
    clip = load_motion(data_dir / "bandai" / WALKS[0])
    out = tmp_path / "walk_smpl.bvh"
    save_motion(clip, out)
    assert read_bvh(out).skeleton.names == list(MUJOCO_NAMES)
    back = load_motion(out)
    assert back.meta["skeleton"] == "smpl" and back.fps == 30.0
    assert back.num_frames == clip.num_frames
    np.testing.assert_allclose(back.joint_positions(), clip.joint_positions(), atol=1e-4, rtol=0)


def test_smpl_bvh_round_trip_random(tmp_path):
    clip = MotionClip(random_qpos(np.random.default_rng(15), 20), fps=30.0)
    save_motion(clip, tmp_path / "r.bvh")
    back = load_motion(tmp_path / "r.bvh")
    np.testing.assert_allclose(back.joint_positions(), clip.joint_positions(), atol=1e-4, rtol=0)
    assert quat_close_up_to_sign(back.joint_quaternions(), clip.joint_quaternions(), 1e-5)


# ===== io ======================================================================================
def test_load_motion_errors(tmp_path):
    (tmp_path / "x.txt").write_text("hello")
    with pytest.raises(KinpolyError, match="unsupported") as exc:
        load_motion(tmp_path / "x.txt")
    assert "x.txt" in str(exc.value)
    with pytest.raises(KinpolyError, match="not found"):
        load_motion(tmp_path / "missing.bvh")
    with pytest.raises(KinpolyError, match="not found"):
        load_motion(tmp_path / "missing.npz")
    np.savez(tmp_path / "odd.npz", a=np.zeros(3), b=np.ones(2))
    with pytest.raises(KinpolyError, match="unrecognised npz") as exc:
        load_motion(tmp_path / "odd.npz")
    assert "odd.npz" in str(exc.value)


def test_clip_npz_round_trip_is_lossless(tmp_path):
    clip = MotionClip(random_qpos(np.random.default_rng(16), 8), fps=30.0, name="r", meta={"style": "happy"})
    save_motion(clip, tmp_path / "c.npz", fmt="clip")
    back = load_motion(tmp_path / "c.npz")
    np.testing.assert_array_equal(back.qpos, clip.qpos)
    assert back.meta == {"style": "happy"} and back.name == "r"


def test_unnamed_clip_npz_reads_with_its_file_name(tmp_path):
    save_motion(MotionClip(random_qpos(np.random.default_rng(17), 4), fps=30.0), tmp_path / "walk_07.npz", fmt="clip")
    assert load_motion(tmp_path / "walk_07.npz").name == "walk_07"  # rows of `uhc eval` need a name


def test_save_motion_rejects_bad_targets(tmp_path):
    clip = MotionClip(random_qpos(np.random.default_rng(17), 2))
    with pytest.raises(KinpolyError):
        save_motion(clip, tmp_path / "x.txt")
    with pytest.raises(KinpolyError):
        save_motion(clip, tmp_path / "x.npz", fmt="fbx")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("suffix,fmt", [(".npz", None), (".npz", "clip"), (".npz", "world_joints")])
def test_save_motion_never_leaves_partial_npz(tmp_path, monkeypatch, suffix, fmt):
    clip = MotionClip(random_qpos(np.random.default_rng(18), 5))

    def boom(f, **arrays):
        f.write(b"PK\x03\x04 partial")
        raise OSError("disk full")

    monkeypatch.setattr(np, "savez", boom)
    dest = tmp_path / f"out{suffix}"
    with pytest.raises(OSError, match="disk full"):
        save_motion(clip, dest, fmt=fmt)
    assert not dest.exists()
    assert list(tmp_path.iterdir()) == []  # no temporary file left behind either


def test_save_motion_never_leaves_partial_bvh(tmp_path, monkeypatch):
    clip = MotionClip(random_qpos(np.random.default_rng(19), 5))
    dest = tmp_path / "out.bvh"
    dest.write_text("old content")
    import kinpoly.motion.bvh as bvh_mod

    def fail_fsync(fd):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(bvh_mod.os, "fsync", fail_fsync)
    with pytest.raises(KinpolyError, match="out.bvh"):
        save_motion(clip, dest)
    assert dest.read_text() == "old content"  # the old file is untouched
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.bvh"]


@pytest.mark.parametrize("name,fmt", [("bad.bvh", None), ("bad.npz", "amass"), ("bad.npz", "clip"),
                                      ("bad.npz", "world_joints")])
def test_save_motion_invalid_clip_writes_nothing(tmp_path, name, fmt):
    clip = MotionClip(random_qpos(np.random.default_rng(20), 5))
    clip.qpos[2, 9] = np.nan  # corrupted after validation
    with pytest.raises(KinpolyError, match=name):
        save_motion(clip, tmp_path / name, fmt=fmt)
    assert list(tmp_path.iterdir()) == []


def test_paths_are_path_like(tmp_path):
    clip = MotionClip(random_qpos(np.random.default_rng(21), 3))
    save_motion(clip, str(tmp_path / "s.npz"))
    assert isinstance(load_motion(str(tmp_path / "s.npz")), MotionClip)
    assert Path(tmp_path / "s.npz").stat().st_size > 0


def test_bandai_fixed_twists_agree_with_the_per_clip_rule_on_walks(data_dir):
    # The rig's twist table was read off the per-clip rule; on plain walking both must give one pose.
    import dataclasses

    from kinpoly.motion.retarget import BANDAI, retarget_bvh

    auto = dataclasses.replace(BANDAI, twists={})
    for rel in WALKS:
        motion = read_bvh(data_dir / "bandai" / rel)
        fixed, free = retarget_bvh(motion, BANDAI), retarget_bvh(motion, auto)
        np.testing.assert_allclose(fixed.qpos, free.qpos, atol=1e-9)
