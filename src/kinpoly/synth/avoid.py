"""``avoid`` sequences: a real walking path that turns, with an obstacle placed inside the bend.

The motion is real (a Bandai walk-turn clip, or any walk whose path bends); only the obstacle's place is
synthesized. The path is the root's horizontal track smoothed over about a step cycle; its **bend** is
the point farthest from the chord (start to end of the longest stretch of walking without a stop),
and the obstacle - the project's static cylinder (radius 0.25 m) - goes on the inside of the bend, on
the line from that point towards the chord, as close to the path as ``clearance`` allows: its surface
stays at least ``clearance`` (plus a random slack) from every body geom at every frame. So it stands
between the real path, which bends around it, and the straight shortcut from start to end, which
passes it at ``chord_gap_m`` (on the Bandai walk-turns 0.01-1.1 m from its surface, median 0.56 m:
their legs are ~3 m long). The success target is the real end position.

Clearance is the horizontal distance between the obstacle's surface and each geom (spheres, capsules as
segments, boxes as the hull of their corners): exact for a vertical cylinder taller than the body, an
underestimate (so still a safe bound) for a geom above the cylinder's top.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

from kinpoly.geometry import rotations as rot
from kinpoly.humanoid.skeleton import BODIES
from kinpoly.motion.clip import MotionClip
from kinpoly.scene.objects import OBSTACLE_HALF_HEIGHT, OBSTACLE_RADIUS
from kinpoly.scene.sequence import EgoSequence
from kinpoly.synth.common import SynthSkip, make_sequence, physics_checks
from kinpoly.synth.mirror import augmentation_record, draw_placement, mirror_clip, placed_clip


@dataclass(frozen=True)
class AvoidParams:
    """How the bend is found and the obstacle placed (defaults used by ``synth_avoid``)."""

    min_s: float = 4.0  #: shortest usable clip (s)
    min_turn_deg: float = 30.0  #: the walking direction must turn at least this much
    walk_speed: float = 0.3  #: root speed (m/s, smoothed) above which the person is walking
    smooth_s: float = 1.0  #: the path is smoothed over this window (about a step cycle) (s)
    heading_s: float = 1.0  #: start / end walking directions are averaged over this long (s)
    slack: float = 0.1  #: extra clearance drawn uniformly from [0, slack] (m)
    radius: float = OBSTACLE_RADIUS  #: obstacle radius (m)
    half_height: float = OBSTACLE_HALF_HEIGHT  #: obstacle half-height (m)


_CAPSULES = [k for k, b in enumerate(BODIES) if b.geom_type == "capsule"]
_SPHERES = [k for k, b in enumerate(BODIES) if b.geom_type == "sphere"]
_BOXES = [k for k, b in enumerate(BODIES) if b.geom_type == "box"]
_CORNERS = np.array(list(itertools.product((-1.0, 1.0), repeat=3)))  # (8, 3)
_CORNER_PAIRS = np.array(list(itertools.combinations(range(8), 2)))  # (28, 2): every hull edge is one


def _body_segments(clip: MotionClip) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every humanoid geom as horizontal segments with a radius, per frame: starts (T, N, 2), ends
    (T, N, 2), radii (N,). Capsules are their axis, spheres a point, boxes every pair of their corners
    (the distance to a box's footprint is the distance to the nearest of those)."""
    pos, mats = clip.body_transforms()
    a, b, r = [], [], []
    for k in _CAPSULES:
        ends = np.asarray(BODIES[k].fromto, dtype=np.float64).reshape(2, 3)
        w = pos[:, k, None] + np.einsum("tij,ej->tei", mats[:, k], ends)  # (T, 2, 3)
        a.append(w[:, :1, :2])
        b.append(w[:, 1:, :2])
        r.append([BODIES[k].geom_size[0]])
    for k in _SPHERES:
        c = pos[:, k] + mats[:, k] @ np.asarray(BODIES[k].geom_pos, dtype=np.float64)
        a.append(c[:, None, :2])
        b.append(c[:, None, :2])
        r.append([BODIES[k].geom_size[0]])
    for k in _BOXES:
        local = np.asarray(BODIES[k].geom_pos) + _CORNERS * np.asarray(BODIES[k].geom_size)  # (8, 3)
        w = pos[:, k, None] + np.einsum("tij,cj->tci", mats[:, k], local)  # (T, 8, 3)
        a.append(w[:, _CORNER_PAIRS[:, 0], :2])
        b.append(w[:, _CORNER_PAIRS[:, 1], :2])
        r.append([0.0] * len(_CORNER_PAIRS))
    return np.concatenate(a, axis=1), np.concatenate(b, axis=1), np.concatenate([np.asarray(x) for x in r])


def _point_segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance from points p (..., 2) to segments [a, b] (..., 2), broadcast."""
    ab = b - a
    denom = np.maximum((ab * ab).sum(-1), 1e-18)
    t = np.clip(((p - a) * ab).sum(-1) / denom, 0.0, 1.0)
    return np.linalg.norm(a + t[..., None] * ab - p, axis=-1)


def body_clearance(clip: MotionClip, centre_xy, radius: float = OBSTACLE_RADIUS,
                   segments: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """(T,) smallest horizontal gap (m) between any humanoid geom and a vertical cylinder of ``radius``
    at ``centre_xy`` (2,); negative where they overlap. ``segments`` reuses ``_body_segments(clip)``."""
    a, b, r = _body_segments(clip) if segments is None else segments
    c = np.asarray(centre_xy, dtype=np.float64)[:2]
    return (_point_segment_distance(c, a, b) - r).min(axis=1) - radius


def _cross2(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """z of the cross product of horizontal vectors a, b (..., 2): positive when b is left of a."""
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def _smooth(x: np.ndarray, n: int) -> np.ndarray:
    """Moving average (T, D) over ``n`` frames, each frame over the window frames that exist."""
    kernel = np.ones(n)
    pad = (n // 2, n - 1 - n // 2)
    count = np.convolve(np.pad(np.ones(len(x)), pad), kernel, "valid")
    return np.stack([np.convolve(np.pad(col, pad), kernel, "valid") for col in x.T], axis=1) / count[:, None]


@dataclass(frozen=True)
class Bend:
    """The bend of a walking path: ``apex`` (2,) the smoothed path point farthest from the chord, frame
    ``frame``; ``inward`` (2,) unit vector from it towards the inside of the turn; ``turn`` (rad,
    positive = left) between the start and end walking directions; the chord's ends (2,) each."""

    apex: np.ndarray
    frame: int
    inward: np.ndarray
    turn: float
    chord_start: np.ndarray
    chord_end: np.ndarray

    @property
    def chord_distance(self) -> float:
        """Distance (m) from the apex to the chord's line."""
        d = self.chord_end - self.chord_start
        return float(abs(_cross2(d, self.apex - self.chord_start)) / max(np.linalg.norm(d), 1e-9))


def find_bend(clip: MotionClip, params: AvoidParams = AvoidParams()) -> Bend:
    """The bend of ``clip``'s root path (module doc); ``SynthSkip`` if it walks too little or turns less
    than ``min_turn_deg``."""
    n = max(1, int(round(params.smooth_s * clip.fps)))
    path = _smooth(clip.qpos[:, :2], n)
    vel = np.gradient(path, axis=0) * clip.fps
    # the longest stretch of walking: a stop (e.g. to turn round on the spot) ends it
    moving = np.concatenate([[0], (np.linalg.norm(vel, axis=1) > params.walk_speed).astype(np.int8), [0]])
    edges = np.diff(moving)
    runs = list(zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1))
    first, last = max(runs, key=lambda r: r[1] - r[0]) if runs else (0, 0)
    h = max(2, int(round(params.heading_s * clip.fps)))
    if last - first < 2 * h:
        raise SynthSkip(f"{clip.name}: walks for only {(last - first) / clip.fps:.1f} s without stopping")
    head = path[min(first + h, last)] - path[first]
    tail = path[last] - path[max(last - h, first)]
    turn = float(rot.wrap_angle(np.array([np.arctan2(tail[1], tail[0]) - np.arctan2(head[1], head[0])]))[0])
    if abs(turn) < math.radians(params.min_turn_deg):
        raise SynthSkip(f"{clip.name}: the path turns {math.degrees(turn):.0f} degrees "
                        f"(< {params.min_turn_deg:g})")
    start, end = path[first], path[last]
    chord = end - start
    offsets = _cross2(chord, path[first:last + 1] - start) / max(np.linalg.norm(chord), 1e-9)
    # the apex bulges to the right of the chord on a left turn, to its left on a right turn
    i = first + int(np.argmax(-np.sign(turn) * offsets))
    if -np.sign(turn) * offsets[i - first] <= 0.0:
        raise SynthSkip(f"{clip.name}: the path does not bulge out of the turn")
    d = vel[i] / max(np.linalg.norm(vel[i]), 1e-9)
    inward = np.sign(turn) * np.array([-d[1], d[0]])  # left of the walking direction on a left turn
    return Bend(apex=path[i], frame=int(i), inward=inward, turn=turn, chord_start=start, chord_end=end)


def place_obstacle(clip: MotionClip, bend: Bend, clearance: float, params: AvoidParams = AvoidParams()
                   ) -> tuple[np.ndarray, float]:
    """Obstacle centre (2,) on the ray from the bend's apex inwards, the nearest to the path whose
    surface keeps ``clearance`` from every body geom at every frame; and that smallest clearance (m).
    ``SynthSkip`` if that place is not inside the bend (past the chord)."""
    segments = _body_segments(clip)

    def gap(s: float) -> float:
        return float(body_clearance(clip, bend.apex + s * bend.inward, params.radius, segments).min())

    limit = bend.chord_distance + params.radius  # beyond this the obstacle is no longer inside the bend
    step, s = 0.05, 0.0
    while gap(s) < clearance:
        s += step
        if s > limit:
            raise SynthSkip(f"{clip.name}: no place inside the bend keeps {clearance:.2f} m from the body "
                            f"(the apex is {bend.chord_distance:.2f} m from the chord)")
    lo, hi = max(s - step, 0.0), s
    for _ in range(12):  # bisection to ~0.01 mm: the closest place with the clearance
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if gap(mid) >= clearance else (mid, hi)
    centre = bend.apex + hi * bend.inward
    return centre, gap(hi)


def synth_avoid(clip: MotionClip, rng: np.random.Generator, clearance: float = 0.25, mirror: bool = False,
                yaw: float | None = None, offset=None, params: AvoidParams = AvoidParams()) -> EgoSequence:
    """An ``avoid`` sequence from a real walking clip whose path bends (module doc).

    ``mirror`` mirrors the clip left-right first; then the whole scene is rotated by ``yaw`` (rad) about
    z through the origin and moved by ``offset`` (2,) m, each drawn from ``rng`` when None
    (``draw_placement``). The obstacle keeps ``clearance`` plus a slack drawn from ``[0, slack]``.
    ``SynthSkip`` for clips shorter than ``min_s``, turning less than ``min_turn_deg`` or with no room
    inside the bend.

    ``meta``: ``synthetic`` True (the placement is synthesized, the motion is real), ``augmentation``
    {yaw, offset, mirror}, ``end_pos`` (3,) the real end root position (the success target),
    ``turn_deg``, ``bend_frame``, and ``checks`` = ``physics_checks`` (against the source) plus
    ``min_clearance_m`` (body geoms to the obstacle surface over all frames) and ``chord_gap_m`` (the
    straight start-to-end line to the obstacle surface; negative: the line passes through it).
    """
    if clip.duration_s < params.min_s:
        raise SynthSkip(f"{clip.name}: {clip.duration_s:.1f} s is shorter than {params.min_s:g} s")
    yaw, offset = draw_placement(rng, yaw, offset)
    moved = placed_clip(mirror_clip(clip) if mirror else clip, yaw, offset)
    bend = find_bend(moved, params)
    target = clearance + float(rng.uniform(0.0, params.slack))
    centre, min_gap = place_obstacle(moved, bend, target, params)
    pose = np.array([centre[0], centre[1], 0.0, 1.0, 0.0, 0.0, 0.0])
    chord_gap = float(_point_segment_distance(centre, bend.chord_start, bend.chord_end)) - params.radius
    seq = make_sequence(f"avoid-{clip.name}", "avoid", moved.qpos, clip,
                        object_size=np.array([params.radius, params.half_height]), object_pose=pose,
                        synthetic=True,
                        augmentation=augmentation_record(clip, yaw, offset, mirror),
                        end_pos=[round(float(v), 6) for v in moved.qpos[-1, :3]],
                        turn_deg=round(math.degrees(bend.turn), 2), bend_frame=bend.frame)
    checks = physics_checks(seq, clip)
    checks.update(min_clearance_m=round(min_gap, 4), chord_gap_m=round(chord_gap, 4))
    seq.meta["checks"] = checks
    return seq

