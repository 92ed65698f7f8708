"""Compare controllers on a validation set from the *training* split, so that model selection never sees
the held-out styles.

The set is the one sessions since 2026-12-17 have chosen controllers on: every ``--every``-th training
locomotion clip (Bandai clips whose action is a walk, run or dash, in path order, styles other than
``--test``; 82 clips by default), each at ``--headings`` headings (``uhc.evaluate.heading_variants``),
run from its first frame as ``kinpoly uhc eval`` runs it (by default with its numpy mirror of the policy).
It prints, per checkpoint, the success over all runs and per heading, and MPJPE, E_acc and the mean
residual force over all runs and at the clips' own heading (0°).

Run: ``python benchmarks/uhc_validation.py CKPT [CKPT ...] [--data ../shared/data/bandai] [--every 3]
[--headings 4] [--torch] [--jobs 2] [--json]`` (about 7 min per checkpoint on one core of the 2-core
machine; ``--jobs`` checkpoints at a time).
"""

from __future__ import annotations

import argparse
import json
import re
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LOCOMOTION = re.compile(r"_(walk|run|dash)")


def validation_files(data: str | Path, test_styles: list[str], every: int) -> list[Path]:
    """Every ``every``-th training locomotion clip of the Bandai folder ``data``, in path order."""
    from kinpoly.motion.library import MotionLibrary

    train, _ = MotionLibrary(data).index().split("style", test_styles)
    paths = sorted(Path(e.path) for e in train if LOCOMOTION.search(Path(e.path).stem))
    return paths[::every]


def evaluate(checkpoint: str, files: list[Path], headings: int, fast: bool) -> dict:
    import torch

    from kinpoly.motion.io import load_motion
    from kinpoly.uhc.evaluate import evaluate_clip, heading_variants, load_controller, summarize

    torch.set_num_threads(1)
    policy = load_controller(checkpoint)
    if fast:
        from kinpoly.uhc.fast import controller_mean
        policy = controller_mean(policy)
    runs = [heading_variants(load_motion(f), headings) for f in files]
    results = [[evaluate_clip(policy, clip) for clip in variants] for variants in runs]
    per_heading = [summarize([r[j] for r in results]) for j in range(headings)]
    return {"checkpoint": checkpoint, "all": summarize([x for r in results for x in r]),
            "per_heading_success": [h["success_rate"] for h in per_heading], "heading_0": per_heading[0]}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("checkpoints", nargs="+", help="controller files (.pt, run folders, or 'expert')")
    p.add_argument("--data", default=str(ROOT.parent / "shared" / "data" / "bandai"))
    p.add_argument("--test", default="happy,youthful", help="held-out styles (never evaluated here)")
    p.add_argument("--every", type=int, default=3)
    p.add_argument("--headings", type=int, default=4)
    p.add_argument("--torch", action="store_true", help="the torch modules instead of the numpy mirror")
    p.add_argument("--jobs", type=int, default=1, help="checkpoints evaluated at a time (one core each)")
    p.add_argument("--json", action="store_true")
    args = p.parse_args()
    if not Path(args.data).is_dir():
        raise SystemExit(f"{args.data}: not a folder (the shared Bandai data; see the README's Data section)")
    files = validation_files(args.data, args.test.split(","), args.every)
    if not files:
        raise SystemExit(f"{args.data}: no training locomotion clips (walk, run, dash) found")
    jobs = [(c, files, args.headings, not args.torch) for c in args.checkpoints]
    with ProcessPoolExecutor(max(1, args.jobs)) as pool:
        rows = list(pool.map(evaluate, *zip(*jobs)))
    if args.json:
        print(json.dumps({"clips": len(files), "headings": args.headings, "results": rows}))
        return
    print(f"{len(files)} training locomotion clips x {args.headings} headings; success per heading "
          f"{', '.join(f'{round(360 * j / args.headings)}°' for j in range(args.headings))}")
    print(f"{'checkpoint':40s} {'success':>8s}  per heading                {'mpjpe':>6s} {'e_acc':>6s}"
          f"  | at 0°: {'success':>7s} {'mpjpe':>6s} {'e_acc':>6s} {'force N':>7s}")
    for r in rows:
        a, h = r["all"], r["heading_0"]
        per = " ".join(f"{100 * s:5.1f}" for s in r["per_heading_success"])
        print(f"{Path(r['checkpoint']).name[-40:]:40s} {100 * a['success_rate']:7.1f}%  {per:26s} "
              f"{a['mpjpe_mm']:6.1f} {a['e_acc']:6.2f}  |        {100 * h['success_rate']:6.1f}% "
              f"{h['mpjpe_mm']:6.1f} {h['e_acc']:6.2f} {h['residual_force_mean']:7.0f}")


if __name__ == "__main__":
    main()
