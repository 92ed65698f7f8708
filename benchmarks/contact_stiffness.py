"""How deep the simulated feet sink into the floor (PT) for a given contact stiffness, and what it costs.

MuJoCo's contacts are soft: a constraint with time constant ``solref[0]`` lets bodies overlap while the
contact force builds up. The model sets every geom's ``solref`` from ``HumanoidConfig.contact_solref``
(by default MuJoCo's own 20 ms). For each time constant of ``--timeconst`` this prints:

* ``landing_mm``: the deepest penetration after the humanoid lands on its feet from 2 cm at 1 m/s
  (``sim.landing_penetration``);
* a controller (``--checkpoint``, default the shipped ``uhc_scene.pt``; ``expert``: the model-based
  teacher) imitating each held-out clip from its first frame (``uhc.evaluate.evaluate_clip``): its
  success rate, MPJPE (mm), residual force (N), FS (mm) and PT (mm, the mean over frames of the deepest
  humanoid-floor penetration, as ``kinpoly eval`` measures it);
* ``physics_fps``: simulated frames per second of those imitations (one core, controller included).

A learned controller is trained under one stiffness; under another it is off its training dynamics, so
compare a controller's rows only with its own time constant's - or use the teacher, which plans each
step anew.

Run: ``python benchmarks/contact_stiffness.py [CLIP ...] [--timeconst 0.02 0.01 0.005] [--dampratio R]
[--solimp DMIN DMAX WIDTH] [--contact-margin M] [--checkpoint CKPT|expert] [--limit N] [--json]`` (``--dampratio``:
solref's damping ratio, default 1; ``--solimp``: every contact's impedance, default MuJoCo's own;
``--contact-margin``: the humanoid's contacts start M metres outside its geoms, default 0; default clips:
the first ``--limit`` (8) held-out Bandai walks, ``happy`` and ``youthful``, under
``../shared/data/bandai``).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch

from kinpoly.humanoid.mjcf import HumanoidConfig
from kinpoly.metrics.plausibility import replay_plausibility
from kinpoly.motion.io import load_motion
from kinpoly.sim import landing_penetration
from kinpoly.uhc.evaluate import evaluate_clip, load_controller
from kinpoly.uhc.fast import controller_mean

ROOT = Path(__file__).resolve().parents[1]
BANDAI = ROOT.parent / "shared" / "data" / "bandai"
SHIPPED = ROOT / "checkpoints" / "uhc" / "uhc_scene.pt"


def imitation(controller, clips, config: HumanoidConfig) -> dict:
    """The controller imitating ``clips`` under ``config``: means over clips."""
    rows, frames, seconds = [], 0, 0.0
    for clip in clips:
        t = time.perf_counter()
        r = evaluate_clip(controller, clip, config=config)
        seconds += time.perf_counter() - t
        frames += clip.num_frames
        pt = replay_plausibility(r.simulated)["pt_mm"]
        rows.append((r.success, r.mpjpe_mm, r.residual_force_mean, r.fs_mm, pt))
    success, mpjpe, force, fs, pt = np.mean(np.array(rows, dtype=float), axis=0)
    return {"success_rate": round(success, 3), "mpjpe_mm": round(mpjpe, 1), "residual_force_n": round(force, 1),
            "fs_mm": round(fs, 1), "pt_mm": round(pt, 2), "physics_fps": round(frames / seconds, 1)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("clips", nargs="*")
    ap.add_argument("--timeconst", type=float, nargs="+", default=[0.02, 0.01, 0.005])
    ap.add_argument("--dampratio", type=float, default=1.0, help="solref's damping ratio (default 1: critical)")
    ap.add_argument("--solimp", type=float, nargs="+", default=None,
                    help="every contact's MuJoCo solimp (dmin dmax width ...); default MuJoCo's own")
    ap.add_argument("--contact-margin", type=float, default=0.0,
                    help="the humanoid's contacts start this far (m) outside its geoms (HumanoidConfig."
                         "contact_margin, `kinpoly estimate --contact-margin`); default 0")
    ap.add_argument("--checkpoint", default=str(SHIPPED), help="controller checkpoint or 'expert'")
    ap.add_argument("--limit", type=int, default=8, help="at most this many of the default clips")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    torch.set_num_threads(1)
    paths = args.clips or sorted(p for style in ("happy", "youthful") for p in BANDAI.glob(f"dataset-*/*_walk_{style}_*.bvh"))
    if not args.clips:
        paths = paths[:args.limit]
    if not paths:
        raise SystemExit(f"no clips: give some, or put the shared data at {BANDAI}")
    for p in paths:
        if not Path(p).is_file():
            raise SystemExit(f"{p}: no such clip")
    clips = [load_motion(p) for p in paths]
    controller = load_controller(args.checkpoint)
    if args.checkpoint != "expert":
        controller = controller_mean(controller)  # the numpy mirror: the same mean, faster
    rows = []
    for tc in args.timeconst:
        config = HumanoidConfig(contact_solref=(tc, args.dampratio),
                                contact_solimp=None if args.solimp is None else tuple(args.solimp),
                                contact_margin=args.contact_margin)
        rows.append({"timeconst_s": tc, "dampratio": args.dampratio, "solimp": args.solimp,
                     "contact_margin": args.contact_margin,
                     "landing_mm": round(1000.0 * landing_penetration(config), 2),
                     **imitation(controller, clips, config)})
    if args.json:
        print(json.dumps({"controller": args.checkpoint, "clips": [Path(p).name for p in paths], "rows": rows}))
        return
    print(f"{args.checkpoint} imitating {len(clips)} clips ({Path(paths[0]).name} ...)")
    for r in rows:
        print("  " + ", ".join(f"{k} {v}" for k, v in r.items()))


if __name__ == "__main__":
    main()
