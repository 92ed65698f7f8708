"""Step sequences: real walking edited into stepping up onto the step box (feet on its top, pelvis risen)."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from kinpoly.geometry import rotations as rot
from kinpoly.humanoid.fk import forward_kinematics_np, geom_lowest_z
from kinpoly.humanoid.skeleton import MUJOCO_NAMES, NQ
from kinpoly.metrics.interaction import step_success
from kinpoly.motion.io import load_motion
from kinpoly.scene.objects import STEP_BOX_HALF
from kinpoly.sim.replay import kinematic_replay
from kinpoly.sim.simulator import HumanoidSim
from kinpoly.synth.common import SynthSkip, max_joint_accel
from kinpoly.humanoid.ik import LEGS, hinge_limits
from kinpoly.synth.mirror import mirror_clip
from kinpoly.synth.step import TOP, footfalls, synth_step

CLIPS = ("dataset-2_walk_normal_001", "dataset-1_walk_giant_002")
FEET = {side: [MUJOCO_NAMES.index(f"{side}_{b}") for b in ("Ankle", "Toe")] for side in "LR"}
#: 1.5 x the real walk's largest joint acceleration: synth_step skips a step-up that exceeds it; what it
#: adds is the pelvis rising by the box height and the swing feet lifted over the edge (a rise of about
#: 0.4 m within about 0.3 s), on the order of the walk's own heel-strike accelerations
MAX_ACCEL_RATIO = 1.5


def _bandai(data_dir, name):
    return load_motion(data_dir / "bandai" / name.split("_")[0] / f"{name}.bvh")


@pytest.fixture(scope="module", params=[(CLIPS[0], False), (CLIPS[1], False), (CLIPS[0], True)],
                ids=["normal", "giant", "normal-mirrored"])
def stepped(request, data_dir):
    name, mirrored = request.param
    clip = _bandai(data_dir, name)
    if mirrored:
        clip = mirror_clip(clip)
    return clip, synth_step(clip, np.random.default_rng(1))


def _stance_frames(seq):
    """{side: frames} of each foot's stance on the box, and the lowest geom point (T, 24) per frame."""
    pos, mats = forward_kinematics_np(seq.qpos)
    stance = {side: np.arange(first, last + 1) for side, (first, last) in seq.meta["stance_on_box"].items()}
    return stance, geom_lowest_z(pos, mats)


def test_labelled_synthetic_step_with_the_release_box(stepped):
    _, seq = stepped
    assert seq.action == "step" and seq.object_class == "step_box" and seq.synthetic
    np.testing.assert_allclose(seq.object_size, STEP_BOX_HALF)
    np.testing.assert_allclose(seq.object_pose, seq.object_pose[:1].repeat(seq.num_frames, 0))  # static
    assert seq.object_pose[0, 2] == 0.0
    np.testing.assert_allclose(rot.remove_yaw(seq.object_pose[:1, 3:]), [[1.0, 0, 0, 0]], atol=1e-12)
    assert 0 < seq.meta["step_frame"] < seq.meta["second_step_frame"] < seq.num_frames
    first = seq.meta["first_foot"]
    assert seq.meta["stance_on_box"][first][0] == seq.meta["step_frame"]


def test_feet_rest_on_the_top_at_their_stance_frames(stepped):
    _, seq = stepped
    stance, low = _stance_frames(seq)
    assert set(stance) == {"L", "R"}
    for side, frames in stance.items():
        gap = low[frames][:, FEET[side]].min(axis=1) - TOP
        assert np.abs(gap).max() <= 0.02, f"{side} foot up to {np.abs(gap).max() * 1000:.1f} mm off the top"
        assert gap.min() >= -0.005  # not sinking into it
        # on the top, inside its edges
        pos, _ = forward_kinematics_np(seq.qpos[frames])
        local = rot.quat_apply_inverse(seq.object_pose[0, 3:], pos[:, FEET[side][0]] - seq.object_pose[0, :3])
        assert np.all(np.abs(local[:, :2]) < np.array(STEP_BOX_HALF[:2]))
    recorded = seq.meta["checks"]["foot_contact_gap_mm"]
    assert abs(recorded["max"]) <= 20.0 and abs(recorded["min"]) <= 20.0


def test_no_foot_passes_through_the_box_and_the_walker_steps_up(stepped):
    _, seq = stepped
    sim = HumanoidSim(objects=(seq.scene_object(),))
    model, data, layout = sim.model, sim.data, sim.layout
    deepest = np.zeros(seq.num_frames)
    for t in range(seq.num_frames):
        data.qpos[:NQ] = seq.qpos[t]
        mujoco.mj_fwdPosition(model, data)
        # box contacts only: penetration of any body into the box (its side or top)
        box_geoms = layout.geom_object >= 0
        for i in range(data.ncon):
            g1, g2 = data.contact.geom[i]
            if box_geoms[g1] or box_geoms[g2]:
                deepest[t] = max(deepest[t], -data.contact.dist[i])
    assert deepest.max() < 0.005, f"{deepest.max() * 1000:.1f} mm into the box at frame {int(deepest.argmax())}"
    replay = kinematic_replay(seq.clip(), (seq.scene_object(),))
    on_box = replay.object_contact["step_box"]
    feet = [MUJOCO_NAMES.index(n) for n in ("L_Ankle", "L_Toe", "R_Ankle", "R_Toe")]
    assert not on_box[:seq.meta["step_frame"] - 1].any()  # nothing touches it before the first footfall
    assert not np.delete(on_box, feet, axis=1).any()  # only the feet ever do
    assert step_success(seq.qpos[:, 2], on_box[:, feet].any(axis=1), fell=False)


def test_pelvis_rises_by_the_box_height(stepped):
    _, seq = stepped
    assert seq.meta["root_rise_m"] == pytest.approx(TOP, abs=0.05)
    start = seq.qpos[:seq.meta["step_frame"], 2]
    assert seq.qpos[-1, 2] - np.median(start) == pytest.approx(TOP, abs=0.06)
    assert np.all(np.diff(seq.qpos[seq.meta["step_frame"]:, 2]) > -0.02)  # climbs, no drop


def test_plausibility_and_smoothness_against_the_source(stepped):
    clip, seq = stepped
    c = seq.meta["checks"]
    assert c["fs_mm"] <= 1.2 * c["source_fs_mm"] + 1.0
    assert c["pt_mm"] <= c["source_pt_mm"] + 1.0
    source_accel = max_joint_accel(clip.qpos[:seq.num_frames], clip.fps)
    assert c["source_max_accel"] == pytest.approx(source_accel, abs=0.01)
    assert c["max_accel"] <= MAX_ACCEL_RATIO * source_accel
    assert c["max_accel_ratio"] <= MAX_ACCEL_RATIO


def test_leg_hinges_stay_inside_the_joint_limits(stepped):
    clip, seq = stepped
    for body in LEGS:
        k = 7 + 3 * (MUJOCO_NAMES.index(body) - 1)
        lim = hinge_limits(body)
        h = seq.qpos[:, k:k + 3]
        edited = np.abs(h - clip.qpos[:seq.num_frames, k:k + 3]).max(axis=1) > 1e-12
        assert np.all(h[edited] >= lim[:, 0] - 1e-9) and np.all(h[edited] <= lim[:, 1] + 1e-9), body
    upper = np.arange(7 + 3 * (MUJOCO_NAMES.index("Torso") - 1), NQ)  # torso, head and arms are the walk's
    np.testing.assert_array_equal(seq.qpos[:, upper], clip.qpos[:seq.num_frames, upper])


def test_footfalls_alternate_and_last_like_steps(data_dir):
    clip = _bandai(data_dir, CLIPS[0])
    falls = footfalls(clip.qpos, clip.fps)
    walking = [f for f in falls if f.down > 30]
    assert len(walking) >= 10
    assert all(a.side != b.side for a, b in zip(walking, walking[1:]))
    durations = np.array([f.up - f.down for f in walking[:-1]]) / clip.fps
    assert np.all((durations > 0.3) & (durations < 0.9))


def test_unsuitable_clips_are_skipped(data_dir):
    rng = np.random.default_rng(0)
    with pytest.raises(SynthSkip, match="shorter than"):
        synth_step(_bandai(data_dir, "dataset-1_walk_normal_002"), rng)  # 1 s
    with pytest.raises(SynthSkip, match="not walking forward"):
        synth_step(_bandai(data_dir, "dataset-1_walk-back_active_001"), rng)
    with pytest.raises(SynthSkip, match="short"):  # strides too long for a 0.8 m box
        synth_step(_bandai(data_dir, "dataset-2_walk_masculine_001"), rng)
