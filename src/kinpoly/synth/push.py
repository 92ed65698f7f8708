"""``push`` sequences: real walking edited into pushing the push box along the floor.

No capture of box pushing is available here (``shared/data/README.md``), so a push is made from a real
walking clip (Bandai ``walk``), whose footfalls are kept:

* **speed**: pushing is slow; a clip whose median speed exceeds ``max_speed`` is slowed down by
  resampling it in time (a stretch of at most ``max_stretch``, so the gait stays believable), and a
  faster one is skipped (``SynthSkip``), as are clips shorter than ``min_duration_s``, clips that do
  not walk forward (the pelvis facing the direction of travel) and clips that turn more than
  ``max_turn_deg`` after the contact. The sequence ends where the walk slows to a stop
  (``min_speed_fraction``).
* **the box** (the release's push box: 0.3 x 0.38 x 0.24 m, 1 kg, pivot on the floor) stands ahead of
  the walker and waits there. At the contact frame (drawn in ``contact_s``) the hands meet its rear
  face; from then on the box is carried along the walker's smoothed path (``common.walk_path``), its
  rear face just beyond the reach of the feet and knees, its yaw following the heading. It starts from
  rest: over ``absorb_s`` its velocity grows (``smootherstep``) from zero to the walker's, so the arms,
  which met it that much farther ahead, give by as much while it gets going.
* **the posture**: the box is 24 cm tall, far below the hands of an upright walker, so reaching its
  rear face means stooping, the way people push a low box along the floor. Leg, spine and arm IK
  (``humanoid.ik.solve_ik``) with the pelvis lowered by ``crouch`` (the first level at which the hands
  reach) puts the hands on the face (``hand_height`` up it, ``hand_spread`` apart) and keeps the feet
  where the real feet were (three points each, so the walk keeps its footfalls while the knees bend);
  the regularization lets the spine bend forward freely but hardly twist, the knees bend only forward,
  and the shoulders' middle hinge stays off its gimbal lock (``max_shoulder_x``). One posture is
  solved first around the contact and starts every frame's solve, so no frame settles in another arm
  configuration. The head tilts back by a fraction (``gaze_lift``) of the added spine flexion, so the
  walker looks ahead at the box rather than at its feet.
* **the glide**: over the ``blend_s`` before the contact every joint slerps (``common.blend_poses``,
  ``smootherstep`` weights) from the real walk into that posture while the hands follow their own path
  from the real swinging hands to the face, bowed forward past the thighs (``hand_bow``), and the feet
  stay put: the walker approaches with natural arms and bends down to the box in one motion.
* **checks**: a push whose hands end farther than ``max_gap_mm`` from the face, or whose largest joint
  acceleration exceeds ``max_accel_ratio`` times the real walk's, is skipped.

``meta["checks"]`` holds ``physics_checks`` (the box at each frame's pose) and ``hand_contact_gap_mm``
(signed distance of each hand geom's surface from the box over the contact frames: median, max, min).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from kinpoly.geometry import rotations as rot
from kinpoly.humanoid.fk import forward_kinematics_np, geom_extent
from kinpoly.humanoid.hinges import HINGE_ORDERS
from kinpoly.humanoid.ik import (ARMS, KNEE_LIMITS, KNEE_REG, LEGS, SPINE, foot_points, hinge_limits,
                                 point_positions, solve_ik)
from kinpoly.humanoid.skeleton import BODIES, MUJOCO_NAMES, MUJOCO_PARENTS
from kinpoly.motion.clip import MotionClip
from kinpoly.scene.objects import PUSH_BOX_HALF
from kinpoly.scene.sequence import EgoSequence
from kinpoly.synth.common import (SynthSkip, WalkPath, blend_poses, make_sequence, max_joint_accel,
                                  one_torch_thread, physics_checks, smootherstep, walk_path)

HANDS = ("L_Hand", "R_Hand")
WRISTS = ("L_Wrist", "R_Wrist")
FEET = foot_points("L") + foot_points("R")
_HAND_IDX = tuple(MUJOCO_NAMES.index(n) for n in HANDS)
_HAND_RADIUS = tuple(BODIES[k].geom_size[0] for k in _HAND_IDX)
#: bodies whose geoms must stay behind the box's rear face: the legs
_LEG_BODIES = tuple(MUJOCO_NAMES.index(n) for n in ("L_Knee", "L_Ankle", "L_Toe", "R_Knee", "R_Ankle", "R_Toe"))


@dataclass(frozen=True)
class PushParams:
    """How a walking clip becomes a push (defaults used by ``synth_push``)."""

    min_duration_s: float = 4.0  #: shorter clips are skipped
    max_speed: float = 1.0  #: m/s; a faster walk is slowed down to this by a time stretch ...
    max_stretch: float = 1.4  #: ... of at most this factor (faster walks are skipped)
    min_speed: float = 0.3  #: m/s; a slower median speed is not walking
    min_speed_fraction: float = 0.6  #: the sequence ends where the speed falls below this fraction of the median
    max_facing_deg: float = 40.0  #: pelvis yaw vs direction of travel (walking sideways/backwards is skipped)
    max_turn_deg: float = 35.0  #: heading change allowed between contact and the end
    contact_s: tuple[float, float] = (1.2, 2.0)  #: contact time drawn in this range (s after the start)
    blend_s: float = 0.9  #: the walker bends down and the hands glide from their swing onto the box over this time
    absorb_s: float = 0.3  #: the box takes this long to reach the walker's speed after the contact
    hand_height: tuple[float, float] = (0.18, 0.2)  #: height of the hand centres (m), drawn
    hand_bow: float = 0.1  #: the hands' path to the box bows this far (m) forward of a straight line
    hand_spread: tuple[float, float] = (0.09, 0.13)  #: lateral offset of each hand from the face centre (m)
    wrist_offset: tuple[float, float] = (0.07, 0.045)  #: each wrist joint this far behind and above its hand (m)
    #: the pelvis is lowered by the first of these (m) that lets the hands reach the box (knees bent by
    #: leg IK): long strides put the box farther ahead
    crouch: tuple[float, ...] = (0.18, 0.24, 0.3)
    reach_tol: float = 0.005  #: ... i.e. every hand within this (m) of its target
    leg_clearance: float = 0.02  #: the rear face stays this far (m) ahead of the feet and knees
    max_shoulder_x: float = np.deg2rad(70.0)  #: IK keeps the shoulders' middle hinge within this (rad)
    hand_weight: float = 10.0  #: IK weight of the hands' targets (the feet's: 1): contact is what matters
    gaze_lift: float = 0.4  #: the head tilts back by this fraction of the spine's added flexion
    max_gap_mm: float = 20.0  #: a hand farther than this from the face at any contact frame: skip
    max_accel_ratio: float = 1.5  #: a push whose largest joint acceleration exceeds the walk's by more: skip
    #: IK regularization (``solve_ik``): the spine bends forward freely, but hardly twists or leans
    #: sideways; the collars stay near their real angles
    ik_reg: tuple[tuple[str, float], ...] = (("default", 1e-4), ("Torso", 1e-3), ("Spine", 1e-3), ("Chest", 1e-3),
                                             ("Torso_y", 1e-5), ("Spine_y", 1e-5), ("Chest_y", 1e-5),
                                             ("L_Thorax", 1e-3), ("R_Thorax", 1e-3))


def _slowed(clip: MotionClip, params: PushParams) -> tuple[MotionClip, float]:
    """The clip, time-stretched so its median speed is at most ``max_speed``; and the stretch factor."""
    speed = float(np.median(walk_path(clip.qpos, clip.fps).speed))
    if speed < params.min_speed:
        raise SynthSkip(f"median speed {speed:.2f} m/s is below {params.min_speed} m/s: not walking")
    stretch = max(1.0, speed / params.max_speed)
    if stretch > params.max_stretch:
        raise SynthSkip(f"median speed {speed:.2f} m/s is too fast to slow down to a push "
                        f"({params.max_speed} m/s with a stretch of at most {params.max_stretch})")
    if stretch == 1.0:
        return clip, 1.0
    return replace(clip, fps=clip.fps / stretch).resampled(clip.fps), stretch


def _yaw_rotate(xy: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """Rotate (T, 2) vectors by yaw (T,) about z."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.stack([c * xy[:, 0] - s * xy[:, 1], s * xy[:, 0] + c * xy[:, 1]], axis=1)


def box_surface_distance(points: np.ndarray, box_pose: np.ndarray, half=PUSH_BOX_HALF) -> np.ndarray:
    """Signed distance (..., ) of world points (..., 3) from a box on the floor with pivot pose
    ``box_pose`` (..., 7) and half-sizes ``half`` (its centre ``half[2]`` above the pivot); negative
    inside."""
    centre = box_pose[..., :3] + rot.quat_apply(box_pose[..., 3:], np.array([0.0, 0.0, half[2]]))
    local = np.abs(rot.quat_apply_inverse(box_pose[..., 3:], points - centre)) - np.asarray(half)
    outside = np.linalg.norm(np.maximum(local, 0.0), axis=-1)
    return outside + np.minimum(local.max(axis=-1), 0.0)


def _carried_pose(path: WalkPath, reach: float) -> np.ndarray:
    """(T, 7) pivot poses of a box carried ``reach`` metres ahead of the smoothed walker, yawed to its
    heading."""
    pose = np.zeros((len(path.heading), 7))
    pose[:, :2] = path.centre + reach * path.direction()
    pose[:, 3:] = rot.quat_from_yaw(path.heading)
    return pose


def _box_poses(carried: np.ndarray, heading: np.ndarray, contact: int, absorb: int) -> tuple[np.ndarray, np.ndarray]:
    """Box pivot poses (T, 7), and the offset (2,) it starts ahead of the carried pose (T, 7).

    The box rests until ``contact``; then its velocity grows (``smootherstep`` over ``absorb`` frames)
    from zero to that of the carried pose, which it has caught up with by then: it starts that far
    ahead, so the arms give by that much as it gets going. Its yaw turns the same way, towards the
    unwrapped ``heading`` (T,), so a walker heading across +-180 degrees does not spin it round."""
    T = len(carried)
    u = smootherstep((np.arange(T) - contact) / max(absorb, 1))
    step = np.diff(carried[:, :2], axis=0, prepend=carried[:1, :2])
    step[:contact + 1] = 0.0
    lead = ((1.0 - u)[:, None] * step).sum(axis=0)
    pose = carried.copy()
    pose[:, :2] = carried[contact, :2] + lead + np.cumsum(u[:, None] * step, axis=0)
    pose[:, 3:] = rot.quat_from_yaw(heading[contact] + u * (heading - heading[contact]))
    return pose, lead


def _face_points(pose: np.ndarray, height: float, spread: float, wrist: tuple[float, float]) -> dict[str, np.ndarray]:
    """World targets (T, 3) of the hands and wrists pushing the rear face of the box at ``pose`` (T, 7):
    each hand body's origin (its sphere's centre) the sphere's radius behind the face, ``spread`` to the
    side, at ``height``; each wrist joint ``wrist`` = (behind, above) that, so the forearm comes from
    behind the face and not over the box."""
    out = {}
    yaw = rot.quat_yaw(pose[:, 3:])
    for hand, joint, side, radius in zip(HANDS, WRISTS, (1.0, -1.0), _HAND_RADIUS):
        for name, back, up in ((hand, 0.0, 0.0), (joint, *wrist)):
            local = np.repeat(np.array([[-PUSH_BOX_HALF[0] - radius - back, side * spread]]), len(pose), axis=0)
            out[name] = np.concatenate([pose[:, :2] + _yaw_rotate(local, yaw), np.full((len(pose), 1), height + up)],
                                       axis=1)
    return out


def _raise_gaze(qpos: np.ndarray, source: np.ndarray, heading: np.ndarray, fraction: float) -> np.ndarray:
    """Tilt the head back, about the walker's left-right axis (world horizontal, across ``heading``
    (T,)), by ``fraction`` of the flexion the edit added to the spine, so the stooped walker looks
    ahead at the box rather than at its feet. The head moves no target; its hinges stay in limits."""
    flexion = [7 + 3 * (MUJOCO_NAMES.index(n) - 1) + HINGE_ORDERS[n].index("y") for n in SPINE]
    lift = fraction * (qpos[:, flexion] - source[:, flexion]).sum(axis=1)
    left = np.stack([-np.sin(heading), np.cos(heading), np.zeros_like(heading)], axis=1)
    head = MUJOCO_NAMES.index("Head")
    _, mats = forward_kinematics_np(qpos)
    world = rot.axis_angle_to_matrix(-lift[:, None] * left) @ mats[:, head]
    local = np.swapaxes(mats[:, MUJOCO_PARENTS[head]], -1, -2) @ world
    col = 7 + 3 * (head - 1)
    lim = hinge_limits("Head")
    out = qpos.copy()
    out[:, col:col + 3] = np.clip(rot.matrix_to_euler(local, HINGE_ORDERS["Head"]), lim[:, 0], lim[:, 1])
    return out


def _ik_settings(params: PushParams) -> tuple[dict, dict]:
    """Regularization and narrowed limits of the push's IK solves (``solve_ik``)."""
    # a shoulder's middle hinge near +-90 degrees is a gimbal lock (the other two swing wildly there)
    limits = {**KNEE_LIMITS, **{f"{side}_Shoulder_x": (-params.max_shoulder_x, params.max_shoulder_x)
                                for side in "LR"}}
    return {**KNEE_REG, **dict(params.ik_reg)}, limits


def _pushing_posture(qpos: np.ndarray, targets: dict, contact: int, window: slice, crouch: float,
                     params: PushParams) -> tuple[np.ndarray, float]:
    """The pushing posture (T, 76) over ``window``, the pelvis ``crouch`` lower than in ``qpos``: hands on
    their targets, feet on theirs; and the farthest a hand stays from its target (m)."""
    lowered = qpos.copy()
    lowered[:, 2] -= crouch
    reg, limits = _ik_settings(params)

    def solve(q, frames, iters):
        return solve_ik(q[frames], {n: g[frames] for n, g in targets.items()},
                        {n: params.hand_weight for n in HANDS}, joints=ARMS + SPINE + LEGS, reg=reg,
                        limits=limits, iters=iters)

    def miss(q, frames):
        return np.max([np.linalg.norm(p - targets[n][frames], axis=1)
                       for n, p in point_positions(q, HANDS).items()], axis=0)

    # one posture for the whole push: solved first around the contact, then the start (and the
    # regularization centre) of every frame's arms and spine; started from the swinging real arms
    # instead, a frame here and there settles in another, far-off arm configuration
    first = slice(contact, min(contact + 10, len(qpos)))
    trial = solve(lowered, first, 80)
    upper = np.concatenate([np.arange(3) + 7 + 3 * (MUJOCO_NAMES.index(n) - 1) for n in ARMS + SPINE])
    lowered[:, upper] = trial[int(np.argmin(miss(trial, first))), upper]
    pushing = qpos.copy()
    pushing[window] = solve(lowered, window, 40)
    return pushing, float(miss(pushing[window], window).max())


def synth_push(clip: MotionClip, rng: np.random.Generator, params: PushParams = PushParams()) -> EgoSequence:
    """A ``push`` sequence from a real walking ``clip`` (module doc); ``SynthSkip`` if it cannot serve.

    ``meta``: ``synthetic`` True, ``time_stretch``, ``contact_frames`` [first, stop) (the hands on the
    box), ``hand_height_m``, ``crouch_m``, ``box_displacement_m`` (largest horizontal distance of the box from where
    it stood), ``checks`` = ``physics_checks`` against the (stretched) source plus
    ``hand_contact_gap_mm`` {"L_Hand", "R_Hand": {median, max, min}}.
    """
    with one_torch_thread():
        return _push(clip, rng, params)


def _push(clip: MotionClip, rng: np.random.Generator, params: PushParams) -> EgoSequence:
    if clip.duration_s < params.min_duration_s:
        raise SynthSkip(f"{clip.duration_s:.1f} s is shorter than {params.min_duration_s} s")
    source, stretch = _slowed(clip, params)
    path = walk_path(source.qpos, source.fps)
    # the push ends where the walk does: a walker slowing to a stop has no heading to carry the box along
    walking = np.nonzero(path.speed >= params.min_speed_fraction * np.median(path.speed))[0]
    source = source.trimmed(0, int(walking[-1]) + 1)
    fps, T = source.fps, source.num_frames
    path = walk_path(source.qpos, fps)
    facing = path.facing_offset_deg()
    if facing > params.max_facing_deg:
        raise SynthSkip(f"the pelvis faces {facing:.0f} deg away from the direction of travel: not walking forward")
    contact = int(round(rng.uniform(*params.contact_s) * fps))
    blend = int(round(params.blend_s * fps))
    absorb = int(round(params.absorb_s * fps))
    if contact + absorb + int(fps) > T:
        raise SynthSkip("too short to push the box for a second after the contact")
    turn = np.degrees(np.ptp(path.heading[contact:]))
    if turn > params.max_turn_deg:
        raise SynthSkip(f"the walk turns {turn:.0f} deg after the contact (at most {params.max_turn_deg})")

    pos, mats = forward_kinematics_np(source.qpos)
    # the rear face, carried ahead, must clear the legs at every frame from the glide on (the box
    # itself is never nearer: it starts out ahead of the carried pose)
    start = max(contact - blend, 0)
    ahead = np.concatenate([path.direction(), np.zeros((T, 1))], axis=1)
    legs = geom_extent(pos[start:], mats[start:], ahead[start:])[:, _LEG_BODIES].max(axis=1)
    along = np.einsum("ti,ti->t", path.centre[start:], path.direction()[start:])
    reach = float(np.max(legs - along)) + params.leg_clearance + PUSH_BOX_HALF[0]
    carried = _carried_pose(path, reach)
    box, lead = _box_poses(carried, path.heading, contact, absorb)

    # the pushing posture at every frame from the glide on: hands on the face of the box where it is
    # (from the contact) or where it will be relative to the walker (before: carried as far ahead as it
    # stands at the contact), pelvis lowered, feet where the real feet were
    height = rng.uniform(*params.hand_height)
    spread = rng.uniform(*params.hand_spread)
    reaching = carried.copy()
    reaching[:, :2] += lead
    hold = np.where((np.arange(T) < contact)[:, None], reaching, box)
    targets = _face_points(hold, height, spread, params.wrist_offset)
    targets.update(point_positions(source.qpos, FEET))
    window = slice(max(start - 2, 0), T)
    for crouch in params.crouch:
        pushing, miss = _pushing_posture(source.qpos, targets, contact, window, crouch, params)
        if miss <= params.reach_tol:
            break
    else:
        raise SynthSkip(f"the hands cannot reach the box face (short by {miss * 1000:.0f} mm even crouching "
                        f"{params.crouch[-1]} m)")
    # the glide: every joint's rotation slerps from the real walk into the posture (the spine bends, the
    # pelvis lowers); the hands then follow a path of their own from the real swinging hands to the box,
    # bowed forward past the thighs, and the feet stay where they were (arm and leg IK from the blend:
    # a slerp of the shoulders alone would swing the hands out wide and a blend of two poses that both
    # plant the feet plants them only approximately)
    w = smootherstep((np.arange(T) - start) / max(blend, 1))
    blended = blend_poses(source.qpos, pushing, w, ARMS + SPINE + LEGS)
    glide = slice(max(start - 2, 0), min(contact + 2, T))
    bow = params.hand_bow * np.sin(np.pi * w)[:, None] * ahead
    path_targets = {n: (1.0 - w[:, None]) * pos[:, MUJOCO_NAMES.index(n)] + w[:, None] * targets[n] + bow
                    for n in HANDS + WRISTS}
    path_targets.update({n: targets[n] for n in FEET})
    edited = blended.copy()
    reg, limits = _ik_settings(params)
    edited[glide] = solve_ik(blended[glide], {n: g[glide] for n, g in path_targets.items()},
                             {n: params.hand_weight for n in HANDS}, joints=ARMS + LEGS, reg=reg,
                             limits=limits)
    edited = _raise_gaze(edited, source.qpos, path.heading, params.gaze_lift)

    if max_joint_accel(edited, fps) > params.max_accel_ratio * max_joint_accel(source.qpos, fps):
        raise SynthSkip(f"the push accelerates the joints more than {params.max_accel_ratio} x the real walk")
    seq = make_sequence(f"push-{clip.name}", "push", edited, source, object_pose=box,
                        time_stretch=round(stretch, 4), contact_frames=[contact, T],
                        hand_height_m=round(height, 4), crouch_m=crouch)
    new_pos, _ = forward_kinematics_np(edited)
    gaps = {}
    for name, k, radius in zip(HANDS, _HAND_IDX, _HAND_RADIUS):
        g = (box_surface_distance(new_pos[contact:, k], box[contact:]) - radius) * 1000.0
        gaps[name] = {"median": round(float(np.median(g)), 2), "max": round(float(g.max()), 2),
                      "min": round(float(g.min()), 2)}
    worst = max(max(abs(v["max"]), abs(v["min"])) for v in gaps.values())
    if worst > params.max_gap_mm:
        raise SynthSkip(f"a hand ends up {worst:.0f} mm off the box face (at most {params.max_gap_mm})")
    seq.meta["box_displacement_m"] = round(float(np.linalg.norm(box[:, :2] - box[0, :2], axis=1).max()), 3)
    checks = physics_checks(seq, source)
    checks["hand_contact_gap_mm"] = gaps
    seq.meta["checks"] = checks
    return seq
