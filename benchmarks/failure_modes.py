"""Why the closed loop fails an interaction: each failed run of ``kinpoly eval``'s S_inter, by cause.

For each sequence of ``--data`` (a split built by ``kinpoly data synth``), a method of ``kinpoly eval``
(default ``kin_poly`` with the shipped files: the policy and the per-scene controllers,
``cli.main.SHIPPED_UHC_FOR``, as ``kinpoly eval`` uses them; ``--uhc`` forces one) runs ``--repeats`` times (the later runs from perturbed
starts, as ``kinpoly eval --repeats``), and every run that fails S_inter gets one cause from
``kinpoly.evaluation.failure_cause`` (``reset``/``fell``; sit: ``hovers``/``one thigh``; step: ``shin on
the box``/``no rise``/``still rising``; push: ``box still``; avoid: ``hit the obstacle``/``far from the end``). The same
causes are in ``kinpoly eval --json`` (``failures``); this script adds, for the failed runs without a
reset, the medians of the measurements behind them: how high above the truth's pelvis the simulated
sitter and its targets sat and how far from it, how far the stepper rose, how fast it still climbed at
the end and how many frames the sequence ran on after the truth stood 10 cm up, and how high its leading
ankle was (truth, targets, simulated) where the truth's passes over the box edge.

Run: ``python benchmarks/failure_modes.py --data EGO/test [--method kin_poly] [--checkpoint CKPT]
[--repeats 3] [--limit N] [--json]``.
"""

from __future__ import annotations

import argparse
import collections
import json
import sys
from pathlib import Path

import numpy as np
import torch

from kinpoly.cli.main import shipped_controllers, shipped_policies
from kinpoly.estimate import result_metrics
from kinpoly.evaluation import evaluation_files, failure_cause, method_runner
from kinpoly.scene.sequence import load_sequence

ROOT = Path(__file__).resolve().parents[1]
DEFAULTS = {"kin_poly": shipped_policies(),  # the chair scenes with their own policy, as kinpoly eval
            "dyna_no_rl": ROOT / "checkpoints" / "kin" / "kin_dyna_no_rl.pt",
            "sl_post": ROOT / "checkpoints" / "kin" / "kin_sl.pt",
            "egopose": ROOT / "checkpoints" / "baselines" / "egopose.pt"}
MEASURES = ("pelvis_above_truth_m", "targets_above_truth_m", "root_offset_m", "rise_m", "rising_m_per_s",
            "frames_after_truth_rose", "box_moved_m", "end_error_m")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", required=True, help="a folder of egocentric sequences (e.g. ego/test)")
    ap.add_argument("--method", default="kin_poly", choices=sorted(DEFAULTS), help="a simulated method of kinpoly eval")
    ap.add_argument("--checkpoint", default=None, help="its weights (default: the shipped file(s), as kinpoly eval)")
    ap.add_argument("--uhc", default=None, help="one controller for every scene (default: the shipped ones, per scene)")
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--limit", type=int, default=None, help="every k-th sequence so that at most this many remain")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    torch.set_num_threads(1)
    run = method_runner(args.method, args.checkpoint or DEFAULTS[args.method], shipped_controllers(args.uhc))
    rows = []
    for path in evaluation_files(args.data, args.limit):
        seq = load_sequence(path)
        for repeat in range(args.repeats):
            result = run(seq, repeat)
            ok = bool(result_metrics(seq, result)["s_inter"])
            row = {"sequence": seq.name, "action": seq.action, "repeat": repeat, "s_inter": ok}
            rows.append(row if ok else {**row, **failure_cause(seq, result)})
    table = collections.defaultdict(collections.Counter)
    for r in rows:
        table[r["action"]]["success" if r["s_inter"] else r["cause"]] += 1
    if args.json:
        print(json.dumps({"method": args.method, "runs": len(rows), "by_action": table, "rows": rows}))
        return 0
    print(f"{args.method}: {len(rows)} runs of {args.data} ({args.repeats} per sequence)")
    print("| action | runs | succeeded | failed, by cause |")
    print("|---|---|---|---|")
    for action, counts in sorted(table.items()):
        causes = ", ".join(f"{c} {n}" for c, n in counts.most_common() if c != "success")
        print(f"| {action} | {sum(counts.values())} | {counts['success']} | {causes or '-'} |")
    for action in sorted(table):
        failed = [r for r in rows if r["action"] == action and not r["s_inter"] and r["cause"] != "reset"]
        for key in MEASURES:
            values = [r[key] for r in failed if r.get(key) is not None]
            if values:
                print(f"{action}, failed runs without a reset: median {key} {np.median(values):.3f} ({len(values)} runs)")
        edges = [r["ankle_at_edge_m"] for r in failed if "ankle_at_edge_m" in r]
        if edges:
            heights = ", ".join(f"{k} {np.median([e[k] for e in edges]):.3f}" for k in ("truth", "targets", "sim"))
            print(f"{action}, failed runs without a reset: median leading-ankle height over the box edge (m): {heights} ({len(edges)} runs)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
