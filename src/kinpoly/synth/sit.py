"""``sit`` sequences from real SAMP sit-down captures, with a seat fitted to the sitting body.

The motion is the capture itself (walk in, sit down, sit, stand up, walk away), cut to that span with a
little walking on either side. The furniture becomes the project's ``chair`` object sized from the
capture (``fit_seat``), so the retargeted mean-shape body rests on it:

* the **sitting frames** are the longest run where the pelvis is low (within a fifth of the sit-down
  drop of its lowest height) and nearly still;
* the seat is a box on the floor in a frame whose +y is the sitting person's facing (the chair faces
  +y), its pivot under the seat centre. It starts as: **sides** the pelvis and thighs' width plus
  2 cm, **front** 8 cm behind the knees, **rear** 1 cm behind the pelvis sphere; for armchairs, chairs
  and sofas the chair's back (4.2 cm thick, tilted back 14 degrees) stands on the rear edge, which is
  moved back so that the back clears the pelvis, lower back and hands up to 0.45 m above the seat
  (at most 0.25 m further back: a slouching sitter's shoulders lower the back instead; a back lower
  than 0.2 m is left out). Stools, steps and table edges get no back;
* its **top** comes from the lowest point of the pelvis and thigh geoms over the seat in each sitting
  frame: the height that puts the most sitting frames in contact, i.e. with that point between
  ``contact_sink`` below and ``contact_float`` above the top (the person shifts and reclines while
  seated, so no one height fits every frame; the checks report the gaps). That alone leaves the
  truth failing S_inter's rule (the pelvis, or both thighs at once, touching the seat) in most
  captures (2026-12-18: 9 of 39 training and 2 of 11 test sequences passed): the retargeted thighs
  often differ in height by 1-3 cm, so only the lower one touches. So the top is then raised, by at
  most ``max_sink``, until the *support* (``_support``: the pelvis sphere's lowest point, or the higher
  thigh's, whichever is lower) touches it in ``rule_fraction`` of the sitting frames; there the lower
  thigh sinks into the seat as a real sitter's flesh gives;
* then every body part not sitting on the seat - the lower legs, feet, arms and hands, and the whole
  body outside the sit-down ... stand-up span (walking in and away) - is **cleared** by 1 cm: the
  edge whose move costs the least seat area is moved past it, never uncovering the hip joints and
  the pelvis centre. A part that no edge can clear (feet tucked under the pelvis, as on a high
  stool's rung: the chair object is a solid box) makes the clip a ``SynthSkip`` if it would sink more
  than 2 cm into the seat.

Augmentation keeps the motion real: left-right mirroring (``synth.mirror``) and a rigid re-placement of
the whole scene (yaw about z, horizontal translation); the seat is fitted after both, so it matches the
motion exactly.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

from kinpoly.geometry import rotations as rot
from kinpoly.humanoid.skeleton import BODIES, MUJOCO_NAMES
from kinpoly.motion.clip import MotionClip
from kinpoly.scene.objects import CHAIR_BACK_HALF, CHAIR_BACK_TILT_DEG
from kinpoly.metrics.interaction import sit_success
from kinpoly.scene.sequence import EgoSequence
from kinpoly.sim.replay import kinematic_replay
from kinpoly.synth.common import SynthSkip, make_sequence, physics_checks
from kinpoly.synth.mirror import augmentation_record, draw_placement, mirror_clip, placed_clip

#: furniture classes whose fitted seat gets a back
BACKED_CLASSES = ("armchair", "chair", "sofa")
_BACK_HALF = CHAIR_BACK_HALF[:2]  # the back's half-width is the seat's; its half-thickness is fixed
_BACK_TILT = math.radians(CHAIR_BACK_TILT_DEG)

_SEATED = tuple(MUJOCO_NAMES.index(n) for n in ("Pelvis", "L_Hip", "R_Hip"))  # pelvis sphere, thighs
_KNEES = (MUJOCO_NAMES.index("L_Knee"), MUJOCO_NAMES.index("R_Knee"))
_HIPS = (MUJOCO_NAMES.index("L_Hip"), MUJOCO_NAMES.index("R_Hip"))


@dataclass(frozen=True)
class SitParams:
    """How a SAMP capture is cut and its seat fitted (defaults used by ``synth_sit``)."""

    walk_in_s: float = 3.0  #: walking kept before the sit-down starts (shortened down to 1 s to fit max_s)
    walk_away_s: float = 2.0  #: walking kept after standing up (same)
    max_s: float = 15.0  #: aim for at most this length; the sit itself is never cut
    min_drop: float = 0.15  #: the pelvis must drop at least this much (m) to count as a sit-down
    still_speed: float = 0.15  #: pelvis speed (m/s, horizontal and vertical) below which it is still
    min_sit_s: float = 1.0  #: shortest usable sitting span
    contact_sink: float = 0.005  #: a seated point this far (m) into the seat still counts as contact
    contact_float: float = 0.02  #: ... and this far above it
    rule_fraction: float = 0.2  #: the top is raised until the pelvis or both thighs touch it in this
    #: fraction of the sitting frames (S_inter's sit rule; ``_support``) ...
    max_sink: float = 0.025  #: ... by at most this much (m)
    side_margin: float = 0.02  #: seat beyond the pelvis and thighs, each side (m), before clearing arms
    rear_margin: float = 0.01  #: between the pelvis and the back (or the seat's rear edge)
    knee_setback: float = 0.08  #: seat front edge behind the knee joints (m), before clearing the legs
    clearance: float = 0.01  #: kept between the seat or back and every body part not sitting on it
    core_margin: float = 0.03  #: the seat always covers the hip joints and the pelvis centre by this much
    back_fit_band: float = 0.45  #: the back is placed behind the body up to this height above the seat (m)
    max_back_setback: float = 0.25  #: ... but at most this far behind the pelvis (m): a slouching
    #: sitter's shoulders lower the back instead of making the seat deeper
    max_uncleared_depth: float = 0.02  #: a body part that no edge can clear may sink this far (m), else skip
    back_height: float = 2.0 * CHAIR_BACK_HALF[2]  #: the back's full height when nothing leans through it
    min_back_height: float = 0.2  #: a back cleared lower than this is left out


def _geom_points(names: tuple[str, ...] = MUJOCO_NAMES, per_capsule: int = 9
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Points standing in for the geoms of bodies ``names``: each capsule as spheres along its axis,
    each sphere itself, each box as its 8 corners (radius 0). Returns body index (P,), local point in
    the body frame (P, 3) and radius (P,)."""
    body, local, radius = [], [], []
    for name in names:
        k = MUJOCO_NAMES.index(name)
        spec = BODIES[k]
        if spec.geom_type == "capsule":
            a, b = np.asarray(spec.fromto, dtype=np.float64).reshape(2, 3)
            pts = a + np.linspace(0.0, 1.0, per_capsule)[:, None] * (b - a)
            r = spec.geom_size[0]
        elif spec.geom_type == "sphere":
            pts, r = np.asarray(spec.geom_pos, dtype=np.float64)[None], spec.geom_size[0]
        else:
            signs = np.array(list(itertools.product((-1.0, 1.0), repeat=3)))
            pts, r = np.asarray(spec.geom_pos, dtype=np.float64) + signs * np.asarray(spec.geom_size), 0.0
        body += [k] * len(pts)
        local.append(pts)
        radius += [r] * len(pts)
    return np.array(body), np.concatenate(local), np.array(radius)


_POINT_BODY, _POINT_LOCAL, _POINT_RADIUS = _geom_points()
_POINT_SEATED = np.isin(_POINT_BODY, _SEATED)
_SEATED_GROUP = [(_POINT_BODY[_POINT_SEATED] == k) for k in _SEATED]  # the seated points by body


#: how far (m) the support is put below the raised top, so that MuJoCo reports the contact
_RULE_DEPTH = 0.001


def _support(bottoms: np.ndarray) -> np.ndarray:
    """Per frame, the seat-top height at or above which the frame meets S_inter's sit rule: the
    pelvis's lowest point over the seat, or the higher of the two thighs' lowest points, whichever is
    lower. ``bottoms`` (S, P_seated) are the seated points' lowest z over the seat (inf where a point is
    not over it); returns (S,), inf where neither the pelvis nor both thighs reach over the seat."""
    pelvis, left, right = (bottoms[:, g].min(axis=1) for g in _SEATED_GROUP)
    return np.minimum(pelvis, np.maximum(left, right))


def _rule_top(top: float, support: np.ndarray, params: SitParams) -> float:
    """The seat top ``top`` raised, by at most ``max_sink``, until the support (S,) touches it in
    ``rule_fraction`` of the sitting frames (module doc)."""
    reach = support[np.isfinite(support)]
    if len(reach) == 0:
        return top
    want = float(np.quantile(reach, params.rule_fraction)) + _RULE_DEPTH
    return min(max(top, want), top + params.max_sink)


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """Maximal runs ``[start, stop)`` of True in a (T,) bool array."""
    edges = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)))


@dataclass(frozen=True)
class SitSpan:
    """Frames of one sit-down in a clip: ``down`` (the pelvis leaves standing height) <= ``sit_start``
    < ``sit_stop`` (the still, seated frames ``[sit_start, sit_stop)``) <= ``up`` (back at standing
    height)."""

    down: int
    sit_start: int
    sit_stop: int
    up: int


def find_sit_span(clip: MotionClip, params: SitParams = SitParams()) -> SitSpan:
    """The sit-down of a capture from its pelvis height; ``SynthSkip`` if there is none (the pelvis
    never drops ``min_drop`` below standing height, or stays still seated less than ``min_sit_s``)."""
    lo, hi = clip.meta.get("valid_range", (0, clip.num_frames))
    lo, hi = max(int(lo), 0), min(int(hi), clip.num_frames)
    z = clip.qpos[:, 2]
    z_stand = float(np.percentile(z[lo:hi], 90))
    z_sit = float(np.percentile(z[lo:hi], 2))
    drop = z_stand - z_sit
    if drop < params.min_drop:
        raise SynthSkip(f"{clip.name}: the pelvis drops only {drop:.2f} m (no sit-down)")
    vel = np.gradient(clip.qpos[:, :3], axis=0) * clip.fps
    still = (np.linalg.norm(vel[:, :2], axis=1) < params.still_speed) & (np.abs(vel[:, 2]) < params.still_speed)
    seated = (z < z_sit + 0.2 * drop) & still
    seated[:lo] = seated[hi:] = False
    runs = _runs(seated)
    start, stop = max(runs, key=lambda r: r[1] - r[0]) if runs else (0, 0)
    if (stop - start) / clip.fps < params.min_sit_s:
        raise SynthSkip(f"{clip.name}: seated and still for only {(stop - start) / clip.fps:.1f} s")
    standing = z >= z_stand - 0.05
    before = np.flatnonzero(standing[:start])
    after = np.flatnonzero(standing[stop:])
    down = int(before[-1]) if len(before) else 0
    up = int(stop + after[0]) if len(after) else clip.num_frames - 1
    return SitSpan(down=down, sit_start=int(start), sit_stop=int(stop), up=up)


def cut_to_sit(clip: MotionClip, params: SitParams = SitParams()) -> tuple[MotionClip, SitSpan, tuple[int, int]]:
    """The clip cut to walk-in + sit-down + sit + stand-up + walk-away (``SitParams``), within its
    ``valid_range``. Returns the cut clip, its sit span (in the cut's frames) and the cut ``[a, b)`` in
    the source's frames."""
    span = find_sit_span(clip, params)
    lo, hi = clip.meta.get("valid_range", (0, clip.num_frames))
    lo, hi = max(int(lo), 0), min(int(hi), clip.num_frames)
    core = span.up + 1 - span.down
    spare = max(params.max_s * clip.fps - core, 0.0)
    want_in, want_out = params.walk_in_s * clip.fps, params.walk_away_s * clip.fps
    scale = min(1.0, spare / (want_in + want_out))
    walk_in = int(round(max(want_in * scale, min(clip.fps, want_in))))
    walk_out = int(round(max(want_out * scale, min(clip.fps, want_out))))
    a, b = max(lo, span.down - walk_in), min(hi, span.up + 1 + walk_out)
    cut = clip.trimmed(a, b)
    return cut, SitSpan(span.down - a, span.sit_start - a, span.sit_stop - a, span.up - a), (a, b)


@dataclass(frozen=True)
class Seat:
    """A fitted seat: chair pivot ``pos`` (3,) on the floor, ``yaw`` (rad, of the chair frame; the
    person faces the chair's +y), ``size`` = (hx, hy, hz, back_half_height) as ``make_object("chair")``
    takes it (seat top at ``2 hz``), the per-sitting-frame gap (m, (S,)) between the lowest seated
    point over the seat and the seat top (negative: sunk into it), the same for the support
    (``_support``; inf where neither the pelvis nor both thighs are over the seat), and how many body
    points (over all frames) no edge could clear (each less than ``max_uncleared_depth`` into the seat)."""

    pos: np.ndarray
    yaw: float
    size: tuple[float, float, float, float]
    gap: np.ndarray
    support: np.ndarray
    uncleared_points: int = 0

    @property
    def quat(self) -> np.ndarray:
        return rot.quat_from_yaw(np.array([self.yaw]))[0]

    @property
    def top(self) -> float:
        return 2.0 * self.size[2]


def _contact_top(lowest: np.ndarray, params: SitParams) -> float:
    """The seat-top height (m) for the per-frame lowest seated points (S,): the one that puts the most
    frames in contact (point within ``[top - contact_sink, top + contact_float]``), moved within the
    heights that keep those same frames in contact as close as they allow to the frames' median."""
    cand = np.sort(lowest[np.isfinite(lowest)])
    if len(cand) == 0:
        raise SynthSkip("no seated point over the seat")
    # a best band can always be slid down until some frame's point is at its upper end
    tops = cand - params.contact_float
    first = np.searchsorted(cand, tops - params.contact_sink, side="left")
    best = int(np.argmax(np.arange(1, len(cand) + 1) - first))
    inside = cand[first[best]:best + 1]
    return float(np.clip(np.median(inside), inside[-1] - params.contact_float, inside[0] + params.contact_sink))


def _bottom_over(u, v, z, r, box) -> np.ndarray:
    """Lowest z of spheres (centres u, v, z, radii r; broadcast) over the rectangle ``box`` = (u_lo, u_hi,
    v_lo, v_hi); inf where a sphere does not reach over it (exact for a sphere against a box's top)."""
    du = np.maximum(np.maximum(box[0] - u, u - box[1]), 0.0)
    dv = np.maximum(np.maximum(box[2] - v, v - box[3]), 0.0)
    d2 = du * du + dv * dv
    reach = (d2 < r * r) | (d2 == 0.0)
    return np.where(reach, z - np.sqrt(np.maximum(r * r - d2, 0.0)), np.inf)


def _clear_seat(u, v, z, r, exempt, box, core, top_of, params) -> tuple[np.ndarray, float, np.ndarray]:
    """Shrink the seat rectangle ``box`` (u_lo, u_hi, v_lo, v_hi) until no body point (T, P) that is not
    ``exempt`` dips into it below its top (``top_of(box)``), never uncovering ``core`` (same layout).

    Each round takes the point whose cheapest fix - moving one edge just past it, by the area lost - is
    the largest, and applies that fix. Returns the box, its top, and the points no edge can clear (they
    stay as penetration, reported by the physics checks)."""
    box = np.array(box, dtype=np.float64)
    stuck = np.zeros_like(exempt)
    top = top_of(box)
    for _ in range(200):
        bad = ~exempt & ~stuck & (_bottom_over(u, v, z, r, box) < top - 1e-3)
        if not bad.any():
            break
        bu, bv, bz, br = u[bad], v[bad], z[bad], np.broadcast_to(r, u.shape)[bad]
        # horizontal distance each point needs from the edge to clear the top, plus the clearance
        need = np.sqrt(np.maximum(br * br - np.maximum(bz - top, 0.0) ** 2, 0.0)) + params.clearance
        edges = np.stack([bu + need, bu - need, bv + need, bv - need], axis=1)  # new u_lo, u_hi, v_lo, v_hi
        ok = np.stack([edges[:, 0] <= core[0], edges[:, 1] >= core[1], edges[:, 2] <= core[2],
                       edges[:, 3] >= core[3]], axis=1)
        width, depth = box[1] - box[0], box[3] - box[2]
        cost = np.abs(edges - box) * np.array([depth, depth, width, width])
        cost = np.where(ok, cost, np.inf)
        cheapest = cost.min(axis=1)
        no_fix = ~np.isfinite(cheapest)
        stuck.flat[np.flatnonzero(bad)[no_fix]] = True
        if no_fix.all():
            continue
        i = int(np.argmax(np.where(no_fix, -np.inf, cheapest)))
        side = int(np.argmin(cost[i]))
        box[side] = edges[i, side]
        top = top_of(box)
    return box, top, stuck


def _back_height(u, v, z, r, box, top, params) -> float:
    """Tallest back (m, at most ``back_height``) on the seat's rear edge (``box`` as in ``_clear_seat``,
    seat top ``top``), tilted back as the chair's, that clears every body point (T, P; radii r (P,)) by
    ``clearance``; 0 when that leaves less than ``min_back_height``."""
    half_thick = _BACK_HALF[1]
    sin_t, cos_t = math.sin(_BACK_TILT), math.cos(_BACK_TILT)
    dy, dh = v - (box[2] + half_thick), z - top  # from the board's bottom mid-line (chair forward, up)
    along = -dy * sin_t + dh * cos_t  # up the board
    through = dy * cos_t + dh * sin_t  # through its thickness, forward positive
    lateral = np.maximum(np.maximum(box[0] - u, u - box[1]), 0.0)
    d_perp2 = lateral ** 2 + np.maximum(np.abs(through) - half_thick, 0.0) ** 2
    reach2 = np.broadcast_to((r + params.clearance) ** 2, u.shape)
    hits = d_perp2 < reach2
    height = params.back_height
    if hits.any():
        # a point above the board clears it if the board stops this far below it, along the board
        height = min(height, float((along[hits] - np.sqrt(reach2[hits] - d_perp2[hits])).min()))
    return height if height >= params.min_back_height else 0.0


def _back_rear_edge(u, v, z, r, box, top, params) -> float:
    """The seat's rear edge (chair-frame forward coordinate) that puts the back just behind every body
    point (T, P) up to ``back_fit_band`` above the seat - the pelvis, the lower back, hands at the
    sitting frames given - by ``clearance``."""
    half_thick = _BACK_HALF[1]
    sin_t, cos_t = math.sin(_BACK_TILT), math.cos(_BACK_TILT)
    reach = np.broadcast_to(r + params.clearance, u.shape)
    dh = z - top
    near = ((dh > -reach) & (dh < params.back_fit_band)
            & (u + reach > box[0]) & (u - reach < box[1]))
    # the board's front face at height dh is at v_rear + half + (half - dh sin t) / cos t
    limit = v - half_thick - (reach + half_thick - dh * sin_t) / cos_t - 1e-4
    return float(limit[near].min()) if near.any() else float(box[2])


def fit_seat(clip: MotionClip, span: SitSpan, backed: bool, params: SitParams = SitParams()) -> Seat:
    """Fit the seat (module doc) to the sitting frames ``span`` of ``clip``; a back if ``backed``."""
    pos, mats = clip.body_transforms()
    sit = slice(span.sit_start, span.sit_stop)
    # facing: the circular mean of the pelvis heading over the sitting frames
    heading = rot.quat_yaw(clip.qpos[sit, 3:7])
    face = float(np.angle(np.exp(1j * heading).mean()))
    right, forward = np.array([math.sin(face), -math.cos(face)]), np.array([math.cos(face), math.sin(face)])
    origin = clip.qpos[sit, :2].mean(axis=0)
    pts = pos[:, _POINT_BODY] + np.einsum("tpij,pj->tpi", mats[:, _POINT_BODY], _POINT_LOCAL)  # (T, P, 3)
    u, v, z = (pts[..., :2] - origin) @ right, (pts[..., :2] - origin) @ forward, pts[..., 2]
    r = _POINT_RADIUS
    seat_u, seat_v, seat_z = (x[sit][:, _POINT_SEATED] for x in (u, v, z))
    seat_r = r[_POINT_SEATED]
    joint_u, joint_v = (pos[sit, :, :2] - origin) @ right, (pos[sit, :, :2] - origin) @ forward  # (S, 24)
    pelvis_v, hips_u, knees_v = joint_v[:, 0], joint_u[:, _HIPS], joint_v[:, _KNEES]

    box = np.array([(seat_u - seat_r).min() - params.side_margin, (seat_u + seat_r).max() + params.side_margin,
                    (seat_v - seat_r).min() - params.rear_margin,
                    float(np.median(knees_v.mean(axis=1))) - params.knee_setback])
    core = np.array([hips_u.min() - params.core_margin, hips_u.max() + params.core_margin,
                     pelvis_v.min() - params.core_margin, pelvis_v.max() + params.core_margin])
    if box[3] < core[3]:
        raise SynthSkip(f"{clip.name}: the knees are not ahead of the pelvis while seated")

    def top_of(b):
        bottoms = _bottom_over(seat_u, seat_v, seat_z, seat_r, b)
        return _rule_top(_contact_top(bottoms.min(axis=1), params), _support(bottoms), params)

    frames = np.arange(clip.num_frames)[:, None]
    in_sit = (frames >= span.down) & (frames <= span.up)
    exempt = _POINT_SEATED[None] & in_sit
    rearmost = box[2] - params.max_back_setback
    sitting = slice(span.down, span.up + 1)

    def back_edge(top: float) -> float:  # where the back must stand, for the sit-down ... stand-up frames
        return max(_back_rear_edge(u[sitting], v[sitting], z[sitting], r, box, top, params), rearmost)

    top = top_of(box)
    for _ in range(4):  # the back's place depends on the seat top, which the clearing may move
        if backed:
            box[2] = core[2] = min(box[2], back_edge(top))  # the back stays where the person leans on it
        box, top, stuck = _clear_seat(u, v, z, r, exempt, box, core, top_of, params)
        if not backed or back_edge(top) >= box[2]:
            break
    if stuck.any():
        depth = np.where(stuck, top - _bottom_over(u, v, z, r, box), 0.0)
        t, p = np.unravel_index(int(np.argmax(depth)), depth.shape)
        if depth[t, p] > params.max_uncleared_depth:
            raise SynthSkip(f"{clip.name}: the {MUJOCO_NAMES[_POINT_BODY[p]]} is under the seated pelvis "
                            f"(frame {t}, {depth[t, p] * 100:.0f} cm into a solid seat)")
    height = _back_height(u, v, z, r, box, top, params) if backed else 0.0
    bottoms = _bottom_over(seat_u, seat_v, seat_z, seat_r, box)
    gap, support = bottoms.min(axis=1) - top, _support(bottoms) - top
    centre = origin + (box[0] + box[1]) / 2.0 * right + (box[2] + box[3]) / 2.0 * forward
    size = ((box[1] - box[0]) / 2.0, (box[3] - box[2]) / 2.0, top / 2.0, height / 2.0)
    return Seat(pos=np.array([centre[0], centre[1], 0.0]), yaw=face - math.pi / 2.0,
                size=tuple(float(x) for x in size), gap=gap, support=support, uncleared_points=int(stuck.sum()))


def synth_sit(clip: MotionClip, rng: np.random.Generator, mirror: bool = False, yaw: float | None = None,
              offset=None, params: SitParams = SitParams()) -> EgoSequence:
    """A ``sit`` sequence from a real SAMP capture ``clip`` (module doc).

    ``mirror`` mirrors the capture left-right first; the whole scene is then rotated by ``yaw`` (rad)
    about z through the origin and moved by ``offset`` (2,) m; each drawn from ``rng`` when None
    (``draw_placement``). ``SynthSkip`` when the clip has no usable sit-down.

    ``meta``: ``synthetic`` False (the motion is captured; ``object_fitted`` True: the seat is fitted),
    ``augmentation`` {yaw, offset, mirror}, ``source_frames`` [a, b) of the source, ``sit_frames``
    [start, stop) of the still seated frames and ``sit_span`` [down, up] (sequence frames),
    ``seat_size``, ``furniture_class``, ``recorded_object_distance_m`` (fitted pivot to the capture's
    furniture pivot, horizontal) and ``checks`` = ``physics_checks`` (against the cut source) plus
    ``seat_contact_gap_mm`` {median, max, min, contact_fraction} over the sitting frames (of the lowest
    seated point; the fraction within ``[-contact_sink, contact_float]``), ``seat_rule_fraction`` (the
    sitting frames whose support touches the top), ``seat_uncleared_points``, and
    from a kinematic replay with the seat ``replay_seat_touch_fraction`` (sitting frames where the pelvis
    or a thigh touches it) and ``replay_sit_success`` (the S_inter rule: the pelvis, or both thighs at
    once, touch it at some frame).
    """
    furniture = clip.meta.get("object_class", "")
    cut, span, (a, b) = cut_to_sit(clip, params)
    yaw, offset = draw_placement(rng, yaw, offset)
    moved = placed_clip(mirror_clip(cut) if mirror else cut, yaw, offset)
    seat = fit_seat(moved, span, backed=furniture in BACKED_CLASSES, params=params)
    pose = np.concatenate([seat.pos, seat.quat])
    seq = make_sequence(f"sit-{clip.name}", "sit", moved.qpos, cut, object_size=np.array(seat.size),
                        object_pose=pose, synthetic=False, object_fitted=True,
                        augmentation=augmentation_record(clip, yaw, offset, mirror),
                        source_frames=[a, b], sit_frames=[span.sit_start, span.sit_stop],
                        sit_span=[span.down, span.up], seat_size=[round(s, 4) for s in seat.size],
                        furniture_class=furniture)
    if "object_pos" in moved.meta:
        seq.meta["recorded_object_distance_m"] = round(
            float(np.linalg.norm(np.asarray(moved.meta["object_pos"])[:2] - seat.pos[:2])), 3)
    checks = physics_checks(seq, cut)
    gap_mm = seat.gap * 1000.0
    in_contact = (seat.gap >= -params.contact_sink) & (seat.gap <= params.contact_float)
    checks["seat_contact_gap_mm"] = {
        "median": round(float(np.median(gap_mm)), 2), "max": round(float(gap_mm.max()), 2),
        "min": round(float(gap_mm.min()), 2), "contact_fraction": round(float(in_contact.mean()), 3)}
    checks["seat_rule_fraction"] = round(float(np.mean(seat.support <= 0.0)), 3)
    touch = kinematic_replay(seq.clip(), (seq.scene_object(),)).object_contact[seq.scene_object().name]
    seated = touch[span.sit_start:span.sit_stop][:, list(_SEATED)]  # pelvis, left thigh, right thigh
    checks["seat_uncleared_points"] = seat.uncleared_points
    checks["replay_seat_touch_fraction"] = round(float(seated.any(axis=1).mean()), 3)
    checks["replay_sit_success"] = sit_success(touch[:, _SEATED[0]], touch[:, _SEATED[1]], touch[:, _SEATED[2]],
                                               fell=False)
    seq.meta["checks"] = checks
    return seq
