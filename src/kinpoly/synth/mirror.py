"""The scene symmetries used to augment real captures: left-right mirroring and rigid re-placement.

Both act on a whole ``MotionClip`` and on the object placement its ``meta`` records
(``object_pos`` (3,), ``object_quat`` (4,) wxyz), so the person and the furniture stay together
(``object_pos_captured``, the capture's own unscaled number, is left as recorded).

* ``mirror_clip`` reflects the world about its xz-plane (``y -> -y``, ``M = diag(1, -1, 1)``): every
  body's world position becomes ``M p`` and its world rotation ``M R M`` (a proper rotation again),
  and each left body takes the place of its right twin. Qpos is rebuilt from those world rotations, so
  mirroring twice gives the clip back exactly; the mirrored joint *positions* equal the reflected
  originals up to the asymmetry of the mean-shape skeleton (``skeleton_asymmetry``: at most 1.1 cm per
  bone; measured on real clips, 2 cm at most per joint and 7-8 mm on average).
* ``placed_clip`` rotates the whole scene by a yaw about the world z axis through the origin, then
  translates it horizontally.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from kinpoly.geometry import rotations as rot
from kinpoly.humanoid.skeleton import MUJOCO_NAMES, MUJOCO_PARENTS, body_offsets
from kinpoly.motion.clip import MotionClip, qpos_from_world_rotations

#: the reflection y -> -y
MIRROR = np.diag([1.0, -1.0, 1.0])


def _twin(name: str) -> str:
    if name.startswith("L_"):
        return "R_" + name[2:]
    if name.startswith("R_"):
        return "L_" + name[2:]
    return name


#: MuJoCo body k of the mirrored clip is the reflection of body ``MIRROR_BODIES[k]`` of the original
MIRROR_BODIES: np.ndarray = np.array([MUJOCO_NAMES.index(_twin(n)) for n in MUJOCO_NAMES], dtype=np.int64)


def skeleton_asymmetry() -> float:
    """Largest difference (m) between a body's rest offset and its reflected twin's: how far the
    mean-shape skeleton is from left-right symmetric, per bone."""
    off = body_offsets()
    return float(np.linalg.norm(off[1:] - off[MIRROR_BODIES[1:]] @ MIRROR, axis=1).max())


def skeleton_chain_asymmetry() -> float:
    """Bound (m) on how far a mirrored pose's joints can lie from the reflected original joints: the
    largest sum, along a chain from the pelvis, of each bone's offset asymmetry (the bones keep their
    rotations, so each bone adds at most its own asymmetry, whatever the pose)."""
    off = body_offsets()
    bone = np.linalg.norm(off - off[MIRROR_BODIES] @ MIRROR, axis=1)
    chain = np.zeros(len(off))
    for k in range(1, len(off)):
        chain[k] = chain[MUJOCO_PARENTS[k]] + bone[k]
    return float(chain.max())


def mirror_quat(q: np.ndarray) -> np.ndarray:
    """The rotation ``M R M`` of quaternions ``q`` (..., 4) wxyz: ``(w, -x, y, -z)`` (a yaw by
    ``a`` becomes a yaw by ``-a``)."""
    return np.asarray(q, dtype=np.float64) * np.array([1.0, -1.0, 1.0, -1.0])


def mirror_clip(clip: MotionClip) -> MotionClip:
    """``clip`` reflected about the world xz-plane with left and right swapped (see the module doc).

    The recorded object placement is reflected along: ``object_pos`` ``y -> -y``, ``object_quat`` as
    ``mirror_quat`` (the reflected pose of an object symmetric about its own xz-plane).
    ``meta["mirrored"]`` toggles.
    """
    pos, mats = clip.body_transforms()
    world_rot = MIRROR @ mats[:, MIRROR_BODIES] @ MIRROR  # (T, 24, 3, 3)
    qpos = qpos_from_world_rotations(pos[:, 0] @ MIRROR, world_rot)
    out = replace(clip, qpos=qpos, name=f"{clip.name}_mirror" if clip.name else "mirror")
    if "object_pos" in clip.meta:
        out.meta["object_pos"] = (np.asarray(clip.meta["object_pos"], dtype=np.float64) @ MIRROR).tolist()
    if "object_quat" in clip.meta:
        out.meta["object_quat"] = rot.quat_standardize(mirror_quat(clip.meta["object_quat"])).tolist()
    out.meta["mirrored"] = not clip.meta.get("mirrored", False)
    return out


def placed_clip(clip: MotionClip, yaw: float = 0.0, offset=(0.0, 0.0)) -> MotionClip:
    """The whole scene rotated by ``yaw`` (rad) about the world z axis through the origin, then moved
    by ``offset`` (2,) or (3,) metres (a z component is ignored: the floor stays at z = 0); the
    recorded object placement moves along. Hinge angles are unchanged."""
    shift = np.zeros(3)
    shift[:2] = np.asarray(offset, dtype=np.float64).ravel()[:2]
    return clip.rotated(yaw).translated(shift)


def draw_placement(rng: np.random.Generator, yaw: float | None = None, offset=None,
                   max_offset: float = 1.0) -> tuple[float, np.ndarray]:
    """A re-placement for ``placed_clip``: ``yaw`` (rad) and ``offset`` (2,) m as given, each drawn from
    ``rng`` when None (yaw uniform over the circle, offset uniform in ``[-max_offset, max_offset]`` per
    axis)."""
    yaw = float(rng.uniform(-np.pi, np.pi)) if yaw is None else float(yaw)
    offset = (rng.uniform(-max_offset, max_offset, size=2) if offset is None
              else np.asarray(offset, dtype=np.float64).ravel()[:2])
    return yaw, offset


def augmentation_record(clip: MotionClip, yaw: float, offset, mirror: bool) -> dict:
    """``{"yaw", "offset", "mirror"}`` for a sequence's meta: the re-placement applied, and whether the
    result is mirrored relative to the capture (``mirror`` here, or ``clip`` was mirrored before)."""
    return {"yaw": round(float(yaw), 6), "offset": [round(float(v), 6) for v in np.asarray(offset).ravel()[:2]],
            "mirror": bool(mirror) != bool(clip.meta.get("mirrored", False))}
