"""The humanoid's 23 x 3 hinge angles <-> joint rotations.

Each non-root body carries three hinges about its own x, y and z axes, nested in the order
``HINGE_ORDERS[body]`` (MuJoCo composes nested hinges intrinsically: order "yxz" gives the local
rotation ``Ry(a0) Rx(a1) Rz(a2)``). ``qpos[7 + 3k : 10 + 3k]`` holds body k's angles in that order.

The order is chosen per body so that the middle hinge - the one whose +-90 degrees is a gimbal lock,
where the outer two angles jump - is an axis that body rarely turns far about (measured over every
retargeted Bandai and SAMP frame; see ``benchmarks/motion_io.py``):

* legs, spine, neck, head: "yxz" - flexion (y) first, abduction (x) in the middle, twist (z) last, so
  knees and hips can bend past 90 degrees (sitting, squatting) continuously;
* shoulders: "zxy" - middle angle beyond 80 degrees in 0.00% of frames (0.2% with "xyz");
* collars, elbows, wrists, hands: "xyz" - an elbow's flexion is about z, its twist about y.
"""

from __future__ import annotations

from kinpoly.geometry import rotations as rot
from kinpoly.humanoid.skeleton import MUJOCO_NAMES, NUM_JOINTS

_LEG_SPINE = "yxz"
HINGE_ORDERS: dict[str, str] = {
    **{n: _LEG_SPINE for n in ("L_Hip", "L_Knee", "L_Ankle", "L_Toe", "R_Hip", "R_Knee", "R_Ankle",
                               "R_Toe", "Torso", "Spine", "Chest", "Neck", "Head")},
    **{n: "zxy" for n in ("L_Shoulder", "R_Shoulder")},
    **{n: "xyz" for n in ("L_Thorax", "R_Thorax", "L_Elbow", "R_Elbow", "L_Wrist", "R_Wrist",
                          "L_Hand", "R_Hand")},
}
#: hinge order of each of the 23 non-root bodies, MuJoCo order
BODY_HINGE_ORDERS: tuple[str, ...] = tuple(HINGE_ORDERS[n] for n in MUJOCO_NAMES[1:])
#: the conversions of all 23 rows at once, each in its body's order
_ROWS = rot.EulerRows(BODY_HINGE_ORDERS)


def hinge_axis_names() -> list[str]:
    """Names of the 69 hinges in qpos order, e.g. ``L_Hip_y, L_Hip_x, L_Hip_z, ...``."""
    return [f"{n}_{a}" for n, o in zip(MUJOCO_NAMES[1:], BODY_HINGE_ORDERS) for a in o]


def _check(angles, what: str) -> None:
    if angles.shape[-2:] != (NUM_JOINTS, 3):
        raise ValueError(f"{what} must end in ({NUM_JOINTS}, 3), got {tuple(angles.shape)}")


def hinge_to_matrix(angles):
    """Hinge angles (..., 23, 3) in each body's order -> local rotation matrices (..., 23, 3, 3).

    numpy in -> numpy out; torch in -> torch out (differentiable).
    """
    _check(angles, "hinge angles")
    return _ROWS.to_matrix(angles)


def matrix_to_hinge(mats):
    """Local rotation matrices (..., 23, 3, 3) -> hinge angles (..., 23, 3) in each body's order."""
    if mats.shape[-3:] != (NUM_JOINTS, 3, 3):
        raise ValueError(f"rotations must end in ({NUM_JOINTS}, 3, 3), got {tuple(mats.shape)}")
    return _ROWS.to_euler(mats)


def hinge_to_quat(angles):
    """Hinge angles (..., 23, 3) -> local quaternions wxyz (..., 23, 4)."""
    return rot.matrix_to_quat(hinge_to_matrix(angles))


def quat_to_hinge(quats):
    """Local quaternions (..., 23, 4) -> hinge angles (..., 23, 3)."""
    return matrix_to_hinge(rot.quat_to_matrix(quats))
