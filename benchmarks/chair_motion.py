"""How far the closed loop pushes the chair, and how often it sits, for chair masses: the check behind
``scene.objects.CHAIR_MASS`` (docs/RESULTS.md, *A chair that stays put*).

For each mass of ``--masses`` (``scene.objects.CHAIR_MASS`` set to it for the run; with ``--contact-time
S`` also ``CHAIR_CONTACT_TIME``: the chair's contacts softer, a seat that gives; with ``--legs T,W``
``CHAIR_LEGS``: the seat a slab on legs, room for the feet) and each sit-down
sequence of ``--data`` (other actions are skipped), the shipped loop (``kinpoly eval``'s ``kin_poly``, or
``--checkpoint``) runs ``--repeats`` times (the later runs from perturbed starts, as ``kinpoly eval
--repeats``). Per run: S_inter and, when it failed, its cause (``evaluation.failure_cause``); from the
first frame a humanoid body touches the chair, the chair's largest horizontal move (m) and largest turn
(degrees, the whole rotation) in the simulation, and the bodies touching it in its first 30 frames. The
captured furniture never moves, so every centimetre here is the simulation's.

Run: ``python benchmarks/chair_motion.py --data EGO12/val/sit [--masses 10,40] [--contact-time S]
[--legs T,W] [--repeats 1] [--checkpoint CKPT] [--limit N] [--json]``.
"""

from __future__ import annotations

import argparse
import collections
import json
import sys

import numpy as np
import torch

from kinpoly.cli.main import shipped_controllers, shipped_policies
from kinpoly.estimate import result_metrics
from kinpoly.evaluation import evaluation_files, failure_cause, method_runner
from kinpoly.geometry.rotations import quat_angle_between
from kinpoly.humanoid.skeleton import MUJOCO_NAMES
from kinpoly.scene import objects
from kinpoly.scene.sequence import load_sequence

FIRST_TOUCH_FRAMES = 30


def chair_motion(result) -> dict:
    """The simulated chair's largest move (m) and turn (deg) after the first touch, and the bodies that
    touched it in the first ``FIRST_TOUCH_FRAMES`` frames from then (none touched: zeros, [])."""
    touch = np.asarray(result.object_contact)
    touched = np.flatnonzero(touch.any(axis=1))
    if not len(touched):
        return {"first_touch": None, "moved_m": 0.0, "turned_deg": 0.0, "first_bodies": []}
    t0, pose = int(touched[0]), np.asarray(result.object_pose)[touched[0]:]
    moved = np.linalg.norm(pose[:, :2] - pose[0, :2], axis=1).max()
    turned = np.degrees(quat_angle_between(np.repeat(pose[:1, 3:], len(pose), axis=0), pose[:, 3:]).max())
    bodies = np.flatnonzero(touch[t0:t0 + FIRST_TOUCH_FRAMES].any(axis=0))
    return {"first_touch": t0, "moved_m": round(float(moved), 4), "turned_deg": round(float(turned), 2),
            "first_bodies": [MUJOCO_NAMES[b] for b in bodies]}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", required=True, help="a folder of egocentric sequences (its sit-downs are used)")
    ap.add_argument("--masses", default="10,40", help="chair masses (kg), comma-separated (default 10,40)")
    ap.add_argument("--contact-time", type=float, default=None, metavar="S",
                    help="the chair's contact time constant (s; default: the model's, 0.02)")
    ap.add_argument("--legs", default=None, metavar="T,W",
                    help="the seat as a slab T m thick on four legs W m half-wide (scene.objects.CHAIR_LEGS; "
                         "default: the solid box)")
    ap.add_argument("--checkpoint", default=None, help="the kinematic policy (default: the shipped ones, per scene)")
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--limit", type=int, default=None, help="every k-th sequence so that at most this many remain")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    torch.set_num_threads(1)
    masses = [float(m) for m in args.masses.split(",")]
    run = method_runner("kin_poly", args.checkpoint or shipped_policies(), shipped_controllers(None))
    seqs = [s for s in (load_sequence(p) for p in evaluation_files(args.data, args.limit)) if s.action == "sit"]
    if not seqs:
        print(f"error: {args.data}: no sit-down sequences", file=sys.stderr)
        return 2
    legs = None if args.legs is None else tuple(float(v) for v in args.legs.split(","))
    default, default_time, default_legs, rows = objects.CHAIR_MASS, objects.CHAIR_CONTACT_TIME, objects.CHAIR_LEGS, []
    objects.CHAIR_CONTACT_TIME, objects.CHAIR_LEGS = args.contact_time, legs
    try:
        for mass in masses:
            objects.CHAIR_MASS = mass
            for seq in seqs:
                for repeat in range(args.repeats):
                    result = run(seq, repeat)
                    ok = bool(result_metrics(seq, result)["s_inter"])
                    rows.append({"mass_kg": mass, "sequence": seq.name, "repeat": repeat, "s_inter": ok,
                                 "cause": None if ok else failure_cause(seq, result)["cause"], **chair_motion(result)})
    finally:
        objects.CHAIR_MASS, objects.CHAIR_CONTACT_TIME, objects.CHAIR_LEGS = default, default_time, default_legs
    summary = {}
    for mass in masses:
        mine = [r for r in rows if r["mass_kg"] == mass]
        moved, turned = np.array([r["moved_m"] for r in mine]), np.array([r["turned_deg"] for r in mine])
        summary[mass] = {"runs": len(mine), "s_inter": float(np.mean([r["s_inter"] for r in mine])),
                         "failures": dict(collections.Counter(r["cause"] for r in mine if not r["s_inter"])),
                         "moved_m": {"median": float(np.median(moved)), "p90": float(np.percentile(moved, 90)),
                                     "max": float(moved.max())},
                         "turned_deg": {"median": float(np.median(turned)), "max": float(turned.max())}}
    if args.json:
        print(json.dumps({"data": args.data, "repeats": args.repeats, "contact_time": args.contact_time,
                          "legs": legs,
                          "summary": summary, "rows": rows}))
        return 0
    print(f"{len(seqs)} sit-down sequences of {args.data}, {args.repeats} run(s) each, chair contact time "
          f"{args.contact_time or 'the default'}, seat {'on legs ' + args.legs if legs else 'a solid box'}")
    print("| chair kg | runs | S_inter | failed, by cause | moved after the first touch: median / p90 / max cm "
          "| turned: median / max deg |")
    print("|---|---|---|---|---|---|")
    for mass, s in summary.items():
        causes = ", ".join(f"{c} {n}" for c, n in sorted(s["failures"].items())) or "-"
        m, t = s["moved_m"], s["turned_deg"]
        print(f"| {mass:g} | {s['runs']} | {100 * s['s_inter']:.1f}% | {causes} | {100 * m['median']:.1f} / "
              f"{100 * m['p90']:.1f} / {100 * m['max']:.1f} | {t['median']:.1f} / {t['max']:.1f} |")
    first = collections.Counter(b for r in rows if r["mass_kg"] == masses[0] for b in r["first_bodies"])
    print(f"bodies touching the chair first ({masses[0]:g} kg, runs with that body): "
          + ", ".join(f"{b} {n}" for b, n in first.most_common(8)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
