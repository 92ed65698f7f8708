"""The SMPL kinematic tree of the simulated humanoid: names, parents, mean-shape numbers, joint orders.

This file is the single source of joint names and orders. Two orders exist:

* **MuJoCo order** (depth-first: the order of bodies in the generated MJCF and of the 23 x 3 hinge
  angles in ``qpos[7:]``): ``MUJOCO_NAMES``.
* **SMPL order** (the order of SMPL/AMASS pose vectors and of SAMP joint arrays): ``SMPL_NAMES``.

The one explicit map is ``SMPL_TO_MUJOCO``: MuJoCo body ``k`` is SMPL joint ``SMPL_TO_MUJOCO[k]``, so
``x_mujoco = x_smpl[..., SMPL_TO_MUJOCO, :]``; ``MUJOCO_TO_SMPL`` is its inverse permutation.

The mean-shape numbers (body offsets in the parent frame, one geom per body, densities) are those of the
SMPL neutral humanoid (beta = 0) in a Z-up world (x forward, y left, z up), listed in
``shared/data/smpl/smpl_neutral_zup.json`` ("numbers read from a public MJCF of the SMPL neutral
mean-shape humanoid"). Units: metres and kg/m^3. The Pelvis offset is SMPL's rest pelvis joint J0 (in
SMPL's native Y-up numbers), which AMASS adds to ``trans`` to obtain the world pelvis position.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class BodySpec:
    """One body: parent, offset from the parent (parent frame, metres), and its single geom."""

    name: str
    parent: str | None
    pos: tuple[float, float, float]
    geom_type: str
    geom_size: tuple[float, ...]
    fromto: tuple[float, ...] | None = None
    geom_pos: tuple[float, float, float] | None = None
    density: float = 1000.0


# MuJoCo (depth-first) order. Source: shared/data/smpl/smpl_neutral_zup.json.
BODIES: tuple[BodySpec, ...] = (
    BodySpec('Pelvis', None, (-0.0018, -0.2233, 0.0282), 'sphere', (0.0942,), geom_pos=(0.0, 0.0, 0.0), density=4629.63),
    BodySpec('L_Hip', 'Pelvis', (-0.0068, 0.0695, -0.0914), 'capsule', (0.0615,), fromto=(-0.0009, 0.0069, -0.075, -0.0036, 0.0274, -0.3002), density=2040.816),
    BodySpec('L_Knee', 'L_Hip', (-0.0045, 0.0343, -0.3752), 'capsule', (0.0541,), fromto=(-0.0087, -0.0027, -0.0796, -0.035, -0.0109, -0.3184), density=1234.568),
    BodySpec('L_Ankle', 'L_Knee', (-0.0437, -0.0136, -0.398), 'box', (0.085, 0.0483, 0.0464), geom_pos=(0.0242, 0.0233, -0.0239), density=1000.0),
    BodySpec('L_Toe', 'L_Ankle', (0.1193, 0.0264, -0.0558), 'box', (0.0496, 0.0478, 0.02), geom_pos=(0.0248, -0.003, 0.0055), density=1000.0),
    BodySpec('R_Hip', 'Pelvis', (-0.0043, -0.0677, -0.0905), 'capsule', (0.0606,), fromto=(-0.0018, -0.0077, -0.0765, -0.0071, -0.0306, -0.3061), density=2040.816),
    BodySpec('R_Knee', 'R_Hip', (-0.0089, -0.0383, -0.3826), 'capsule', (0.0541,), fromto=(-0.0085, 0.0032, -0.0797, -0.0338, 0.0126, -0.3187), density=1234.568),
    BodySpec('R_Ankle', 'R_Knee', (-0.0423, 0.0158, -0.3984), 'box', (0.0865, 0.0483, 0.0478), geom_pos=(0.0256, -0.0212, -0.0174), density=1000.0),
    BodySpec('R_Toe', 'R_Ankle', (0.1233, -0.0254, -0.0481), 'box', (0.0493, 0.0479, 0.0216), geom_pos=(0.0227, 0.0042, 0.0045), density=1000.0),
    BodySpec('Torso', 'Pelvis', (-0.0267, -0.0025, 0.109), 'capsule', (0.0769,), fromto=(0.0005, 0.0025, 0.0608, 0.0006, 0.003, 0.0743), density=2040.816),
    BodySpec('Spine', 'Torso', (0.0011, 0.0055, 0.1352), 'capsule', (0.0755,), fromto=(0.0114, 0.0007, 0.0238, 0.014, 0.0008, 0.0291), density=2040.816),
    BodySpec('Chest', 'Spine', (0.0254, 0.0015, 0.0529), 'capsule', (0.1002,), fromto=(-0.0173, -0.0009, 0.0682, -0.0212, -0.001, 0.0833), density=2040.816),
    BodySpec('Neck', 'Chest', (-0.0429, -0.0028, 0.2139), 'capsule', (0.0436,), fromto=(0.0103, 0.001, 0.013, 0.0411, 0.0041, 0.052), density=1000.0),
    BodySpec('Head', 'Neck', (0.0513, 0.0052, 0.065), 'sphere', (0.1011,), geom_pos=(0.0, 0.0, 0.0), density=1000.0),
    BodySpec('L_Thorax', 'Chest', (-0.0341, 0.0788, 0.1217), 'capsule', (0.0521,), fromto=(-0.0018, 0.0182, 0.0061, -0.0071, 0.0728, 0.0244), density=1000.0),
    BodySpec('L_Shoulder', 'L_Thorax', (-0.0089, 0.091, 0.0305), 'capsule', (0.0517,), fromto=(-0.0055, 0.0519, -0.0026, -0.022, 0.2077, -0.0102), density=1000.0),
    BodySpec('L_Elbow', 'L_Shoulder', (-0.0275, 0.2596, -0.0128), 'capsule', (0.0405,), fromto=(-0.0002, 0.0498, 0.0018, -0.0009, 0.1994, 0.0072), density=1000.0),
    BodySpec('L_Wrist', 'L_Elbow', (-0.0012, 0.2492, 0.009), 'capsule', (0.0318,), fromto=(-0.003, 0.0168, -0.0016, -0.012, 0.0672, -0.0065), density=1000.0),
    BodySpec('L_Hand', 'L_Wrist', (-0.0149, 0.084, -0.0082), 'sphere', (0.0337,), geom_pos=(0.0, 0.0, 0.0), density=1000.0),
    BodySpec('R_Thorax', 'Chest', (-0.0386, -0.0818, 0.1188), 'capsule', (0.0511,), fromto=(-0.0018, -0.0192, 0.0065, -0.0073, -0.0768, 0.026), density=1000.0),
    BodySpec('R_Shoulder', 'R_Thorax', (-0.0091, -0.096, 0.0326), 'capsule', (0.0531,), fromto=(-0.0043, -0.0507, -0.0027, -0.0171, -0.203, -0.0107), density=1000.0),
    BodySpec('R_Elbow', 'R_Shoulder', (-0.0214, -0.2537, -0.0133), 'capsule', (0.0408,), fromto=(-0.0011, -0.0511, 0.0016, -0.0044, -0.2042, 0.0062), density=1000.0),
    BodySpec('R_Wrist', 'R_Elbow', (-0.0056, -0.2553, 0.0078), 'capsule', (0.0326,), fromto=(-0.0021, -0.0169, -0.0012, -0.0083, -0.0677, -0.0049), density=1000.0),
    BodySpec('R_Hand', 'R_Wrist', (-0.0103, -0.0846, -0.0061), 'sphere', (0.034,), geom_pos=(0.0, 0.0, 0.0), density=1000.0),
)

MUJOCO_NAMES: tuple[str, ...] = tuple(b.name for b in BODIES)
MUJOCO_PARENTS: np.ndarray = np.array(
    [-1 if b.parent is None else MUJOCO_NAMES.index(b.parent) for b in BODIES], dtype=np.int64
)

SMPL_NAMES: tuple[str, ...] = (
    "Pelvis", "L_Hip", "R_Hip", "Torso", "L_Knee", "R_Knee", "Spine", "L_Ankle", "R_Ankle", "Chest",
    "L_Toe", "R_Toe", "Neck", "L_Thorax", "R_Thorax", "Head", "L_Shoulder", "R_Shoulder", "L_Elbow",
    "R_Elbow", "L_Wrist", "R_Wrist", "L_Hand", "R_Hand",
)
SMPL_PARENTS: np.ndarray = np.array(
    [-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19, 20, 21], dtype=np.int64
)
#: smplx-style names of the SMPL joints, same order as SMPL_NAMES.
SMPLX_NAMES: tuple[str, ...] = (
    "pelvis", "left_hip", "right_hip", "spine1", "left_knee", "right_knee", "spine2", "left_ankle",
    "right_ankle", "spine3", "left_foot", "right_foot", "neck", "left_collar", "right_collar", "head",
    "left_shoulder", "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist",
    "left_hand", "right_hand",
)

#: MuJoCo body k is SMPL joint SMPL_TO_MUJOCO[k].
SMPL_TO_MUJOCO: np.ndarray = np.array([SMPL_NAMES.index(n) for n in MUJOCO_NAMES], dtype=np.int64)
#: SMPL joint i is MuJoCo body MUJOCO_TO_SMPL[i].
MUJOCO_TO_SMPL: np.ndarray = np.argsort(SMPL_TO_MUJOCO)

NUM_BODIES = len(BODIES)  # 24
NUM_JOINTS = NUM_BODIES - 1  # 23 non-root joints, 3 hinges each
NQ = 7 + 3 * NUM_JOINTS  # 76
NV = 6 + 3 * NUM_JOINTS  # 75
# Each body has three hinges (about its x, y and z axes); their nesting order is per body, see hinges.py.

FOOT_BODIES: tuple[str, ...] = ("L_Ankle", "R_Ankle", "L_Toe", "R_Toe")
#: their MuJoCo body indices (rows of FK joint arrays)
FOOT_INDICES: list[int] = [MUJOCO_NAMES.index(n) for n in FOOT_BODIES]


def smpl_to_mujoco(x: np.ndarray) -> np.ndarray:
    """Reorder per-joint data (..., 24, D) from SMPL order to MuJoCo order."""
    return x[..., SMPL_TO_MUJOCO, :]


def mujoco_to_smpl(x: np.ndarray) -> np.ndarray:
    """Reorder per-joint data (..., 24, D) from MuJoCo order to SMPL order."""
    return x[..., MUJOCO_TO_SMPL, :]


def body_offsets() -> np.ndarray:
    """Rest offsets (24, 3) of each body from its parent, MuJoCo order (the Pelvis row is unused)."""
    return np.array([b.pos for b in BODIES], dtype=np.float64)
