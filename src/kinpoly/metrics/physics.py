"""Physical-plausibility metrics: foot sliding (FS) and penetration (PT), both in millimetres.

Pure functions over arrays: the simulator layer measures foot heights and contact depths and passes
them in (metres); nothing here looks at a model or a scene.
"""

from __future__ import annotations

import numpy as np

from kinpoly.errors import KinpolyError
from kinpoly.metrics._checks import float_array, positive

__all__ = ["FOOT_HEIGHT_THRESHOLD", "foot_sliding_mm", "foot_sliding_terms", "penetration_mm"]

M_TO_MM = 1000.0
FOOT_HEIGHT_THRESHOLD = 0.033
"""H (metres): the foot-height threshold of Ling et al. 2020, also used by Kin_poly (33 mm)."""


def foot_sliding_mm(foot_pos: np.ndarray, H: float = FOOT_HEIGHT_THRESHOLD) -> float:
    """FS (mm): foot sliding as in Ling et al. 2020 ("Character Controllers Using Motion VAEs").

    ``foot_pos`` (T, F, 3), metres, T >= 2, F feet (e.g. the two toe bodies): ``[..., :2]`` the foot's
    horizontal (world xy) position, ``[..., 2]`` the height above the floor of the foot's *lowest point*
    (the caller computes it, e.g. the lowest corner of the foot geoms; the floor is z = 0).

    For each foot f and each pair of consecutive frames (t, t+1):

    * ``d = || xy[t+1, f] - xy[t, f] ||`` -- horizontal displacement (vertical motion is not sliding);
    * ``h = max(z[t, f], z[t+1, f])`` -- the *larger* of the two frames' heights, so a foot counts as
      planted only if it is near the floor in both frames (a foot that is lifting off or landing is
      weighted by its higher end); ``h`` is clipped below at 0, so a foot under the floor weighs like
      one on it (weight 1) -- penetration is measured by PT, not FS;
    * contribution ``d * (2 - 2**(h / H))`` if ``h < H``, else 0 (weight 1 on the floor, falling to 0
      at the threshold).

    FS = sum over feet, mean over the T - 1 frame pairs, in millimetres.
    """
    return float(foot_sliding_terms(foot_pos, H).sum(axis=1).mean() * M_TO_MM)


def foot_sliding_terms(foot_pos: np.ndarray, H: float = FOOT_HEIGHT_THRESHOLD) -> np.ndarray:
    """(T-1, F) metres: each foot's and frame pair's term ``d * (2 - 2**(h / H))`` of
    :func:`foot_sliding_mm` (same input and definitions), for looking at where FS comes from."""
    p = float_array(foot_pos, "foot_pos", ndim=3, last=3, min_frames=2, shape="(T, F, 3)")
    if p.shape[1] < 1:
        raise KinpolyError(f"foot_pos needs at least one foot, got {p.shape}")
    H = positive(H, "H")
    d = np.linalg.norm(p[1:, :, :2] - p[:-1, :, :2], axis=-1)  # (T-1, F)
    h = np.maximum(np.maximum(p[1:, :, 2], p[:-1, :, 2]), 0.0)
    weight = np.where(h < H, 2.0 - np.exp2(np.minimum(h / H, 1.0)), 0.0)  # min: no overflow far above
    return d * weight


def penetration_mm(depths: np.ndarray) -> float:
    """PT (mm): mean over frames of the per-frame penetration depth.

    ``depths`` (T,), metres, >= 0: for each frame the deepest penetration between the humanoid and the
    scene (floor and objects), as reported by the simulator (MuJoCo's contact ``dist`` is negative when
    penetrating: pass ``max(0, -min(dist))`` over the humanoid-scene contacts, 0 for a frame without
    contact). PT = ``1000 * mean_t depths[t]``.
    """
    d = float_array(depths, "depths", ndim=1, shape="(T,)")
    if np.any(d < 0):
        raise KinpolyError(
            f"depths must be >= 0 (penetration depth, positive into the surface), got {float(d.min())} "
            f"at frame {int(np.argmin(d))}")
    return float(d.mean() * M_TO_MM)
