"""``step`` sequences: real walking edited into stepping up onto the step box.

No capture of stepping onto a box is available here (``shared/data/README.md``), so a step is made from
a real walking clip (Bandai ``walk``): the walk's own footfalls are kept, and two of them are lifted
onto the box.

* **footfalls**: a foot is planted where its lowest point is near the floor and its ankle or toe
  nearly still (``plant_height``, ``plant_speed``); each run of planted frames is a footfall, from the
  heel strike to the toe-off.
* **the box** (the release's step box: 0.8 x 0.8 x 0.34 m, 40 kg) is placed square to the walker's
  heading so that one real footfall (foot A, drawn among those after ``min_approach_s``) lands on its
  top, its heel ``inside_margin`` past the near edge, and the next one (foot B) too; the footfall
  before them stays ``outside_margin`` behind the edge. The box is 0.8 m long, shorter than two steps:
  when B's real landing would overhang the far edge, B's stride is shortened (its swing and its stance
  pulled back along the heading, at most ``max_pull``), as people do on a step.
* **the lift**: from A's landing the pelvis rises smoothly (``smootherstep``) by the box height until
  just after B lands (``rise_tail_s``), so the body climbs over A's stance. Each foot's targets (three
  points: ankle, toe and the side of the toe, ``ik.foot_points``) are its real ones, raised from its
  landing on so that its lowest point rests on the top (the real stance foot hovers or sinks a few mm
  to cm: on the box it does neither); during its swing onto the box they rise smoothly to
  ``clearance`` above the top by the time the foot's front comes within ``edge_margin`` of the near
  edge, then settle onto the top at the landing, so no part of the foot is ever below the top while
  over the box, nor touches its side. A foot that would reach the edge less than ``min_lift_s`` after
  lifting off (the trailing foot, which starts near the box) is re-timed: its swing first slows, then
  catches up (``_swing_warp``), so it rises before it swings forward, as a trailing foot does. Leg IK
  (hips, knees, ankles; ``ik.solve_ik``) follows the targets; the upper body keeps its real motion.
* **the end**: the sequence stops ``stand_s`` after B lands (at the latest when B would lift off: the
  next steps would walk off the far edge); A, which in the real walk pushes off around B's landing,
  keeps the footing it pushes off from (its toe stays on the top), so both feet are on the box. The
  pelvis follows B's shortened stride (pulled back with it) and comes to rest over that time, its real
  velocity fading out: the walker stops on the box. Where A's footing gets out of the leg's reach
  (``hold_tol``) the sequence ends earlier, but at least ``min_stand_s`` after B lands.
* **checks**: each candidate footfall is tried in turn (random order) until one gives a step whose
  feet rest on the top (``max_gap_mm``) and whose largest joint acceleration is at most
  ``max_accel_ratio`` times the real walk's over the same frames.

``meta["checks"]``: ``physics_checks`` (the box is static), ``foot_contact_gap_mm`` (lowest point of
each foot above the box top over its stance frames on the box: median, max, min), ``root_rise_m``,
``max_accel_ratio`` (largest joint acceleration over the source's, same frames).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicHermiteSpline

from kinpoly.geometry import rotations as rot
from kinpoly.humanoid.fk import forward_kinematics_np, geom_extent, geom_lowest_z
from kinpoly.humanoid.ik import KNEE_LIMITS, KNEE_REG, LEGS, foot_points, point_positions, solve_ik, target_errors
from kinpoly.humanoid.skeleton import MUJOCO_NAMES
from kinpoly.motion.clip import MotionClip
from kinpoly.scene.objects import STEP_BOX_HALF
from kinpoly.scene.sequence import EgoSequence
from kinpoly.synth.common import (SynthSkip, WalkPath, make_sequence, max_joint_accel,
                                  one_torch_thread, physics_checks, smootherstep, walk_path)

#: box top height (m)
TOP = 2.0 * STEP_BOX_HALF[2]
_FOOT = {side: (MUJOCO_NAMES.index(f"{side}_Ankle"), MUJOCO_NAMES.index(f"{side}_Toe")) for side in "LR"}


@dataclass(frozen=True)
class StepParams:
    """How a walking clip becomes a step up (defaults used by ``synth_step``)."""

    min_duration_s: float = 4.0  #: shorter clips are skipped
    min_speed: float = 0.3  #: m/s; a slower median speed is not walking
    max_facing_deg: float = 40.0  #: pelvis yaw vs direction of travel (walking sideways/backwards is skipped)
    max_turn_deg: float = 20.0  #: heading change allowed over the steps onto the box
    plant_height: float = 0.03  #: a foot whose lowest point is below this (m) ...
    plant_speed: float = 0.3  #: ... and whose ankle or toe moves slower than this (m/s) is planted
    min_plant_frames: int = 4  #: shorter planted runs are not footfalls
    min_approach_s: float = 1.2  #: the first foot lands on the box at least this long after the start
    inside_margin: tuple[float, float] = (0.04, 0.10)  #: A's heel this far (m, drawn) past the near edge
    far_margin: float = 0.03  #: B's toe stays this far (m) inside the far edge ...
    max_pull: float = 0.3  #: ... its stride shortened by at most this much (m)
    outside_margin: float = 0.05  #: the last footfall on the floor ends this far (m) before the near edge
    side_margin: float = 0.05  #: both feet stay this far (m) inside the box's sides
    lateral_jitter: float = 0.05  #: the box's centre is drawn this far (m) either side of the feet's
    clearance: float = 0.05  #: the swing feet pass over the near edge this high (m) above the top ...
    edge_margin: float = 0.05  #: ... from when their front comes this close (m) to the edge
    min_lift_s: float = 0.27  #: a swing foot rises this long at least before its front reaches the edge ...
    max_slowdown: float = 0.3  #: ... re-timed (slowed to no less than this speed at first) when it would be sooner
    rise_tail_s: float = 0.15  #: the pelvis finishes rising this long after B lands
    stand_s: float = 0.4  #: the sequence ends this long after B lands (A stays on its last footing) ...
    hold_tol: float = 0.01  #: ... or earlier, where A's footing is farther than this (m) out of reach ...
    min_stand_s: float = 0.1  #: ... but not sooner than this after B lands
    max_accel_ratio: float = 1.5  #: a step whose largest joint acceleration exceeds the walk's by more: skip
    max_gap_mm: float = 20.0  #: a stance foot farther than this from the top (either way): skip


@dataclass(frozen=True)
class Footfall:
    """One planted run of a foot: ``side`` "L"/"R", frames [``down``, ``up``] (heel strike, toe-off)."""

    side: str
    down: int
    up: int


def footfalls(qpos: np.ndarray, fps: float, params: StepParams = StepParams()) -> list[Footfall]:
    """The footfalls of a walk qpos (T, 76), in time order (both feet)."""
    pos, mats = forward_kinematics_np(qpos)
    low = geom_lowest_z(pos, mats)
    out = []
    for side, (ankle, toe) in _FOOT.items():
        speed = np.minimum(*(np.linalg.norm(np.gradient(pos[:, k, :2], axis=0), axis=1) * fps for k in (ankle, toe)))
        planted = (np.minimum(low[:, ankle], low[:, toe]) < params.plant_height) & (speed < params.plant_speed)
        # runs of planted frames (a one- or two-frame dropout inside a stance does not split it)
        edges = np.diff(np.concatenate([[0], planted.astype(int), [0]]))
        runs = list(zip(np.nonzero(edges == 1)[0], np.nonzero(edges == -1)[0] - 1))
        merged = []
        for a, b in runs:
            if merged and a - merged[-1][1] <= 3:
                merged[-1] = (merged[-1][0], b)
            else:
                merged.append((a, b))
        out += [Footfall(side, int(a), int(b)) for a, b in merged if b - a + 1 >= params.min_plant_frames]
    return sorted(out, key=lambda f: f.down)


@dataclass(frozen=True)
class _Plan:
    """Where the box goes for footfalls ``steps`` = (A's previous, B's previous, A onto the box, B onto
    the box), in the heading frame at A's landing (``origin``, ``forward`` (2,) unit, ``left``)."""

    steps: tuple[Footfall, Footfall, Footfall, Footfall]
    origin: np.ndarray
    forward: np.ndarray
    left: np.ndarray
    near_edge: float  #: along ``forward``, from ``origin``
    lateral: float  #: box centre along ``left``
    pull: float  #: B's stride shortening (m)

    def box_pose(self) -> np.ndarray:
        pivot = self.origin + (self.near_edge + STEP_BOX_HALF[0]) * self.forward + self.lateral * self.left
        yaw = np.arctan2(self.forward[1], self.forward[0])
        return np.concatenate([pivot, [0.0], rot.quat_from_yaw(np.array([yaw]))[0]])


def _plan(steps, pos, mats, path: WalkPath, rng: np.random.Generator, params: StepParams) -> _Plan | str:
    """Box placement for one choice of footfalls, or why it does not fit."""
    _, prev_b, a, b = steps
    origin = path.centre[a.down]
    forward = path.direction()[a.down]
    left = np.array([-forward[1], forward[0]])
    u, l3 = np.append(forward, 0.0), np.append(left, 0.0)

    def extent(step: Footfall, direction) -> np.ndarray:
        """Per frame of the footfall, how far the foot reaches along ``direction`` from ``origin``."""
        t = np.arange(step.down, step.up + 1)
        d = np.broadcast_to(direction, (len(t), 3))
        return geom_extent(pos[t], mats[t], d)[:, _FOOT[step.side]].max(axis=1) - np.append(origin, 0.0) @ direction

    heel_a = -extent(a, -u).max()
    near_edge = heel_a - rng.uniform(*params.inside_margin)
    if extent(prev_b, u).max() > near_edge - params.outside_margin:
        return "the footfall before the step-up ends too close to the box (short steps)"
    pull = max(0.0, extent(b, u).max() + params.far_margin - (near_edge + 2.0 * STEP_BOX_HALF[0]))
    if pull > params.max_pull:
        return f"the second foot would have to land {pull:.2f} m short (at most {params.max_pull})"
    sides = [(extent(s, l3).max(), -extent(s, -l3).max()) for s in (a, b)]
    hi, lo = max(s[0] for s in sides), min(s[1] for s in sides)
    room = STEP_BOX_HALF[1] - params.side_margin - 0.5 * (hi - lo)
    if room < 0:
        return "the feet are too far apart sideways for the box"
    lateral = 0.5 * (hi + lo) + rng.uniform(-1.0, 1.0) * min(room, params.lateral_jitter)
    return _Plan(steps, origin, forward, left, float(near_edge), float(lateral), float(pull))


def _swing_lift(T: int, lift_off: int, edge: int, land: int, height: float, clearance: float) -> np.ndarray:
    """(T,) vertical offset of a foot stepping onto the top: 0 until ``lift_off``, rising to ``height +
    clearance`` at ``edge`` (when its front nears the box), settling to ``height`` at ``land`` and after."""
    t = np.arange(T, dtype=np.float64)
    up = (height + clearance) * smootherstep((t - lift_off) / max(edge - lift_off, 1))
    down = height + clearance * (1.0 - smootherstep((t - edge) / max(land - edge, 1)))
    return np.where(t <= edge, up, down)


def _edge_frame(front: np.ndarray, lift_off: int, land: int, edge: float) -> int:
    """First frame in [lift_off, land] at which ``front`` (T,) reaches ``edge`` (``land`` if none)."""
    near = np.nonzero(front[lift_off:land + 1] >= edge)[0]
    return lift_off + (int(near[0]) if len(near) else land - lift_off)


def _swing_warp(T: int, lift_off: int, late: int, early: int, land: int) -> np.ndarray:
    """(T,) source time of each frame: the identity outside the swing [``lift_off``, ``land``]; inside,
    slowed at first so that source frame ``early`` is reached at frame ``late``, then catching up
    (monotone cubic Hermite, speed 1 at both ends). The swing foot rises first, then swings forward,
    as a trailing foot does stepping up."""
    knots = np.array([lift_off, late, land], dtype=np.float64)
    values = np.array([lift_off, early, land], dtype=np.float64)
    secants = np.diff(values) / np.diff(knots)
    # the middle slope: the catch-up speed, capped so the spline stays monotone (Fritsch-Carlson)
    slopes = np.array([min(1.0, 3.0 * secants[0]), min(secants[1], 3.0 * secants[0]), min(1.0, 3.0 * secants[1])])
    t = np.arange(T, dtype=np.float64)
    inside = (t > lift_off) & (t < land)
    out = t.copy()
    out[inside] = CubicHermiteSpline(knots, values, slopes)(t[inside])
    return out


def _stopping_root(root: np.ndarray, pull: np.ndarray, lift_off: int, land: int, stop: int) -> np.ndarray:
    """(T, 2) root path that follows B's shortened stride and comes to rest on the box: pulled back
    smoothly by ``pull`` (2,) over B's swing [``lift_off``, ``land``], then with its real velocity fading
    out (``smootherstep``) until it stands still at ``stop``."""
    T = len(root)
    t = np.arange(T)
    out = root - smootherstep((t - lift_off) / max(land - lift_off, 1))[:, None] * pull
    keep = 1.0 - smootherstep((t - land) / max(stop - land, 1))
    step = np.diff(out, axis=0, prepend=out[:1]) * keep[:, None]
    after = t > land
    out[after] = out[land] + np.cumsum(step[after], axis=0)
    return out


def synth_step(clip: MotionClip, rng: np.random.Generator, params: StepParams = StepParams()) -> EgoSequence:
    """A ``step`` sequence from a real walking ``clip`` (module doc); ``SynthSkip`` if it cannot serve.

    ``meta``: ``synthetic`` True, ``step_frame`` (A lands on the box), ``second_step_frame`` (B lands),
    ``first_foot`` (A: "L" or "R"), ``stance_on_box`` {"L": [first, last], "R": [first, last]} frames
    of each foot on the box, ``stride_shortening_m``,
    ``root_rise_m`` (median pelvis height once it has risen, to the end, minus the median before A's
    landing), ``checks`` = ``physics_checks`` against the source (same frames) plus
    ``foot_contact_gap_mm`` {median, max, min} and ``max_accel_ratio``.
    """
    with one_torch_thread():
        return _step(clip, rng, params)


def _step(clip: MotionClip, rng: np.random.Generator, params: StepParams) -> EgoSequence:
    if clip.duration_s < params.min_duration_s:
        raise SynthSkip(f"{clip.duration_s:.1f} s is shorter than {params.min_duration_s} s")
    fps, T = clip.fps, clip.num_frames
    path = walk_path(clip.qpos, fps)
    if np.median(path.speed) < params.min_speed:
        raise SynthSkip(f"median speed {np.median(path.speed):.2f} m/s is below {params.min_speed} m/s: not walking")
    facing = path.facing_offset_deg()
    if facing > params.max_facing_deg:
        raise SynthSkip(f"the pelvis faces {facing:.0f} deg away from the direction of travel: not walking forward")
    pos, mats = forward_kinematics_np(clip.qpos)
    falls = footfalls(clip.qpos, fps, params)
    low = geom_lowest_z(pos, mats)
    candidates, reasons = [], []
    for i in range(2, len(falls) - 1):
        steps = tuple(falls[i - 2:i + 2])
        if [s.side for s in steps] != [steps[0].side, steps[1].side] * 2 or steps[0].side == steps[1].side:
            continue  # a footfall missed: the feet do not alternate
        a = steps[2]
        if a.down < params.min_approach_s * fps or a.up >= T - 1:
            continue
        turn = np.degrees(np.ptp(path.heading[steps[0].down:a.up + 1]))
        if turn > params.max_turn_deg:
            reasons.append(f"the walk turns {turn:.0f} deg there")
            continue
        candidates.append(steps)
    for k in rng.permutation(len(candidates)):
        plan = _plan(candidates[k], pos, mats, path, rng, params)
        try:
            if isinstance(plan, str):
                raise SynthSkip(plan)
            return _step_up(clip, plan, pos, mats, low, params)
        except SynthSkip as exc:
            reasons.append(str(exc))
    why = "; ".join(sorted(set(reasons))) or "no four alternating footfalls after the approach"
    raise SynthSkip(f"no footfalls to step up with ({why})")


def _step_up(clip: MotionClip, plan: _Plan, pos: np.ndarray, mats: np.ndarray, low: np.ndarray,
             params: StepParams) -> EgoSequence:
    """The step sequence for one placement (module doc); body poses and lowest geom points of the clip."""
    fps, T = clip.fps, clip.num_frames
    prev_a, prev_b, a, b = plan.steps
    end = min(b.down + int(round(params.stand_s * fps)), b.up, T - 1) + 1
    forward3 = np.append(plan.forward, 0.0)
    t = np.arange(T)
    targets = {}
    ahead = np.broadcast_to(forward3, (T, 3))
    for foot, before, onto in ((a.side, prev_a, a), (b.side, prev_b, b)):
        pull = plan.pull * smootherstep((t - before.up) / max(onto.down - before.up, 1)) if onto is b else 0 * t
        # the foot's front along the heading (pulled back) and the frame it comes within edge_margin of
        # the near edge; a foot that would get there before it has had min_lift_s to rise is re-timed
        front = (geom_extent(pos, mats, ahead)[:, _FOOT[foot]].max(axis=1) - np.append(plan.origin, 0.0) @ forward3
                 - pull)
        edge = _edge_frame(front, before.up, onto.down, plan.near_edge - params.edge_margin)
        lift_frames = int(np.ceil(params.min_lift_s * fps))
        warp = t.astype(np.float64)
        if edge - before.up < lift_frames:
            if edge - before.up < params.max_slowdown * lift_frames or before.up + lift_frames >= onto.down:
                raise SynthSkip(f"the {foot} foot reaches the box edge {(edge - before.up) / fps:.2f} s after "
                                f"lifting off: too soon to rise over it")
            warp = _swing_warp(T, before.up, before.up + lift_frames, edge, onto.down)
            front = np.interp(warp, t, front)
            edge = _edge_frame(front, before.up, onto.down, plan.near_edge - params.edge_margin)
        # on the box the foot's lowest point rests on the top (the real stance foot hovers or sinks a few
        # mm to cm); in the swing before, it rises over the edge and settles there
        rest = TOP - low[:, list(_FOOT[foot])].min(axis=1)
        lift = np.where(t >= onto.down, rest, _swing_lift(T, before.up, edge, onto.down, rest[onto.down],
                                                          params.clearance))
        for key, p in point_positions(clip.qpos, foot_points(foot)).items():
            p = np.stack([np.interp(warp, t, p[:, c]) for c in range(3)], axis=1)
            p[:, 2] += lift
            if onto is a:  # A stays where it pushes off from until the end (it would walk on, off the box)
                p[a.up:] = p[a.up]
            targets[key] = p - pull[:, None] * forward3
    rise = TOP * smootherstep((t - a.down) / max(b.down + params.rise_tail_s * fps - a.down, 1))
    raised = clip.qpos.copy()
    raised[:, 2] += rise
    raised[:, :2] = _stopping_root(clip.qpos[:, :2], plan.pull * plan.forward, prev_b.up, b.down, end - 1)
    toe = 7 + 3 * (_FOOT[a.side][1] - 1)
    raised[a.up:, toe:toe + 3] = raised[a.up, toe:toe + 3]  # A's toes keep their push-off bend too
    window = slice(max(prev_a.up - 2, 0), end)
    edited = clip.qpos[:end].copy()
    edited[window] = solve_ik(raised[window], {n: g[window] for n, g in targets.items()}, joints=LEGS,
                              reg=KNEE_REG, limits=KNEE_LIMITS)
    # A's held footing is out of reach once the body has moved on too far: the sequence ends before
    held = np.max([e for k, e in target_errors(edited, {n: g[:end] for n, g in targets.items()}).items()
                   if (k if isinstance(k, str) else k[0]).startswith(a.side)], axis=0)
    lost = np.nonzero(held[a.up:] > params.hold_tol)[0]
    if len(lost):
        end = a.up + int(lost[0])
    if end - b.down < params.min_stand_s * fps:
        raise SynthSkip(f"the trailing foot cannot stay on the box for {params.min_stand_s} s after the second step")
    edited = edited[:end]
    if max_joint_accel(edited, fps) > params.max_accel_ratio * max_joint_accel(clip.qpos[:end], fps):
        raise SynthSkip(f"the step-up accelerates the joints more than {params.max_accel_ratio} x the real walk")
    source = clip.trimmed(0, end)
    seq = make_sequence(f"step-{clip.name}", "step", edited, source, object_pose=plan.box_pose(),
                        step_frame=a.down, second_step_frame=b.down,
                        first_foot=a.side, stance_on_box={a.side: [a.down, end - 1], b.side: [b.down, end - 1]},
                        stride_shortening_m=round(plan.pull, 4))

    new_pos, new_mats = forward_kinematics_np(edited)
    new_low = geom_lowest_z(new_pos, new_mats)
    gap_mm = 1000.0 * (np.concatenate([new_low[a.down:end, list(_FOOT[a.side])].min(axis=1),
                                       new_low[b.down:end, list(_FOOT[b.side])].min(axis=1)]) - TOP)
    worst = float(np.abs(gap_mm).max())
    if worst > params.max_gap_mm:
        raise SynthSkip(f"a foot on the box is {worst:.0f} mm off its top (at most {params.max_gap_mm})")
    risen = min(int(np.ceil(b.down + params.rise_tail_s * fps)), end - 1)
    seq.meta["root_rise_m"] = round(float(np.median(edited[risen:end, 2]) - np.median(edited[:a.down, 2])), 4)
    checks = physics_checks(seq, source)
    checks["foot_contact_gap_mm"] = {"median": round(float(np.median(gap_mm)), 2), "max": round(float(gap_mm.max()), 2),
                                     "min": round(float(gap_mm.min()), 2)}
    checks["max_accel_ratio"] = round(checks["max_accel"] / max(checks["source_max_accel"], 1e-9), 3)
    seq.meta["checks"] = checks
    return seq
