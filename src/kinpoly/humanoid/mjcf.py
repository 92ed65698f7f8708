"""Generate the MJCF of the SMPL humanoid (and optional scene objects) from code, and load it.

The model (MuJoCo 4.0.1):

* 24 bodies in MuJoCo depth-first order (``skeleton.MUJOCO_NAMES``), a free root on the Pelvis and three
  hinges (about x, y, z, nested in the per-body order of ``hinges.HINGE_ORDERS``) on each of the
  other 23 bodies: ``nq = 76``, ``nv = 75``.
* One geom per body with the SMPL mean-shape size and a density, so mass comes from volume (about 70 kg).
* 69 position actuators (PD: ``tau = kp (q_target - q) - kv qdot``, evaluated inside MuJoCo with the
  ``implicitfast`` integrator), per-joint gains in ``JOINT_GAINS``, clamped torques.
* Joint limits in ``JOINT_LIMITS_DEG``, wide enough for everyday motion (walking, running, sitting,
  squatting, reaching); their coverage of real motion is measured in ``benchmarks/motion_io.py``.
* Timestep 1/450 s; a floor plane; humanoid geoms collide with the floor and scene objects, not with each
  other (self-collision is off, as in the original release's controller).
* Contacts: every geom's ``solref`` is ``HumanoidConfig.contact_solref``, by default MuJoCo's own (a 20 ms
  time constant, critical damping). With it a foot landing sinks about 1 cm into the floor and a
  controller imitating a walk keeps its feet ~6 mm in it (the PT of the closed loop); 5 ms keeps it under
  1 mm (``benchmarks/contact_stiffness.py``). ``floor_solref`` gives the floor alone its own (MuJoCo
  ``priority``, so its contacts take it whatever they touch; ``kinpoly estimate --floor-contact-time``);
  ``contact_solimp`` sets the impedance. The shipped files were trained at 20 ms: under a 5 ms floor the
  shipped default controller imitates walks as well and the closed loop's PT falls to 0.9 mm, but it loses
  about 2 points of S_inter (docs/RESULTS.md, *A harder floor*). ``contact_margin`` (ours) makes every
  contact of the humanoid start that far outside its geoms (their MuJoCo ``margin``): the same soft contact,
  but its sink happens outside the body's surface, as in a compliant skin and sole
  (``sim.simulator.DEFAULT_CONTACT_MARGIN``, the closed loop's).
* Cameras: ``track`` (follows the humanoid's centre of mass) and ``egocentric`` (mounted on the head).

Scene objects are added through ``SceneObject`` (a list of box/capsule/... geoms, a pose, free or fixed);
the scene layer builds chairs and boxes from it.
"""

from __future__ import annotations

import functools
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field

import mujoco
import numpy as np

from kinpoly.humanoid.fk import rest_height
from kinpoly.humanoid.hinges import HINGE_ORDERS
from kinpoly.humanoid.skeleton import BODIES

TIMESTEP = 1.0 / 450.0

# (x, y, z) hinge ranges in degrees, per body, in the body's rest frame (x forward, y left, z up).
# Signs: hip/knee flexion is -y/+y, a left-arm elbow flexes about -z (or -x, depending on the upper
# arm's twist), the right one about +z (+x). Chosen to cover >= 99.5% of the frames of every retargeted
# Bandai and SAMP clip with all 69 hinges inside (``benchmarks/motion_io.py``) while staying anatomical.
JOINT_LIMITS_DEG: dict[str, tuple[tuple[float, float], ...]] = {
    "L_Hip": ((-60, 100), (-160, 70), (-90, 90)),
    "R_Hip": ((-100, 60), (-160, 70), (-90, 90)),
    "L_Knee": ((-60, 60), (-20, 170), (-70, 70)),
    "R_Knee": ((-60, 60), (-20, 170), (-70, 70)),
    "L_Ankle": ((-70, 70), (-80, 80), (-70, 70)),
    "R_Ankle": ((-70, 70), (-80, 80), (-70, 70)),
    "L_Toe": ((-60, 60), (-90, 90), (-60, 60)),
    "R_Toe": ((-60, 60), (-90, 90), (-60, 60)),
    "Torso": ((-60, 60), (-60, 90), (-60, 60)),
    "Spine": ((-60, 60), (-60, 90), (-60, 60)),
    "Chest": ((-60, 60), (-60, 90), (-60, 60)),
    "Neck": ((-70, 70), (-85, 90), (-90, 90)),
    "Head": ((-70, 70), (-70, 90), (-90, 90)),
    "L_Thorax": ((-70, 70), (-70, 70), (-70, 70)),
    "R_Thorax": ((-70, 70), (-70, 70), (-70, 70)),
    "L_Shoulder": ((-180, 180), (-180, 180), (-180, 180)),
    "R_Shoulder": ((-180, 180), (-180, 180), (-180, 180)),
    "L_Elbow": ((-150, 110), (-150, 150), (-170, 20)),
    "R_Elbow": ((-110, 150), (-150, 150), (-20, 170)),
    "L_Wrist": ((-100, 100), (-100, 100), (-100, 100)),
    "R_Wrist": ((-100, 100), (-100, 100), (-100, 100)),
    "L_Hand": ((-125, 100), (-100, 100), (-100, 100)),
    "R_Hand": ((-100, 125), (-100, 100), (-100, 100)),
}

# Proportional gain kp (N m / rad) per body; damping kv = kp / 10; torque clamp = 1 rad of error * kp.
JOINT_GAINS: dict[str, float] = {
    "L_Hip": 500, "R_Hip": 500, "L_Knee": 500, "R_Knee": 500, "L_Ankle": 400, "R_Ankle": 400,
    "L_Toe": 200, "R_Toe": 200, "Torso": 1000, "Spine": 1000, "Chest": 1000, "Neck": 500,
    "Head": 200, "L_Thorax": 400, "R_Thorax": 400, "L_Shoulder": 400, "R_Shoulder": 400,
    "L_Elbow": 300, "R_Elbow": 300, "L_Wrist": 100, "R_Wrist": 100, "L_Hand": 100, "R_Hand": 100,
}
DAMPING_RATIO = 0.1  # kv = DAMPING_RATIO * kp
#: the head-mounted camera's position in the head body's frame (m): 8 cm forward, 5 cm up
HEAD_CAMERA_OFFSET = (0.08, 0.0, 0.05)


@dataclass(frozen=True)
class GeomSpec:
    """One geom of a scene object, in the object's frame (MuJoCo sizes: half-sizes for boxes)."""

    type: str
    size: tuple[float, ...]
    pos: tuple[float, float, float] = (0.0, 0.0, 0.0)
    quat: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
    rgba: tuple[float, float, float, float] = (0.42, 0.55, 0.72, 1.0)
    #: its contacts' (time constant s, damping ratio), MuJoCo's ``solref``; None: ``contact_solref``.
    #: MuJoCo mixes the two geoms' values of a contact (the mean, with the default ``solmix``)
    solref: tuple[float, float] | None = None


@dataclass(frozen=True)
class SceneObject:
    """A rigid scene object: geoms, a world pose, a total mass, and whether it has a free joint."""

    name: str
    geoms: tuple[GeomSpec, ...]
    pos: tuple[float, float, float] = (0.0, 0.0, 0.0)
    quat: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
    mass: float = 1.0
    free: bool = True


@dataclass(frozen=True)
class HumanoidConfig:
    """Knobs of the generated model; defaults are the paper's setting (450 Hz physics)."""

    timestep: float = TIMESTEP
    friction: float = 1.0
    gain_scale: float = 1.0
    armature: float = 0.02
    self_collision: bool = False
    #: every contact's (time constant s, damping ratio): MuJoCo's ``solref``, its default here
    contact_solref: tuple[float, float] = (0.02, 1.0)
    #: every contact's impedance (dmin, dmax, width m[, midpoint, power]): MuJoCo's ``solimp``; None: MuJoCo's
    #: own (0.9, 0.95, 0.001, 0.5, 2)
    contact_solimp: tuple[float, ...] | None = None
    #: the floor's own contact (time constant s, damping ratio), which its contacts take whatever they touch
    #: (the floor geom gets MuJoCo ``priority`` 1); None: ``contact_solref``, like every other geom
    floor_solref: tuple[float, float] | None = None
    #: (m) how far outside the humanoid's geoms its contacts (with the floor and the scene objects) start: the
    #: MuJoCo ``margin`` of the 24 body geoms (MuJoCo adds the margins of a contact's two geoms); the objects' own
    #: contacts with the floor keep none
    contact_margin: float = 0.0
    objects: tuple[SceneObject, ...] = field(default_factory=tuple)


def _fmt(values) -> str:
    return " ".join(f"{float(v):.6g}" for v in np.atleast_1d(values))


def _hinges(body: str) -> list[tuple[str, tuple[float, float]]]:
    """(axis, range in degrees) of a body's hinges, in its nesting order."""
    return [(a, JOINT_LIMITS_DEG[body]["xyz".index(a)]) for a in HINGE_ORDERS[body]]


def _add_humanoid(worldbody: ET.Element, actuator: ET.Element, cfg: HumanoidConfig) -> None:
    contype, conaffinity = (1, 1) if cfg.self_collision else (1, 0)
    elements: dict[str, ET.Element] = {}
    for spec in BODIES:
        parent_el = worldbody if spec.parent is None else elements[spec.parent]
        pos = (0.0, 0.0, 0.95) if spec.parent is None else spec.pos
        body = ET.SubElement(parent_el, "body", name=spec.name, pos=_fmt(pos))
        elements[spec.name] = body
        if spec.parent is None:
            ET.SubElement(body, "freejoint", name="root")
        else:
            for axis, (lo, hi) in _hinges(spec.name):
                ET.SubElement(
                    body, "joint", name=f"{spec.name}_{axis}", type="hinge",
                    axis={"x": "1 0 0", "y": "0 1 0", "z": "0 0 1"}[axis],
                    range=_fmt(np.deg2rad((lo, hi))), armature=_fmt(cfg.armature),
                )
        geom = ET.SubElement(
            body, "geom", name=spec.name, type=spec.geom_type, size=_fmt(spec.geom_size),
            density=_fmt(spec.density), contype=str(contype), conaffinity=str(conaffinity),
            condim="3", friction=f"{cfg.friction:g} 0.005 0.0001", material="body",
        )
        if cfg.contact_margin:
            geom.set("margin", _fmt(cfg.contact_margin))
        if spec.fromto is not None:
            geom.set("fromto", _fmt(spec.fromto))
        elif spec.geom_pos is not None:
            geom.set("pos", _fmt(spec.geom_pos))
        if spec.name == "Head":
            ET.SubElement(body, "site", name="head_mount", pos="0.08 0 0.05", size="0.01")
            ET.SubElement(body, "camera", name="egocentric", pos=_fmt(HEAD_CAMERA_OFFSET),
                          xyaxes="0 -1 0 0 0 1", fovy="90")
        if spec.parent is None:
            ET.SubElement(body, "camera", name="track", mode="trackcom", pos="3.0 -3.0 0.6",
                          xyaxes="0.707 0.707 0 -0.08 0.08 0.994", fovy="45")
    for spec in BODIES[1:]:
        kp = JOINT_GAINS[spec.name] * cfg.gain_scale
        for axis, (lo, hi) in _hinges(spec.name):
            ET.SubElement(
                actuator, "position", name=f"{spec.name}_{axis}", joint=f"{spec.name}_{axis}",
                kp=_fmt(kp), kv=_fmt(kp * DAMPING_RATIO), ctrlrange=_fmt(np.deg2rad((lo, hi))),
                forcerange=_fmt((-kp, kp)),
            )


def _add_object(worldbody: ET.Element, obj: SceneObject) -> None:
    body = ET.SubElement(worldbody, "body", name=obj.name, pos=_fmt(obj.pos), quat=_fmt(obj.quat))
    if obj.free:
        ET.SubElement(body, "freejoint", name=f"{obj.name}_root")
    volumes = [_geom_volume(g) for g in obj.geoms]
    density = obj.mass / max(sum(volumes), 1e-9)
    for i, g in enumerate(obj.geoms):
        geom = ET.SubElement(
            body, "geom", name=f"{obj.name}_{i}", type=g.type, size=_fmt(g.size), pos=_fmt(g.pos),
            quat=_fmt(g.quat), rgba=_fmt(g.rgba), density=_fmt(density), contype="1",
            conaffinity="1", condim="3",
        )
        if g.solref is not None:
            geom.set("solref", _fmt(g.solref))


def _geom_volume(g: GeomSpec) -> float:
    s = g.size
    if g.type == "box":
        return 8.0 * s[0] * s[1] * s[2]
    if g.type == "sphere":
        return 4.0 / 3.0 * np.pi * s[0] ** 3
    if g.type == "cylinder":
        return np.pi * s[0] ** 2 * 2.0 * s[1]
    if g.type == "capsule":
        return np.pi * s[0] ** 2 * 2.0 * s[1] + 4.0 / 3.0 * np.pi * s[0] ** 3
    raise ValueError(f"unsupported scene geom type {g.type!r}")


def build_mjcf(cfg: HumanoidConfig = HumanoidConfig()) -> str:
    """Return the MJCF XML string of the humanoid, the floor and ``cfg.objects``."""
    root = ET.Element("mujoco", model="kinpoly_smpl_humanoid")
    ET.SubElement(root, "compiler", angle="radian", autolimits="true")
    ET.SubElement(root, "option", timestep=repr(cfg.timestep), integrator="implicitfast")
    ET.SubElement(root, "size", memory="16M")
    default = ET.SubElement(root, "default")
    solimp = {} if cfg.contact_solimp is None else {"solimp": _fmt(cfg.contact_solimp)}
    ET.SubElement(default, "geom", solref=_fmt(cfg.contact_solref), **solimp)
    visual = ET.SubElement(root, "visual")
    ET.SubElement(visual, "global", offwidth="1920", offheight="1080")
    ET.SubElement(visual, "quality", shadowsize="1024")
    ET.SubElement(visual, "map", shadowclip="3", shadowscale="0.6", znear="0.05")
    asset = ET.SubElement(root, "asset")
    ET.SubElement(asset, "texture", name="grid", type="2d", builtin="checker", width="512",
                  height="512", rgb1="0.82 0.84 0.86", rgb2="0.68 0.70 0.73")
    ET.SubElement(asset, "material", name="grid", texture="grid", texrepeat="1 1",
                  texuniform="true", reflectance="0")
    ET.SubElement(asset, "material", name="body", rgba="0.85 0.55 0.35 1")
    ET.SubElement(asset, "texture", name="sky", type="skybox", builtin="gradient",
                  rgb1="0.55 0.65 0.8", rgb2="0.95 0.95 0.97", width="256", height="256")
    worldbody = ET.SubElement(root, "worldbody")
    ET.SubElement(worldbody, "light", name="sun", directional="true", pos="0 0 5",
                  dir="-0.2 0.2 -1", diffuse="0.8 0.8 0.8", castshadow="true")
    floor = {} if cfg.floor_solref is None else {"solref": _fmt(cfg.floor_solref), "priority": "1"}
    ET.SubElement(worldbody, "geom", name="floor", type="plane", size="0 0 0.05", material="grid",
                  contype="0", conaffinity="1", condim="3", friction=f"{cfg.friction:g} 0.005 0.0001", **floor)
    actuator = ET.Element("actuator")
    _add_humanoid(worldbody, actuator, cfg)
    for obj in cfg.objects:
        _add_object(worldbody, obj)
    root.append(actuator)
    ET.indent(root)
    return ET.tostring(root, encoding="unicode")


def build_model(cfg: HumanoidConfig = HumanoidConfig()) -> mujoco.MjModel:
    """Compile the generated MJCF into an ``MjModel``."""
    return mujoco.MjModel.from_xml_string(build_mjcf(cfg))


def set_object_pose(model: mujoco.MjModel, data: mujoco.MjData, body: int, pose: np.ndarray) -> None:
    """Put the scene object of body id ``body`` at ``pose`` (7,) (position + wxyz quaternion): a free object
    (``SceneObject.free``: its one joint is free) through that joint's qpos in ``data``, a static one
    (welded to the world, no joint) through its ``body_pos``/``body_quat`` in ``model``."""
    if model.body_jntnum[body] > 0:
        adr = int(model.jnt_qposadr[model.body_jntadr[body]])
        data.qpos[adr:adr + 7] = pose
    else:
        model.body_pos[body], model.body_quat[body] = pose[:3], pose[3:]


@functools.lru_cache(maxsize=1)
def default_model() -> mujoco.MjModel:
    """The humanoid alone with default settings, compiled once per process (treat as read-only)."""
    return build_model()


def humanoid_summary(model: mujoco.MjModel | None = None) -> dict:
    """``{"nq", "nv", "nu", "nbody", "mass_kg", "height_m"}`` (``nbody`` counts the world body).

    Height is from the lowest foot geom to the top of the head in the rest pose.
    """
    model = default_model() if model is None else model
    root_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, BODIES[0].name)
    return {
        "nq": int(model.nq), "nv": int(model.nv), "nu": int(model.nu), "nbody": int(model.nbody),
        "mass_kg": round(float(model.body_subtreemass[root_id]), 3),
        "height_m": round(rest_height(), 3),
    }
