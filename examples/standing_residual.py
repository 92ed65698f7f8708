"""The simulator API in one page: a humanoid standing (slightly leaning) for 3 s with PD on its joints,
with and without a residual root force, next to a chair and a push box; writes a side-by-side MP4 and
PNG plots (root paths, contacts and penetration).

Run: ``python examples/standing_residual.py [--out out/standing]``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from kinpoly.geometry import rotations as rot
from kinpoly.humanoid.fk import rest_qpos
from kinpoly.humanoid.skeleton import MUJOCO_NAMES
from kinpoly.motion.clip import MotionClip
from kinpoly.scene.objects import chair, push_box
from kinpoly.sim import HumanoidSim
from kinpoly.sim.simulator import root_pd_residual
from kinpoly.viz.plots import plot_contacts, plot_root_trajectories
from kinpoly.viz.render import render_mp4

SECONDS = 3.0


def leaning_pose(degrees: float = 3.0) -> np.ndarray:
    """The rest pose tipped forward (about y), its lowest foot point put on the floor, so gravity has
    something to do."""
    q = rest_qpos()
    q[3:7] = rot.axis_angle_to_quat(np.array([0.0, np.deg2rad(degrees), 0.0]))
    return MotionClip(q[None]).ground_aligned(window_s=0.0).qpos[0]


def run(objects, residual: bool):
    sim = HumanoidSim(objects=objects)
    start = leaning_pose()
    sim.reset(start)
    q0 = sim.qpos
    poses, contacts, depth = [q0], [sim.contacts().floor], [sim.penetration()]
    for _ in range(int(SECONDS * 30)):
        res = root_pd_residual(sim.qpos, sim.qvel, q0[:3], q0[3:7]) if residual else None
        sim.step(q0[7:], res)
        poses.append(sim.qpos)
        contacts.append(sim.contacts().floor)
        depth.append(sim.penetration())
    return MotionClip(np.array(poses)), np.array(contacts), np.array(depth), sim.fell()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("out/standing"))
    args = ap.parse_args()
    objects = (chair((0.9, 0.9, 0.0)), push_box((0.9, -0.8, 0.0)))
    with_res, c1, d1, fell1 = run(objects, residual=True)
    without, c2, d2, fell2 = run(objects, residual=False)
    print(f"with residual force: fell={fell1}, pelvis {with_res.qpos[0, 2]:.3f} -> {with_res.qpos[-1, 2]:.3f} m")
    print(f"without:             fell={fell2}, pelvis {without.qpos[0, 2]:.3f} -> {without.qpos[-1, 2]:.3f} m")
    args.out.mkdir(parents=True, exist_ok=True)
    render_mp4([with_res, without], args.out / "standing_with_vs_without_residual.mp4", objects=objects)
    plot_root_trajectories({"with residual": with_res.qpos[:, :3], "without": without.qpos[:, :3]},
                           args.out / "root_paths.png", objects={"chair": np.array([0.9, 0.9]),
                                                                 "push box": np.array([0.9, -0.8])})
    feet = {f"{n} / floor (no residual)": c2[:, MUJOCO_NAMES.index(n)]
            for n in ("L_Ankle", "R_Ankle", "L_Toe", "Head", "Pelvis")}
    plot_contacts(feet, args.out / "contacts.png", penetration_mm=d2 * 1000)
    print(f"wrote {args.out}/")


if __name__ == "__main__":
    main()
