"""Retarget BVH skeletons onto the SMPL humanoid through world-space joint orientations.

Local Euler angles of another rig mean nothing to ours (the Bandai rig's bones lie along local x, so its
zero pose is not a T-pose), so retargeting goes through world orientations:

1. **Calibration.** In the BVH zero pose every joint frame is world-aligned. For each mapped SMPL joint
   we find the world rotation ``T_b`` that turns the BVH joint ``b`` from its zero pose into the SMPL
   rest (T-)pose: its bone to the next mapped joint is swung onto the SMPL rest bone (a minimal rotation,
   so no twist is invented); the pelvis and chest, which have several children, are aligned with two
   directions (up the spine, and across the hips / shoulders). Leaves keep their parent's calibration.
2. **Per frame.** SMPL world rotation ``R_j = C R_b(t) T_b^T C^T`` (``C``: the BVH world axes into ours,
   e.g. Y-up to Z-up). Unmapped SMPL joints (the Bandai rig has no SMPL Spine or hands) copy their
   parent's world rotation, so their local rotation is the identity.
3. **Root path** scaled by SMPL leg length / BVH leg length (this also converts cm to m), then the clip is
   ground-aligned (the lowest foot geom touches z = 0 at the first frame), except for our own rig.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from kinpoly.errors import KinpolyError
from kinpoly.geometry.rotations import axis_angle_to_matrix as axis_angle_matrix
from kinpoly.humanoid.skeleton import BODIES, MUJOCO_NAMES, MUJOCO_PARENTS
from kinpoly.motion.bvh import BvhMotion, read_bvh
from kinpoly.motion.clearance import SWING_CLEARANCE_M, swing_clearance
from kinpoly.motion.clip import DEFAULT_FPS, MotionClip, qpos_from_world_rotations

#: BVH world axes -> our Z-up world (x forward, y left, z up) for a Y-up rig facing +z with left at +x.
Y_UP_TO_Z_UP = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])


@dataclass(frozen=True)
class SkeletonMap:
    """How one BVH rig maps onto the SMPL humanoid: SMPL body name -> BVH joint name, and world axes."""

    name: str
    joints: dict[str, str]
    axes: tuple[tuple[float, ...], ...] = tuple(map(tuple, Y_UP_TO_Z_UP))
    ground_align: bool = True  # False keeps the file's world heights (our own exports)
    #: quarter turns about the bone, per SMPL body, fixed for the rig (see ``_resolve_twist``); bodies
    #: not listed are resolved per clip
    twists: dict[str, int] = field(default_factory=dict)
    #: SMPL bodies calibrated with their nearest mapped ancestor's rotation instead of by their bone: where
    #: the rig's bone and SMPL's mean-shape bone point different ways on the same person (Bandai's
    #: neck -> head bone is upright, SMPL's leans ~38 degrees forward; its chest -> neck bone leans
    #: forward), aligning the bones tilts the chest and head by that much (a walker looking at the sky)
    with_parent: tuple[str, ...] = ()

    def matches(self, bvh_names: list[str]) -> bool:
        return all(j in bvh_names for j in self.joints.values())


BANDAI = SkeletonMap("bandai", {
    "Pelvis": "Hips", "L_Hip": "UpperLeg_L", "L_Knee": "LowerLeg_L", "L_Ankle": "Foot_L",
    "L_Toe": "Toes_L", "R_Hip": "UpperLeg_R", "R_Knee": "LowerLeg_R", "R_Ankle": "Foot_R",
    "R_Toe": "Toes_R", "Torso": "Spine", "Chest": "Chest", "Neck": "Neck", "Head": "Head",
    "L_Thorax": "Shoulder_L", "L_Shoulder": "UpperArm_L", "L_Elbow": "LowerArm_L", "L_Wrist": "Hand_L",
    "R_Thorax": "Shoulder_R", "R_Shoulder": "UpperArm_R", "R_Elbow": "LowerArm_R", "R_Wrist": "Hand_R",
}, twists={
    # The per-clip choice over all 652 shared Bandai clips: unanimous for legs, torso and collars; the
    # majority (>= 75%) for neck/head and arms, whose twist a clip with raised or twisted arms blurs.
    # The pattern is the rig's: its right side is its left turned half a turn about the bone.
    "L_Hip": 0, "L_Knee": 0, "L_Ankle": 1, "L_Toe": 1, "R_Hip": 2, "R_Knee": 2, "R_Ankle": 1,
    "R_Toe": 1, "Torso": 3, "L_Thorax": 0, "L_Shoulder": 0, "L_Elbow": 0,
    "L_Wrist": 0, "R_Thorax": 2, "R_Shoulder": 2, "R_Elbow": 2, "R_Wrist": 2,
}, with_parent=("Chest", "Neck", "Head"))

# The CMU mocap skeleton as commonly distributed in BVH (Hips, LowerBack, Spine, Spine1, ...).
CMU = SkeletonMap("cmu", {
    "Pelvis": "Hips", "L_Hip": "LeftUpLeg", "L_Knee": "LeftLeg", "L_Ankle": "LeftFoot",
    "L_Toe": "LeftToeBase", "R_Hip": "RightUpLeg", "R_Knee": "RightLeg", "R_Ankle": "RightFoot",
    "R_Toe": "RightToeBase", "Torso": "LowerBack", "Spine": "Spine", "Chest": "Spine1",
    "Neck": "Neck", "Head": "Head", "L_Thorax": "LeftShoulder", "L_Shoulder": "LeftArm",
    "L_Elbow": "LeftForeArm", "L_Wrist": "LeftHand", "R_Thorax": "RightShoulder",
    "R_Shoulder": "RightArm", "R_Elbow": "RightForeArm", "R_Wrist": "RightHand",
})

# Our own skeleton as written by ``smpl_bvh`` (its zero pose is our rest pose).
SMPL = SkeletonMap("smpl", {n: n for n in MUJOCO_NAMES}, ground_align=False,
                   twists={n: 0 for n in MUJOCO_NAMES})

SKELETON_MAPS: dict[str, SkeletonMap] = {m.name: m for m in (SMPL, BANDAI, CMU)}

# Which SMPL child defines each joint's bone (first mapped one is used), and the across-body pairs that
# fix the twist of joints with several children.
_PRIMARY_CHILD = {
    "Pelvis": ("Torso", "Spine", "Chest"), "L_Hip": ("L_Knee",), "L_Knee": ("L_Ankle",),
    "L_Ankle": ("L_Toe",), "R_Hip": ("R_Knee",), "R_Knee": ("R_Ankle",), "R_Ankle": ("R_Toe",),
    "Torso": ("Spine", "Chest"), "Spine": ("Chest",), "Chest": ("Neck",), "Neck": ("Head",),
    "L_Thorax": ("L_Shoulder",), "L_Shoulder": ("L_Elbow",), "L_Elbow": ("L_Wrist",),
    "L_Wrist": ("L_Hand",), "R_Thorax": ("R_Shoulder",), "R_Shoulder": ("R_Elbow",),
    "R_Elbow": ("R_Wrist",), "R_Wrist": ("R_Hand",),
}
_ACROSS = {"Pelvis": ("L_Hip", "R_Hip"), "Chest": ("L_Thorax", "R_Thorax")}


def detect_skeleton(motion: BvhMotion, path=None) -> SkeletonMap:
    names = list(motion.skeleton.names)
    for m in SKELETON_MAPS.values():
        if m.matches(names):
            return m
    raise KinpolyError(f"unknown skeleton: joint names {names[:6]}... match none of the known rigs "
                       f"({', '.join(SKELETON_MAPS)}); add a SkeletonMap for it", path)


@functools.lru_cache(maxsize=1)
def _smpl_rest_world() -> np.ndarray:
    """World positions (24, 3) of our bodies in the rest pose, MuJoCo order (pelvis at the origin)."""
    pos = np.zeros((len(BODIES), 3))
    for k in range(1, len(BODIES)):
        pos[k] = pos[MUJOCO_PARENTS[k]] + np.asarray(BODIES[k].pos)
    pos.setflags(write=False)  # cached and shared
    return pos


def _minimal_rotation(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation taking direction ``a`` onto direction ``b`` (3x3)."""
    a, b = a / np.linalg.norm(a), b / np.linalg.norm(b)
    v, c = np.cross(a, b), float(a @ b)
    if c < -1 + 1e-9:  # opposite: half turn about any axis perpendicular to a
        axis = np.cross(a, [1.0, 0, 0] if abs(a[0]) < 0.9 else [0, 1.0, 0])
        axis /= np.linalg.norm(axis)
        return 2 * np.outer(axis, axis) - np.eye(3)
    vx = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + vx + vx @ vx / (1 + c)


def _two_vector_rotation(a1, a2, b1, b2) -> np.ndarray:
    """Rotation taking a1 exactly onto b1 and a2 as close as possible onto b2."""
    def frame(u, w):
        x = u / np.linalg.norm(u)
        z = np.cross(x, w)
        z /= np.linalg.norm(z)
        return np.stack([x, np.cross(z, x), z], axis=1)

    return frame(b1, b2) @ frame(a1, a2).T


@functools.lru_cache(maxsize=None)
def _quarter_twists(k: int) -> np.ndarray:
    """(4, 3, 3) rotations by 0, 90, 180, 270 degrees about body k's bone in its rest frame (towards
    its main child; for leaves, along its own offset)."""
    rest = _smpl_rest_world()
    child = _PRIMARY_CHILD.get(MUJOCO_NAMES[k], ())
    d = rest[MUJOCO_NAMES.index(child[0])] - rest[k] if child else np.asarray(BODIES[k].pos)
    d = d / np.linalg.norm(d)
    return axis_angle_matrix(d[None] * (np.arange(4)[:, None] * np.pi / 2))


def _resolve_twist(parent_rot: np.ndarray, rot: np.ndarray, k: int) -> int:
    """The quarter turn (0-3) about body k's own bone that keeps its local rotations smallest over the
    clip.

    The zero-pose calibration fixes each bone's direction exactly but not its twist: a rig whose joint
    frames differ from their parents' by quarter turns (the Bandai rig's right side and spine do) would
    otherwise give constant 90/180-degree twists between neighbours. Rigs build their frames from axis
    permutations, so only quarter turns are considered. A clip can blur the choice (raised, twisted
    arms), so known rigs fix it in ``SkeletonMap.twists`` and this runs only for rigs that do not.
    """
    local = np.swapaxes(parent_rot, -1, -2) @ rot  # (T, 3, 3)
    # trace(local @ Q) for each quarter turn Q: larger trace = smaller local rotation angle
    cos = (np.einsum("tij,qji->tq", local, _quarter_twists(k)) - 1.0) / 2.0
    return int(np.argmin(np.arccos(np.clip(cos, -1.0, 1.0)).mean(axis=0)))


def calibrate(motion: BvhMotion, smap: SkeletonMap) -> dict[str, np.ndarray]:
    """World rotation (BVH axes) of each mapped BVH joint in the SMPL rest pose; see the module doc."""
    sk = motion.skeleton
    zero = _zero_pose_world(sk)
    axes = np.asarray(smap.axes)
    smpl = _smpl_rest_world() @ axes  # our rest positions expressed in BVH world axes (rows @ C)
    idx = {n: MUJOCO_NAMES.index(n) for n in MUJOCO_NAMES}
    bvh = {n: sk.names.index(b) for n, b in smap.joints.items()}
    calib: dict[str, np.ndarray] = {}
    for name in MUJOCO_NAMES:
        if name not in bvh:
            continue
        child = next((c for c in _PRIMARY_CHILD.get(name, ()) if c in bvh), None)
        if child is None or name in smap.with_parent:  # leaf: keep the nearest mapped ancestor's
            ancestor = _mapped_ancestor(name, bvh)
            calib[name] = calib[ancestor] if ancestor else np.eye(3)
            continue
        d_bvh = zero[bvh[child]] - zero[bvh[name]]
        d_smpl = smpl[idx[child]] - smpl[idx[name]]
        if np.linalg.norm(d_bvh) < 1e-9:
            raise KinpolyError(f"BVH joints {smap.joints[name]} and {smap.joints[child]} coincide in the "
                               "zero pose; cannot calibrate the retargeting")
        if name in _ACROSS and all(a in bvh for a in _ACROSS[name]):
            left, right = _ACROSS[name]
            calib[name] = _two_vector_rotation(d_bvh, zero[bvh[left]] - zero[bvh[right]],
                                               d_smpl, smpl[idx[left]] - smpl[idx[right]])
        else:
            calib[name] = _minimal_rotation(d_bvh, d_smpl)
    return calib


def _mapped_ancestor(name: str, mapped) -> str | None:
    """The nearest ancestor of SMPL body ``name`` that the rig maps (None for the root)."""
    k = MUJOCO_PARENTS[MUJOCO_NAMES.index(name)]
    while k >= 0 and MUJOCO_NAMES[k] not in mapped:
        k = MUJOCO_PARENTS[k]
    return MUJOCO_NAMES[k] if k >= 0 else None


def _zero_pose_world(sk) -> np.ndarray:
    """World joint positions of a BVH skeleton with all rotations zero (offsets only)."""
    pos = np.zeros((len(sk.names), 3))
    for j, p in enumerate(sk.parents):
        pos[j] = sk.offsets[j] if p < 0 else pos[p] + sk.offsets[j]
    return pos


def _leg_length_bvh(sk, smap: SkeletonMap) -> float:
    zero = _zero_pose_world(sk)
    j = {n: sk.names.index(b) for n, b in smap.joints.items()}
    return float(np.mean([np.linalg.norm(zero[j[f"{s}_Knee"]] - zero[j[f"{s}_Hip"]])
                          + np.linalg.norm(zero[j[f"{s}_Ankle"]] - zero[j[f"{s}_Knee"]]) for s in "LR"]))


def _leg_length_smpl() -> float:
    r = _smpl_rest_world()
    i = MUJOCO_NAMES.index
    return float(np.mean([np.linalg.norm(r[i(f"{s}_Knee")] - r[i(f"{s}_Hip")])
                          + np.linalg.norm(r[i(f"{s}_Ankle")] - r[i(f"{s}_Knee")]) for s in "LR"]))


def retarget_bvh(motion: BvhMotion, smap: SkeletonMap | None = None, path=None,
                 fps: float = DEFAULT_FPS, clearance: float = SWING_CLEARANCE_M) -> MotionClip:
    """Retarget a parsed BVH motion onto the SMPL humanoid; returns a ground-aligned clip at ``fps``
    whose swinging feet clear the stance level by ``clearance`` metres (``motion.clearance``; 0: off;
    ground-aligned rigs only). ``meta["swing_clearance"]``: the frames edited and the largest lift."""
    smap = detect_skeleton(motion, path) if smap is None else smap
    calib = calibrate(motion, smap)
    axes = np.asarray(smap.axes)
    world_pos, world_rot = motion.world_transforms()
    sk = motion.skeleton
    T = world_pos.shape[0]
    rot_out = np.empty((T, len(BODIES), 3, 3))
    twist: dict[str, np.ndarray] = {}  # the quarter turn applied to each mapped body
    for k, name in enumerate(MUJOCO_NAMES):
        if name in smap.joints:
            b = sk.names.index(smap.joints[name])
            rot_out[:, k] = axes @ world_rot[:, b] @ calib[name].T @ axes.T
            twist[name] = np.eye(3)
            if name in smap.with_parent:  # the ancestor's calibration, so its twist too
                twist[name] = twist[_mapped_ancestor(name, smap.joints)]
            elif k > 0 and name not in _ACROSS:
                quarter = smap.twists.get(name)
                if quarter is None:
                    quarter = _resolve_twist(rot_out[:, MUJOCO_PARENTS[k]], rot_out[:, k], k)
                twist[name] = _quarter_twists(k)[quarter]
            rot_out[:, k] = rot_out[:, k] @ twist[name]
        else:
            rot_out[:, k] = rot_out[:, MUJOCO_PARENTS[k]]
    scale = _leg_length_smpl() / _leg_length_bvh(sk, smap)
    root = world_pos[:, sk.names.index(smap.joints["Pelvis"])] @ axes.T * scale
    qpos = qpos_from_world_rotations(root, rot_out)
    name = Path(path).stem if path is not None else ""
    clip = MotionClip(qpos, fps=motion.fps, name=name, source_format="bvh",
                      source_path=str(path or ""), meta={"skeleton": smap.name, "retarget_scale": scale})
    clip = clip.resampled(fps)
    if not smap.ground_align:
        return clip
    clip = clip.ground_aligned()
    if clearance > 0:
        qpos, info = swing_clearance(clip.qpos, clip.fps, margin=clearance)
        clip = replace(clip, qpos=qpos, meta={**clip.meta, "swing_clearance": {"margin_m": clearance, **info}})
    return clip


def read_bvh_clip(path: str | Path, skeleton: str | None = None, fps: float = DEFAULT_FPS) -> MotionClip:
    """Read a BVH file and retarget it (rig auto-detected unless ``skeleton`` names one)."""
    motion = read_bvh(path)
    if skeleton is not None and skeleton not in SKELETON_MAPS:
        raise KinpolyError(f"unknown skeleton {skeleton!r}; known: {sorted(SKELETON_MAPS)}", path)
    return retarget_bvh(motion, SKELETON_MAPS.get(skeleton) if skeleton else None, path, fps)
