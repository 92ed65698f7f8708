"""Scene objects of the original release (chair, push box, step box) and a static obstacle.

Each factory returns a ``kinpoly.humanoid.mjcf.SceneObject`` placed by a 6-DoF pose (``pos`` xyz in
metres, ``quat`` wxyz). The pose is the object's *pivot on the floor*: its geoms are offset upward in
the object frame so that an object placed at ``z = 0`` rests on the floor (its lowest face at z = 0).

Sizes are MuJoCo half-sizes in metres, the original release's numbers (``shared/docs/REFERENCE.md``):

=========  ===================================================  ========  ==========
class      geoms (half-sizes, object frame)                     mass      joint
=========  ===================================================  ========  ==========
chair      seat box 0.209 x 0.165 x 0.2 (top at 0.4 m);         10 kg     free
           back box 0.209 x 0.021 x 0.33 on the seat's -y edge,
           its top tilted 14 degrees backward (towards -y)
push_box   box 0.15 x 0.19 x 0.12                               1 kg      free
step_box   box 0.4 x 0.4 x 0.17 (top at 0.34 m)                 40 kg     free
obstacle   cylinder radius 0.25, half-height 0.9 (1.8 m tall)   static    none (welded)
=========  ===================================================  ========  ==========

The chair's frame follows the release's numbers: the seat is 0.418 m wide along x and 0.33 m deep
along y, the back stands on the -y edge, so the chair *faces +y* (someone sitting on it looks along
+y); rotate it with ``quat`` to face elsewhere. REFERENCE does not give the chair's mass; 10 kg is our
choice. Every seat (the SAMP sofas, armchairs and table edges too) is such a solid box down to the
floor, so the simulated feet bump it on the way in, the sitter pushes it sitting down, and a 10 kg box
can slide away from under the sitter. 40 kg halved that and the resets, but then the ground truth,
imitated by the controllers, no longer met the sit rule on 2 of the 27 test sit-downs (the fitted seats
presumably rely on the box giving a little under a rolled sitter) and the closed loop did no better on
test; nor did a 40 kg seat that gives (``CHAIR_CONTACT_TIME`` 60 ms, off by default) (docs/RESULTS.md,
*A chair that stays put*; ``benchmarks/chair_motion.py``). A seat on four legs (``CHAIR_LEGS``, off by
default: room under it for the feet) tipped over in the loop and did worse at every mass (*A seat on
legs, and a seat for the buttocks*). The obstacle's size
is ours too (a tall post, about a person's height). Masses are spread over the geoms by volume (uniform
density).
"""

from __future__ import annotations

import itertools
import math
from typing import Callable, Mapping

from kinpoly.errors import KinpolyError
from kinpoly.humanoid.mjcf import GeomSpec, SceneObject

#: seat box half-sizes (m) and the derived seat-top height
CHAIR_SEAT_HALF = (0.209, 0.165, 0.2)
CHAIR_BACK_HALF = (0.209, 0.021, 0.33)
CHAIR_BACK_TILT_DEG = 14.0
CHAIR_MASS = 10.0
#: the chair's contact time constant (s; MuJoCo's solref, damping ratio 1), softer than the default 20 ms
#: for a seat that gives like upholstery; None: the model's ``contact_solref`` (rigid, the default)
CHAIR_CONTACT_TIME: float | None = None
#: the seat as a slab on four legs instead of a solid box down to the floor: (slab thickness, leg
#: half-width) in metres, room for the feet under it; None: the solid box (the default)
CHAIR_LEGS: tuple[float, float] | None = None
CHAIR_SEAT_TOP = 2.0 * CHAIR_SEAT_HALF[2]
PUSH_BOX_HALF = (0.15, 0.19, 0.12)
PUSH_BOX_MASS = 1.0
STEP_BOX_HALF = (0.4, 0.4, 0.17)
STEP_BOX_MASS = 40.0
OBSTACLE_RADIUS = 0.25
OBSTACLE_HALF_HEIGHT = 0.9

_WOOD = (0.62, 0.45, 0.3, 1.0)
_CARDBOARD = (0.78, 0.63, 0.42, 1.0)
_STEP = (0.45, 0.5, 0.58, 1.0)
_OBSTACLE = (0.75, 0.25, 0.22, 1.0)

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]


def _pose(pos, quat) -> tuple[Vec3, Quat]:
    try:
        p = tuple(float(v) for v in pos)
        q = tuple(float(v) for v in quat)
    except (TypeError, ValueError) as exc:
        raise KinpolyError(f"object pose must be numbers: pos {pos!r}, quat {quat!r}") from exc
    if len(p) != 3 or len(q) != 4:
        raise KinpolyError(f"object pose needs pos (3) and quat wxyz (4), got {len(p)} and {len(q)}")
    n = math.sqrt(sum(v * v for v in q))
    if not math.isfinite(n) or n < 1e-9 or not all(math.isfinite(v) for v in p):
        raise KinpolyError(f"object pose is not finite / quaternion is zero: pos {p}, quat {q}")
    return p, tuple(v / n for v in q)  # type: ignore[return-value]


def chair(pos=(0.0, 0.0, 0.0), quat=(1.0, 0.0, 0.0, 0.0), name: str = "chair",
          mass: float | None = None, seat_half=CHAIR_SEAT_HALF,
          back_half_height: float = CHAIR_BACK_HALF[2]) -> SceneObject:
    """A chair: seat box on the floor plus a back box tilted 14 degrees backward; free joint.

    ``seat_half`` (hx, hy, hz) sizes the seat (its top at ``2 hz``); ``back_half_height`` 0 leaves the
    back out (a stool, a step, a table edge). Defaults: the original release's chair; ``mass`` None is
    this module's ``CHAIR_MASS`` as it is when called (``benchmarks/chair_motion.py`` varies it).
    """
    mass = CHAIR_MASS if mass is None else mass
    solref = None if CHAIR_CONTACT_TIME is None else (float(CHAIR_CONTACT_TIME), 1.0)
    p, q = _pose(pos, quat)
    sx, sy, sz = (float(v) for v in seat_half)
    bx, by, bz = sx, CHAIR_BACK_HALF[1], float(back_half_height)
    if min(sx, sy, sz) <= 0 or bz < 0:
        raise KinpolyError(f"chair sizes must be positive: seat {seat_half}, back {back_half_height}")
    tilt = math.radians(CHAIR_BACK_TILT_DEG)
    # the back's bottom edge rests on the seat's top rear edge; rotating about +x tilts its top to -y
    pivot_y, pivot_z = -sy + by, 2.0 * sz
    back_pos = (0.0, pivot_y - bz * math.sin(tilt), pivot_z + bz * math.cos(tilt))
    back_quat = (math.cos(tilt / 2.0), math.sin(tilt / 2.0), 0.0, 0.0)
    geoms = _seat_geoms(sx, sy, sz, solref)
    if bz > 0:
        geoms.append(GeomSpec("box", (bx, by, bz), pos=back_pos, quat=back_quat, rgba=_WOOD, solref=solref))
    return SceneObject(name=name, geoms=tuple(geoms), pos=p, quat=q, mass=float(mass), free=True)


def _seat_geoms(sx: float, sy: float, sz: float, solref) -> list[GeomSpec]:
    """The seat (half-sizes sx, sy, sz; top at ``2 sz``): a solid box, or with ``CHAIR_LEGS`` set, a slab
    on four legs at its corners (a seat too low for legs under the slab stays a box)."""
    if CHAIR_LEGS is None or 2.0 * sz <= CHAIR_LEGS[0] + 0.02:
        return [GeomSpec("box", (sx, sy, sz), pos=(0.0, 0.0, sz), rgba=_WOOD, solref=solref)]
    slab_half, leg = 0.5 * float(CHAIR_LEGS[0]), min(float(CHAIR_LEGS[1]), sx, sy)
    leg_half = sz - slab_half  # the legs reach from the floor to the slab's underside
    geoms = [GeomSpec("box", (sx, sy, slab_half), pos=(0.0, 0.0, 2.0 * sz - slab_half), rgba=_WOOD,
                      solref=solref)]
    for x, y in itertools.product((sx - leg, leg - sx), (sy - leg, leg - sy)):
        geoms.append(GeomSpec("box", (leg, leg, leg_half), pos=(x, y, leg_half), rgba=_WOOD, solref=solref))
    return geoms


def push_box(pos=(0.0, 0.0, 0.0), quat=(1.0, 0.0, 0.0, 0.0), name: str = "push_box",
             mass: float = PUSH_BOX_MASS, half=PUSH_BOX_HALF) -> SceneObject:
    """The 1 kg box to push (half-sizes 0.15 x 0.19 x 0.12), resting on the floor; free joint."""
    p, q = _pose(pos, quat)
    half = tuple(float(v) for v in half)
    geoms = (GeomSpec("box", half, pos=(0.0, 0.0, half[2]), rgba=_CARDBOARD),)
    return SceneObject(name=name, geoms=geoms, pos=p, quat=q, mass=float(mass), free=True)


def step_box(pos=(0.0, 0.0, 0.0), quat=(1.0, 0.0, 0.0, 0.0), name: str = "step_box",
             mass: float = STEP_BOX_MASS, half=STEP_BOX_HALF) -> SceneObject:
    """The 40 kg box to step onto (half-sizes 0.4 x 0.4 x 0.17, top at 0.34 m); free joint."""
    p, q = _pose(pos, quat)
    half = tuple(float(v) for v in half)
    geoms = (GeomSpec("box", half, pos=(0.0, 0.0, half[2]), rgba=_STEP),)
    return SceneObject(name=name, geoms=geoms, pos=p, quat=q, mass=float(mass), free=True)


def obstacle(pos=(0.0, 0.0, 0.0), quat=(1.0, 0.0, 0.0, 0.0), name: str = "obstacle",
             radius: float = OBSTACLE_RADIUS, half_height: float = OBSTACLE_HALF_HEIGHT) -> SceneObject:
    """A static post to walk around: a cylinder (radius 0.25 m, 1.8 m tall) welded to the world."""
    p, q = _pose(pos, quat)
    geoms = (GeomSpec("cylinder", (float(radius), float(half_height)), pos=(0.0, 0.0, float(half_height)),
                      rgba=_OBSTACLE),)
    return SceneObject(name=name, geoms=geoms, pos=p, quat=q, mass=100.0, free=False)


#: object class name -> factory ``f(pos, quat, name=...)``
OBJECT_CLASSES: dict[str, Callable[..., SceneObject]] = {
    "chair": chair,
    "push_box": push_box,
    "step_box": step_box,
    "obstacle": obstacle,
}


def for_object_class(entries, object_class: str | None):
    """The entry of a per-scene choice for a scene with ``object_class`` (None or '': no object):
    ``entries`` itself unless it is a dict of object class -> entry (ours: ``--uhc-for``, ``--kin-for``),
    else that class's entry, the ``None`` entry for every other scene."""
    if not isinstance(entries, Mapping):
        return entries
    return entries.get(object_class or None, entries[None])


#: object class -> its default size vector (the meaning of ``size`` in ``make_object``)
OBJECT_SIZES: dict[str, tuple[float, ...]] = {
    "chair": (*CHAIR_SEAT_HALF, CHAIR_BACK_HALF[2]),  # seat half-sizes, back half-height (0: none)
    "push_box": PUSH_BOX_HALF,  # half-sizes
    "step_box": STEP_BOX_HALF,  # half-sizes
    "obstacle": (OBSTACLE_RADIUS, OBSTACLE_HALF_HEIGHT),  # radius, half-height
}


def make_object(cls: str, pos=(0.0, 0.0, 0.0), quat=(1.0, 0.0, 0.0, 0.0),
                name: str | None = None, size=None) -> SceneObject:
    """Build a scene object by class name (``OBJECT_CLASSES``); ``name`` defaults to the class name.

    ``size`` (optional) is the class's size vector, as ``OBJECT_SIZES`` lists it: chair ``(hx, hy, hz,
    back_half_height)``, boxes ``(hx, hy, hz)``, obstacle ``(radius, half_height)``.
    """
    factory = OBJECT_CLASSES.get(cls)
    if factory is None:
        raise KinpolyError(f"unknown scene object class {cls!r} (known: {', '.join(OBJECT_CLASSES)})")
    name = cls if name is None else name
    if size is None:
        return factory(pos, quat, name=name)
    try:
        size = tuple(float(v) for v in size)
    except (TypeError, ValueError) as exc:
        raise KinpolyError(f"object size must be numbers, got {size!r}") from exc
    if len(size) != len(OBJECT_SIZES[cls]) or not all(math.isfinite(v) and v >= 0 for v in size):
        raise KinpolyError(f"a {cls} size is {len(OBJECT_SIZES[cls])} non-negative numbers, got {size}")
    if cls == "chair":
        return chair(pos, quat, name=name, seat_half=size[:3], back_half_height=size[3])
    if cls == "obstacle":
        return obstacle(pos, quat, name=name, radius=size[0], half_height=size[1])
    return factory(pos, quat, name=name, half=size)
