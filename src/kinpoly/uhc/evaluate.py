"""Evaluate a trained controller: imitate each clip from its first frame with the mean action.

No early termination: every clip runs to its end. A clip fails if at any frame the humanoid's mean joint
position deviation from the reference exceeds 0.5 m or the simulation diverges (a fall). Per clip and in
summary: success, E_root, E_mpjpe (mm), E_acc (mm/frame^2), the mean residual root force (N), and foot
sliding FS (mm, ``metrics.foot_sliding_mm``) of the simulated motion beside the reference's own
(``ref_fs_mm``). The two differ even for near-perfect tracking: simulated stance feet stand on the floor
where a reference's may hover (``benchmarks/foot_sliding.py``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping

import numpy as np
import torch

from kinpoly.errors import KinpolyError
from kinpoly.humanoid.mjcf import HumanoidConfig, SceneObject
from kinpoly.metrics import accel_error_mm, foot_sliding_mm, mpjpe_mm, root_error
from kinpoly.motion.clip import MotionClip
from kinpoly.rl.fast import GaussianMean
from kinpoly.scene.objects import for_object_class
from kinpoly.sim.replay import toe_positions
from kinpoly.sim.simulator import HumanoidSim
from kinpoly.uhc.env import NU, RESIDUAL_SCALE, reference_fk
from kinpoly.uhc.expert import ComputedTorqueExpert
from kinpoly.uhc.fast import control as fast_control
from kinpoly.uhc.observation import observation
from kinpoly.training import float_state
from kinpoly.threads import one_blas_thread
from kinpoly.uhc.train import build_networks, config_from_dict

FAIL_DEVIATION_M = 0.5


def load_policy(checkpoint: str | Path):
    """The Gaussian policy of a training checkpoint (``checkpoint.pt`` or its run folder)."""
    path = Path(checkpoint)
    if path.is_dir():
        path = path / "checkpoint.pt"
    if not path.is_file():
        raise KinpolyError("checkpoint not found", path)
    try:
        saved = torch.load(path, weights_only=False, map_location="cpu")
        config = config_from_dict(saved["config"])
        policy, _, _ = build_networks(config.policy)
        policy.load_state_dict(float_state(saved["policy"]))
    except (KeyError, RuntimeError, EOFError, TypeError) as exc:
        raise KinpolyError(f"not a kinpoly UHC checkpoint ({type(exc).__name__}: {exc})", path) from None
    policy.eval()
    return policy


#: the ``checkpoint`` name that selects the model-based teacher (``kinpoly.uhc.expert``) instead
EXPERT = "expert"


def load_controller(checkpoint: str | Path):
    """``load_policy(checkpoint)``, or the model-based teacher when ``checkpoint`` is ``"expert"``."""
    return ComputedTorqueExpert() if str(checkpoint) == EXPERT else load_policy(checkpoint)


def load_controllers(checkpoint: str | Path, per_class: Mapping[str, str | Path] | None = None):
    """``load_controller(checkpoint)``, or with ``per_class`` entries (object class -> checkpoint; ours)
    a dict of object class -> controller whose ``None`` entry is ``checkpoint``'s (:func:`controller_for`)."""
    default = load_controller(checkpoint)
    if not per_class:
        return default
    return {None: default, **{cls: load_controller(path) for cls, path in per_class.items()}}


def controller_for(controller, object_class: str | None):
    """The controller that simulates a scene with ``object_class`` (None: no object): ``controller``
    itself, or, from a dict of object class -> controller (ours: ``--uhc-for``), that class's entry, the
    ``None`` entry for every other scene."""
    return for_object_class(controller, object_class)


@dataclass
class ClipResult:
    name: str
    frames: int
    success: bool
    e_root: float
    mpjpe_mm: float
    e_acc: float
    residual_force_mean: float
    simulated: MotionClip
    fs_mm: float = float("nan")  # foot sliding of the simulated motion
    ref_fs_mm: float = float("nan")  # foot sliding of the reference clip
    #: object name -> (T, 3) world position of each scene object per frame
    object_pos: dict[str, np.ndarray] = field(default_factory=dict)
    #: object name -> (T, 24) bool: which humanoid bodies (MuJoCo order) touch it per frame
    object_contact: dict[str, np.ndarray] = field(default_factory=dict)
    #: (steps, 3) the residual root force (N, world frame) applied at each control step
    residual_force: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))

    @property
    def residual_vertical_mean(self) -> float:
        """The residual force's mean vertical component (N, up positive; 0 without steps)."""
        return float(self.residual_force[:, 2].mean()) if len(self.residual_force) else 0.0

    def row(self) -> dict:
        return {"clip": self.name, "frames": self.frames, "success": self.success,
                "e_root": round(self.e_root, 4), "mpjpe_mm": round(self.mpjpe_mm, 2),
                "e_acc": round(self.e_acc, 3), "residual_force_mean": round(self.residual_force_mean, 2),
                "residual_vertical_mean": round(self.residual_vertical_mean, 2),
                "fs_mm": round(self.fs_mm, 2), "ref_fs_mm": round(self.ref_fs_mm, 2)}


@torch.no_grad()
def control(controller, qpos: np.ndarray, qvel: np.ndarray, target: np.ndarray, target_vel: np.ndarray,
            sim_fk=None, target_fk=None, scene_qpos=None) -> tuple[np.ndarray, np.ndarray]:
    """One control step of a controller (learned policy: its mean action; or the model-based teacher)
    driving the humanoid at ``qpos`` (76,), ``qvel`` (75,) towards ``target`` (76,) moving at
    ``target_vel`` (75,; the teacher uses it, the policy sees only poses). ``sim_fk``/``target_fk``: the
    FK of ``qpos``/``target`` (each (1, 24, 3), (1, 24, 4)) when known; ``scene_qpos``: the scene objects'
    current qpos (``HumanoidSim.scene_qpos``; the teacher plans its contacts with them). Returns the PD targets (69,) and
    the residual root force/torque (6,) in N, N m, as ``HumanoidSim.step`` takes them."""
    if isinstance(controller, ComputedTorqueExpert):
        action = controller.action(qpos, qvel, target, target_vel, scene_qpos)[0]
        return target[7:] + action[:NU], action[NU:]
    pd, residual = policy_control(controller, qpos[None], qvel[None], target[None], sim_fk, target_fk)
    return pd[0], residual[0]


@torch.no_grad()
def policy_control(policy, qpos: np.ndarray, qvel: np.ndarray, target: np.ndarray, sim_fk=None,
                   target_fk=None) -> tuple[np.ndarray, np.ndarray]:
    """``control`` of a learned policy for N humanoids at once: qpos (N, 76), qvel (N, 75), targets
    (N, 76), FK (N, 24, 3), (N, 24, 4) when known -> PD targets (N, 69), residuals (N, 6) in N, N m."""
    obs = observation(torch.as_tensor(qpos), torch.as_tensor(qvel), torch.as_tensor(target),
                      sim_fk=sim_fk, target_fk=target_fk)
    action = policy.mean(obs.float()).double().numpy()
    return target[:, 7:] + action[:, :NU], action[:, NU:] * RESIDUAL_SCALE


@torch.no_grad()
def evaluate_clip(policy, clip: MotionClip, objects: tuple[SceneObject, ...] = (),
                  config: HumanoidConfig | None = None) -> ClipResult:
    """Run one clip through the controller in the simulator (see the module docstring), in a scene with
    ``objects`` (their positions and contacts with the humanoid are recorded per frame); ``config``: the
    simulated model's knobs (default: ``HumanoidConfig()``). ``policy`` is a
    learned Gaussian policy (its mean acts, by the torch modules), the numpy mirror of one
    (``uhc.fast.controller_mean``: the same mean to float32 rounding, about twice as fast per clip:
    ``benchmarks/uhc_throughput.py``) or
    the model-based ``ComputedTorqueExpert`` (it plans with ``objects`` and ``config``'s body margin). numpy's
    BLAS runs on one thread meanwhile (``kinpoly.threads``: the same rounding on any machine)."""
    with one_blas_thread():
        return _evaluate_clip(policy, clip, objects, config)


def _evaluate_clip(policy, clip: MotionClip, objects: tuple[SceneObject, ...],
                   config: HumanoidConfig | None) -> ClipResult:
    if isinstance(policy, ComputedTorqueExpert):  # plan with the scene and the simulated body's margin
        margin = 0.0 if config is None else config.contact_margin
        policy = policy.planning(objects, policy.config.residual_down, margin)
    numpy_mean = isinstance(policy, GaussianMean)
    sim = HumanoidSim(objects=objects, config=config)
    ref, ref_vel = clip.qpos, clip.qvel()
    sim.reset(ref[0], ref_vel[0])
    qpos, qvel = sim.qpos, sim.qvel
    sim_qpos = [qpos]
    names = sim.layout.object_names
    obj_pos = [sim.object_positions()] if names else []
    contact = [sim.contacts().objects] if names else []
    force = []
    failed = False
    ref_pos, ref_quat = (x.numpy() for x in reference_fk(ref))
    sim_fk = (ref_pos[0], ref_quat[0])  # the simulation starts in the reference pose
    for t in range(1, clip.num_frames):
        target_fk, target_vel = (ref_pos[t], ref_quat[t]), 0.5 * (ref_vel[t - 1] + ref_vel[t])
        if numpy_mean:
            pd, residual = fast_control(policy, qpos, qvel, ref[t], target_vel, sim_fk, target_fk)
        else:
            pd, residual = control(policy, qpos, qvel, ref[t], target_vel, *map(_batch_of_one, (sim_fk, target_fk)),
                                   sim.scene_qpos)
        qpos, qvel = sim.step(pd, residual)
        force.append(np.array(residual[:3], dtype=np.float64))
        if sim.diverged or not np.all(np.isfinite(qpos)):
            failed = True  # the rest of the clip keeps the last good pose, so the metrics stay defined
            sim_qpos += [sim_qpos[-1]] * (clip.num_frames - t)
            obj_pos += obj_pos[-1:] * (clip.num_frames - t)
            contact += contact[-1:] * (clip.num_frames - t)
            break
        # MuJoCo's own kinematics of the new state (the same FK as ours, to 1e-15 m; tested)
        sim_fk = (sim.body_positions(), sim.body_quaternions())
        if np.linalg.norm(sim_fk[0] - ref_pos[t], axis=-1).mean() > FAIL_DEVIATION_M:
            failed = True
        sim_qpos.append(qpos)
        if names:
            obj_pos.append(sim.object_positions())
            contact.append(sim.contacts().objects)
    residual_force = np.array(force).reshape(-1, 3)
    simulated = MotionClip(np.array(sim_qpos), fps=clip.fps, name=f"{clip.name} (simulated)",
                           source_format="simulated")
    pj, gj = simulated.joint_positions(), clip.joint_positions()
    return ClipResult(name=clip.name, frames=clip.num_frames, success=not failed,
                      e_root=root_error(simulated.qpos, ref), mpjpe_mm=mpjpe_mm(pj, gj),
                      e_acc=accel_error_mm(pj, gj) if clip.num_frames >= 3 else float("nan"),
                      residual_force_mean=float(np.linalg.norm(residual_force, axis=1).mean()) if force else 0.0,
                      simulated=simulated, residual_force=residual_force,
                      fs_mm=foot_sliding_mm(toe_positions(simulated)) if clip.num_frames >= 2 else float("nan"),
                      ref_fs_mm=foot_sliding_mm(toe_positions(clip)) if clip.num_frames >= 2 else float("nan"),
                      object_pos={n: np.array([p[i] for p in obj_pos]) for i, n in enumerate(names)},
                      object_contact={n: np.array([c[n] for c in contact]) for n in names})


def _batch_of_one(fk: tuple[np.ndarray, np.ndarray]) -> tuple[torch.Tensor, torch.Tensor]:
    """Body positions (24, 3) and quaternions (24, 4) as the torch path's batch of one."""
    return torch.as_tensor(fk[0][None]), torch.as_tensor(fk[1][None])


def heading_variants(clip: MotionClip, k: int) -> list[MotionClip]:
    """``clip`` turned about the world z axis by ``360 j / k`` degrees, j = 0..k-1 (the first one is the
    clip itself); the others are named ``NAME@yawD``. The paper's observation has world-frame terms
    (root velocity, root position and rotation differences, the bodies' world rotations), so a
    controller trained on clips that mostly face one way can fail the same motion at another heading."""
    if k < 1:
        raise KinpolyError(f"--headings must be at least 1, got {k}")
    out = [clip]
    for j in range(1, k):
        turned = clip.rotated(2.0 * np.pi * j / k)
        turned.name = f"{clip.name}@yaw{round(360.0 * j / k):d}"
        out.append(turned)
    return out


def summarize(results: list[ClipResult]) -> dict:
    if not results:
        raise KinpolyError("no clips to evaluate")
    mean = lambda key: round(float(np.nanmean([getattr(r, key) for r in results])), 4)  # noqa: E731
    return {"clips": len(results), "success_rate": round(float(np.mean([r.success for r in results])), 4),
            "e_root": mean("e_root"), "mpjpe_mm": mean("mpjpe_mm"), "e_acc": mean("e_acc"),
            "residual_force_mean": mean("residual_force_mean"),
            "residual_vertical_mean": mean("residual_vertical_mean"), "fs_mm": mean("fs_mm"),
            "ref_fs_mm": mean("ref_fs_mm")}
