"""How much "hand of god" the synthesized push sequences need: the residual root force per controller.

A push sequence (synthetic: a real walk edited into a stooped push, ``kinpoly.synth.push``) is imitated
from its first frame by each controller (``uhc.evaluate.evaluate_clip``, as ``kinpoly data validate``
runs it), once in its scene with the push box and once with the box taken out. Per run it prints
whether the humanoid tracked the motion to the end, the first frame where it deviated by more than the
0.5 m failure threshold, the mean residual root force, and the median of its vertical and forward
(along the walker's direction of travel) components after ``--after`` frames (the stooped walk), and how
far the simulated box got from where the sequence's ground truth has it (mean and largest, m). A
motion the humanoid can perform with its joints needs little residual force; a large steady one means
the reference itself is not dynamically feasible for this body. ``--source`` also imitates each push's
real source walk (mirrored and slowed down as the push was, the same frames, no box): the residual force
the walk needed before it was edited into a push.

Run: ``python benchmarks/push_feasibility.py --data ego/train [--sequences 6]
[--controllers checkpoints/uhc/uhc_scene.pt,expert] [--after 90] [--source] [--teacher-min-support-mass KG]
[--json]``; ``--teacher-min-support-mass 0`` gives the teacher's planning before 2026-12-22 (every object a
support: it leaned on the push box and flung it).
"""

from __future__ import annotations

import argparse
import json
from dataclasses import replace
from pathlib import Path

import numpy as np

from kinpoly.motion.io import load_motion
from kinpoly.scene.sequence import EgoSequence, load_sequence
from kinpoly.synth.mirror import mirror_clip
from kinpoly.uhc.evaluate import EXPERT, FAIL_DEVIATION_M, evaluate_clip, load_controller
from kinpoly.uhc.expert import ComputedTorqueExpert, ExpertConfig

ROOT = Path(__file__).resolve().parents[1]


def source_walk(seq: EgoSequence) -> EgoSequence:
    """The push's real source walk as the push synthesizer used it (``meta``: mirrored, time-stretched,
    the same frames), in place of the push's poses (the box is left out by the caller)."""
    clip = load_motion(seq.meta["source"])
    if seq.meta.get("mirrored"):
        clip = mirror_clip(clip)
    stretch = float(seq.meta.get("time_stretch", 1.0))
    if stretch != 1.0:
        clip = replace(clip, fps=clip.fps / stretch).resampled(clip.fps)
    if clip.num_frames < seq.num_frames:
        raise SystemExit(f"{seq.name}: its source {seq.meta['source']} is shorter than the push")
    return replace(seq, qpos=clip.qpos[:seq.num_frames])


def run(controller, seq, with_box: bool, after: int) -> dict:
    obj, clip = seq.scene_object(), seq.clip()
    result = evaluate_clip(controller, clip, objects=(obj,) if with_box else ())
    deviation = np.linalg.norm(result.simulated.joint_positions() - clip.joint_positions(), axis=-1).mean(-1)
    over = np.flatnonzero(deviation > FAIL_DEVIATION_M)
    travel = np.gradient(seq.qpos[:, :2], axis=0)[1:]
    travel /= np.linalg.norm(travel, axis=1, keepdims=True) + 1e-9
    force = result.residual_force
    late = slice(min(after, len(force) - 1), None)
    box_error = np.zeros(1)
    if with_box:
        box_error = np.linalg.norm(result.object_pos[obj.name] - seq.object_pose[:, :3], axis=-1)
    return {"box": with_box, "tracked": result.success, "first_fail_frame": int(over[0]) if over.size else None,
            "residual_force_mean": round(result.residual_force_mean, 1),
            "late_vertical_median": round(float(np.median(force[late, 2])), 1),
            "late_forward_median": round(float(np.median(np.sum(force[late, :2] * travel[late], axis=1))), 1),
            "mpjpe_mm": round(result.mpjpe_mm, 1),
            "box_error_mean_m": round(float(box_error.mean()), 3), "box_error_max_m": round(float(box_error.max()), 3)}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--data", required=True, help="an egocentric folder with a push/ subfolder (e.g. ego/train)")
    p.add_argument("--sequences", type=int, default=6, help="the first N push sequences (sorted by name)")
    p.add_argument("--controllers", default=str(ROOT / "checkpoints" / "uhc" / "uhc_scene.pt") + ",expert")
    p.add_argument("--after", type=int, default=90, help="frames before the late-force medians start")
    p.add_argument("--source", action="store_true", help="also imitate each push's source walk (no box)")
    p.add_argument("--teacher-min-support-mass", type=float, default=ExpertConfig.min_support_mass,
                   help="kg: the teacher's ExpertConfig.min_support_mass (0: every object a support)")
    p.add_argument("--json", action="store_true")
    args = p.parse_args()
    files = sorted((Path(args.data) / "push").glob("*.npz"))[:args.sequences]
    if not files:
        raise SystemExit(f"{args.data}: no push/*.npz sequences (make them with `kinpoly data synth`)")
    rows = []
    for name in args.controllers.split(","):
        controller = (ComputedTorqueExpert(ExpertConfig(min_support_mass=args.teacher_min_support_mass))
                      if name == EXPERT else load_controller(name))
        for f in files:
            seq = load_sequence(f)
            runs = [("push", seq, True), ("push", seq, False)] + ([("source", source_walk(seq), False)] if args.source else [])
            for motion, s, with_box in runs:
                row = {"controller": Path(name).name, "sequence": f.stem, "motion": motion, **run(controller, s, with_box, args.after)}
                rows.append(row)
                if not args.json:
                    print(f"{row['controller']:14s} {row['sequence'][:40]:40s} {motion:6s} box={'yes' if with_box else 'no ':3s} "
                          f"tracked={row['tracked']!s:5s} fail@{row['first_fail_frame']} "
                          f"F={row['residual_force_mean']:6.1f} N  late vertical {row['late_vertical_median']:7.1f} "
                          f"forward {row['late_forward_median']:7.1f} N  {row['mpjpe_mm']:.0f} mm  "
                          f"box off by {row['box_error_mean_m']:.2f} (max {row['box_error_max_m']:.2f}) m")
    if args.json:
        print(json.dumps({"synthetic": True, "rows": rows}))


if __name__ == "__main__":
    main()
