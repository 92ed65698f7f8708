"""Kinematic replay: put the humanoid in each frame's pose (no dynamics) and read back what physics would
see - contacts with the floor and objects, the deepest penetration per frame, and the toes' positions.

``kinpoly.metrics.plausibility`` turns these into foot sliding (FS) and penetration (PT), the paper's check
of its MoCap data (FS 2.0 mm, PT 7.2 mm).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import mujoco
import numpy as np

from kinpoly.errors import KinpolyError
from kinpoly.humanoid.fk import geom_lowest_z
from kinpoly.humanoid.mjcf import SceneObject
from kinpoly.humanoid.skeleton import MUJOCO_NAMES, NQ, NUM_BODIES
from kinpoly.motion.clip import MotionClip
from kinpoly.sim.simulator import HumanoidSim, contacts_from_data, penetration_by_body_from_data

TOES = (MUJOCO_NAMES.index("L_Toe"), MUJOCO_NAMES.index("R_Toe"))


@dataclass
class ReplayResult:
    """Per-frame facts of a kinematic replay."""

    penetration: np.ndarray  # (T,) deepest humanoid-scene penetration, m
    floor_contact: np.ndarray  # (T, 24) bool, MuJoCo body order
    toe_pos: np.ndarray  # (T, 2, 3): left/right toe xy and the lowest toe-geom z
    object_contact: dict[str, np.ndarray] = field(default_factory=dict)  # name -> (T, 24) bool

    @property
    def frames(self) -> int:
        return len(self.penetration)


def toe_positions(clip: MotionClip) -> np.ndarray:
    """(T, 2, 3): left/right toe body xy and the z of each toe geom's lowest point (the FS input)."""
    pos, mats = clip.body_transforms()
    feet = pos[:, TOES].copy()
    feet[..., 2] = geom_lowest_z(pos, mats)[:, TOES]
    return feet


def kinematic_replay(clip: MotionClip, objects: tuple[SceneObject, ...] = (),
                     object_poses: Mapping[str, np.ndarray] | None = None) -> ReplayResult:
    """Replay ``clip`` pose by pose in a scene with ``objects``: each kept at its placed pose, or, for an
    object named in ``object_poses`` (name -> (T, 7) position + wxyz quaternion per frame), put at that
    frame's pose (a pushed box where it was pushed to; a static one where the closed loop had placed it,
    ``estimate.EstimateConfig.object_placement``)."""
    sim = HumanoidSim(objects=objects)
    moving = []
    for name, poses in (object_poses or {}).items():
        if name not in sim.layout.object_names:
            raise KinpolyError(f"object_poses names {name!r}, not one of the objects "
                               f"{list(sim.layout.object_names)}")
        poses = np.asarray(poses, dtype=np.float64)
        if poses.shape != (clip.num_frames, 7):
            raise KinpolyError(f"object_poses[{name!r}] must have shape ({clip.num_frames}, 7), got {poses.shape}")
        moving.append((sim.layout.object_names.index(name), poses))
    model, data, layout = sim.model, sim.data, sim.layout
    T = clip.num_frames
    depth = np.zeros(T)
    floor = np.zeros((T, NUM_BODIES), dtype=bool)
    touched = {name: np.zeros((T, NUM_BODIES), dtype=bool) for name in layout.object_names}
    for t in range(T):
        data.qpos[:NQ] = clip.qpos[t]
        for index, poses in moving:
            sim.place_object(index, poses[t])
        mujoco.mj_fwdPosition(model, data)
        depth[t] = penetration_by_body_from_data(layout, data).max()
        contacts = contacts_from_data(layout, data)
        floor[t] = contacts.floor
        for name, on in contacts.objects.items():
            touched[name][t] = on
    return ReplayResult(penetration=depth, floor_contact=floor, toe_pos=toe_positions(clip),
                        object_contact=touched)
