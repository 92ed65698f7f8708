"""Speed of the kinematic policy's supervised update (Alg. 1) on this machine, printed as a table and one
JSON line.

* hinge conversions: ``hinge_to_matrix`` then ``matrix_to_hinge`` of a (16, 23, 3) float32 batch, forward
  and backward (what ``T_finite`` does once per frame of the rollout), by the per-order loop the code
  used before 2026-12-18 (one ``euler_to_matrix`` / ``matrix_to_euler`` per hinge order, then a stack of
  the 23 rows) and by ``rotations.EulerRows`` (one gather for all 23 rows, what ``humanoid.hinges`` runs);
* one supervised update (``SupervisedTrainer.update``: the autoregressive rollout of ``--batch`` windows of
  ``--frames`` frames, L_SL, backward, Adam) with the shipped network (``checkpoints/kin/kin_sl.pt``: GRU
  256 + MLP (256, 128)) and with the paper's (GRU 1024 + MLP (1024, 512, 256)), in frames/s and s/update.

Medians of ``--repeats`` (hinges: of 200 calls each). One torch thread, as ``kinpoly kin train --threads 1``.
Run: ``python benchmarks/kin_train_speed.py --data ego/train [--batch 16] [--frames 90] [--repeats 8] [--json]``
(``--data``: a folder of egocentric sequences, ``kinpoly data synth``'s ``train``).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from kinpoly.geometry import rotations as rot
from kinpoly.humanoid.hinges import BODY_HINGE_ORDERS, hinge_to_matrix, matrix_to_hinge
from kinpoly.humanoid.skeleton import NUM_JOINTS
from kinpoly.kin.networks import NetworkConfig
from kinpoly.kin.supervised import SLConfig, SupervisedTrainer

SHIPPED = Path(__file__).resolve().parents[1] / "checkpoints" / "kin" / "kin_sl.pt"
_ORDER_GROUPS = [(o, [k for k, b in enumerate(BODY_HINGE_ORDERS) if b == o]) for o in sorted(set(BODY_HINGE_ORDERS))]


def _per_order(fn, x: torch.Tensor) -> torch.Tensor:
    """``fn(rows, order)`` once per hinge order on a (B, 23, ...) batch, then the 23 rows stacked back in
    place: the conversion as ``humanoid.hinges`` ran it before ``EulerRows``."""
    parts = [None] * NUM_JOINTS
    for order, idx in _ORDER_GROUPS:
        out = fn(x[:, idx], order)
        for i, k in enumerate(idx):
            parts[k] = out[:, i]
    return torch.stack(parts, dim=1)


def _per_order_to_matrix(angles: torch.Tensor) -> torch.Tensor:
    return _per_order(rot.euler_to_matrix, angles)


def _per_order_to_euler(mats: torch.Tensor) -> torch.Tensor:
    return _per_order(rot.matrix_to_euler, mats)


def _hinge_ms(to_matrix, to_euler, calls: int = 200) -> float:
    angles = (0.5 * torch.randn(16, NUM_JOINTS, 3)).requires_grad_(True)
    times = []
    for _ in range(calls):
        t = time.perf_counter()
        to_euler(to_matrix(angles)).sum().backward()
        times.append(time.perf_counter() - t)
    return 1e3 * float(np.median(times))


def _update_rate(data: Path, network: NetworkConfig | None, init: Path | None, batch: int, frames: int,
                 repeats: int) -> tuple[float, float]:
    cfg = SLConfig(batch_size=batch, window_min=frames, window_max=frames, validate_every=0)
    if network is not None:
        cfg.network = network
    if init is not None:
        cfg.init = str(init)
    with tempfile.TemporaryDirectory() as run:
        trainer = SupervisedTrainer(data, run, cfg, progress=False)
        trainer.update()  # warm-up
        seconds = []
        for _ in range(repeats):
            t = time.perf_counter()
            trainer.update()
            seconds.append(time.perf_counter() - t)
    s = float(np.median(seconds))
    return batch * frames / s, s


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=Path("ego/train"))
    ap.add_argument("--batch", type=int, default=16)
    ap.add_argument("--frames", type=int, default=90)
    ap.add_argument("--repeats", type=int, default=8)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    if not args.data.is_dir():
        print(f"error: {args.data}: no such folder of egocentric sequences (make one with `kinpoly data synth "
              f"--source ../shared/data --out ego`)", file=sys.stderr)
        return 2
    torch.set_num_threads(1)
    torch.manual_seed(0)
    out = {"hinges_ms": {"per_order": _hinge_ms(_per_order_to_matrix, _per_order_to_euler),
                         "euler_rows": _hinge_ms(hinge_to_matrix, matrix_to_hinge)}}
    out["hinges_speedup"] = out["hinges_ms"]["per_order"] / out["hinges_ms"]["euler_rows"]
    nets = {"shipped kin_sl.pt": (None, SHIPPED if SHIPPED.is_file() else None),
            "paper size": (NetworkConfig(), None)}
    out["update"] = {}
    for name, (network, init) in nets.items():
        fps, s = _update_rate(args.data, network, init, args.batch, args.frames, args.repeats)
        out["update"][name] = {"frames_per_s": fps, "s_per_update": s}
    print(f"hinge conversions, (16, 23, 3) fwd+bwd: per-order loop {out['hinges_ms']['per_order']:.2f} ms, "
          f"EulerRows {out['hinges_ms']['euler_rows']:.2f} ms ({out['hinges_speedup']:.1f}x)")
    print(f"supervised update, {args.batch} windows x {args.frames} frames, one thread:")
    print("| network | frames/s | s / update |\n|---|---|---|")
    for name, row in out["update"].items():
        print(f"| {name} | {row['frames_per_s']:.0f} | {row['s_per_update']:.2f} |")
    if args.json:
        print(json.dumps(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
