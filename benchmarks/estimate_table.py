"""The paper's Table 1 layout for our estimator on a folder of egocentric test sequences.

Each sequence's input camera (``head_pose_input``) and detected object go through ``kinpoly.estimate``
(one row per method below); the rows are the paper's metrics against the ground truth
(``estimate.result_metrics``: S_inter - a sequence needing a fail-safe reset counts as failed -, E_root,
E_mpjpe, E_acc, FS, PT, E_cam) averaged over sequences (``metrics.summary``), with S_inter per action.

Methods: ``regulated`` (pi_step reads the simulated pose: the paper's test-time loop with an
SL-trained policy, i.e. its ablation "dynamics-regulated without RL"), ``post`` (pi_step reads its own
poses, the controller follows: "SL + controller as post-processing"), and ``kinematic`` (the kinematic
policy alone, no simulation; S_inter and PT are then judged on a kinematic replay - the paper's "kin_sl"
row - so its S_inter is not comparable for sit/push/step).

Run: ``python benchmarks/estimate_table.py --data ego/test [--kin CKPT] [--uhc CKPT|expert]
[--methods regulated,post,kinematic] [--limit N] [--json]``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from kinpoly.estimate import EstimateConfig, EstimateResult, estimate, estimate_sequence_inputs, result_metrics
from kinpoly.kin.supervised import estimate_sequence, load_policies
from kinpoly.metrics import summary
from kinpoly.scene.sequence import load_sequence, sequence_files
from kinpoly.uhc.evaluate import load_controller

ROOT = Path(__file__).resolve().parents[1]


def _kinematic(init, step, seq) -> EstimateResult:
    """The kinematic policy alone as an ``EstimateResult`` (no object motion, no contacts simulated)."""
    import time

    start = time.perf_counter()
    qpos = estimate_sequence(init, step, seq)
    seconds = time.perf_counter() - start
    obj_pose = obj_contact = None
    if seq.object_class:
        obj_pose = np.repeat(seq.object_pose_input[:1], seq.num_frames, axis=0)
        obj_contact = np.zeros((seq.num_frames, 24), dtype=bool)
    return EstimateResult(qpos, qpos, seq.object_class or None, seq.object_size if seq.object_class else None,
                          obj_pose, obj_contact, [], seconds)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", required=True, help="folder of test sequences")
    parser.add_argument("--kin", default=str(ROOT / "checkpoints" / "kin" / "kin_sl.pt"))
    parser.add_argument("--uhc", default=str(ROOT / "checkpoints" / "uhc" / "uhc_mcp.pt"))
    parser.add_argument("--methods", default="regulated,post,kinematic")
    parser.add_argument("--limit", type=int, default=None, help="every k-th sequence so that at most N run")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    torch.set_num_threads(1)
    files = sequence_files(args.data)
    if args.limit and len(files) > args.limit:
        files = files[::int(np.ceil(len(files) / args.limit))]
    init, step, _ = load_policies(args.kin)
    controller = load_controller(args.uhc)
    table = {}
    for method in args.methods.split(","):
        rows = []
        for f in files:
            seq = load_sequence(f)
            if method == "kinematic":
                result = _kinematic(init, step, seq)
            else:
                cfg = EstimateConfig(regulated=method == "regulated")
                result = estimate(init, step, controller, **estimate_sequence_inputs(seq), config=cfg)
            rows.append(result_metrics(seq, result))
        s = summary(rows)
        s["resets_per_sequence"] = float(np.mean([r["resets"] for r in rows]))
        s["fps_median"] = float(np.median([r["fps"] for r in rows]))
        table[method] = s
    if args.json:
        print(json.dumps({"sequences": len(files), "kin": args.kin, "uhc": args.uhc, "methods": table}))
        return
    keys = ["s_inter", "e_root", "mpjpe_mm", "e_acc", "fs_mm", "pt_mm", "e_cam", "resets_per_sequence", "fps_median"]
    print(f"{len(files)} sequences; kin {args.kin}; controller {args.uhc}")
    print("| method | " + " | ".join(keys) + " | S_inter per action |")
    for name, s in table.items():
        cells = [("-" if s.get(k) is None else f"{s[k]:.3g}") for k in keys]
        per = ", ".join(f"{a} {v['s_inter']:.2f}" for a, v in s["per_action"].items() if v["s_inter"] is not None)
        print(f"| {name} | " + " | ".join(cells) + f" | {per} |")


if __name__ == "__main__":
    main()
