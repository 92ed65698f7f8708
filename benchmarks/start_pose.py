"""Where ``pi_init`` puts the first pose, and what ``scene.camera.place_start`` makes of it.

For each sequence of ``--data`` (a split built by ``kinpoly data synth``), ``pi_init`` of each checkpoint
reads the first ``K`` input frames as test time does. Per action, the medians over sequences of:

* the distance from the pose's head camera to the first input camera (m), and its vertical part;
* the pose's lowest geom minus the truth's at frame 0 (m; the truth stands on the floor, so > 0 means
  feet in the air, < 0 feet in the floor), as ``pi_init`` gives it and after each placement;
* the root position error against the truth (m), likewise.

Run: ``python benchmarks/start_pose.py --data EGO/train [--checkpoint CKPT ...] [--json]`` (default: the
shipped ``kin_dyna.pt`` and ``kin_sl.pt``).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import torch

from kinpoly.estimate import estimate_sequence_inputs
from kinpoly.humanoid.fk import lowest_point
from kinpoly.kin.context import DT, object_static
from kinpoly.kin.supervised import load_policies
from kinpoly.scene.camera import START_PLACEMENTS, head_camera_pose, place_start
from kinpoly.scene.sequence import load_sequence, sequence_files

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = [ROOT / "checkpoints" / "kin" / "kin_dyna.pt", ROOT / "checkpoints" / "kin" / "kin_sl.pt"]
_NO_OBJECT = np.array([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0])


@torch.no_grad()
def first_pose(init, inputs: dict) -> np.ndarray:
    """pi_init's first pose (76,) of one sequence's inputs, as the estimator computes it."""
    k, has = init.frames, bool(inputs["object_class"])
    objects = inputs["object_pose"] if has else np.tile(_NO_OBJECT, (len(inputs["camera"]), 1))
    static = object_static(inputs["object_class"], inputs["object_size"] if has else None)
    as_t = lambda a: torch.as_tensor(np.asarray(a)[None], dtype=torch.float32)  # noqa: E731
    return init.qpos(as_t(inputs["camera"][:k]), as_t(objects[:k]), as_t(static), DT)[0].double().numpy()


def measure(checkpoint: Path, files: list[Path]) -> dict:
    init, _, _ = load_policies(checkpoint)
    rows: dict[str, list[list[float]]] = {}
    for path in files:
        seq = load_sequence(path)
        inputs = estimate_sequence_inputs(seq)
        q0, cam = first_pose(init, inputs), inputs["camera"][0]
        gap = cam[:3] - head_camera_pose(q0[None])[0, :3]
        truth_low = float(lowest_point(seq.qpos[0]))
        row = [float(np.linalg.norm(gap)), float(gap[2])]
        for placement in START_PLACEMENTS:
            q = place_start(q0, cam, placement)
            row += [float(lowest_point(q)) - truth_low, float(np.linalg.norm(q[:3] - seq.qpos[0, :3]))]
        rows.setdefault(seq.action, []).append(row)
    keys = ["camera_gap_m", "camera_gap_z_m"] + [f"{name}_{p}" for p in START_PLACEMENTS
                                                 for name in ("lowest_error_m", "root_error_m")]
    return {action: {"sequences": len(r), **dict(zip(keys, np.round(np.median(r, axis=0), 3).tolist()))}
            for action, r in sorted(rows.items())}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", required=True, help="a folder of egocentric sequences (e.g. ego/train)")
    ap.add_argument("--checkpoint", action="append", type=Path, help="kinematic-policy checkpoints (repeatable)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    files = sequence_files(args.data)
    out = {str(c): measure(c, files) for c in (args.checkpoint or SHIPPED)}
    if args.json:
        print(json.dumps(out))
        return 0
    for checkpoint, per_action in out.items():
        print(f"\n{checkpoint} (medians over sequences, m)")
        print("| action | n | head camera to input camera (vertical) | lowest point - truth's: "
              + " / ".join(START_PLACEMENTS) + " | root position error: " + " / ".join(START_PLACEMENTS) + " |")
        print("|---|---|---|---|---|")
        for action, r in per_action.items():
            low = " / ".join(f"{r['lowest_error_m_' + p]:+.3f}" for p in START_PLACEMENTS)
            root = " / ".join(f"{r['root_error_m_' + p]:.3f}" for p in START_PLACEMENTS)
            print(f"| {action} | {r['sequences']} | {r['camera_gap_m']:.3f} ({r['camera_gap_z_m']:+.3f}) | {low} | {root} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
