"""The closed-loop check both kinematic-policy trainers pick ``best.pt`` by.

It runs the test-time loop (``kinpoly.estimate``: pi_init, then pi_step -> controller -> physics with
mean actions and the fail-safe; for an SL policy the ``sl_post`` loop, pi_step reading its own poses)
on a fixed set of *training* sequences, spread over the actions, and
scores it by S_inter first and MPJPE second. Dynamics-regulated runs check by default. An SL run's
loss says nothing about how well the controller can follow its estimate, so SL runs can check too
(``SLConfig.validate_every``, off by default): two checkpoints of one SL run differed by 14 points in
that loop on the test split, but on 48 training sequences they scored the same (docs/RESULTS.md, "The
closed-loop check of SL runs"), so whether this check picks the more trackable one is not shown yet.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from kinpoly.scene.sequence import EgoSequence

__all__ = ["check_sequences", "closed_loop_check", "improved_best"]


def check_sequences(seqs: Sequence[EgoSequence], n: int) -> list[EgoSequence]:
    """``n`` sequences spread over actions: round-robin over the actions, each in name order."""
    by_action: dict[str, list[EgoSequence]] = {}
    for s in sorted(seqs, key=lambda s: s.name):
        by_action.setdefault(s.action, []).append(s)
    out, i = [], 0
    while len(out) < min(n, len(seqs)):
        for group in by_action.values():
            if i < len(group) and len(out) < n:
                out.append(group[i])
        i += 1
    return out


def closed_loop_check(init_policy, step_policy, controller, sequences: Sequence[EgoSequence],
                      failsafe_m: float, fall_height: float, regulated: bool = True, **loop) -> dict:
    """The test-time loop on ``sequences`` (``controller``: one, or a dict of object class -> controller,
    ``uhc.evaluate.controller_for``): ``val_resets`` (fail-safe resets per sequence),
    ``val_mpjpe_mm`` and ``val_s_inter`` (the fraction that succeeds), means over the sequences.
    ``regulated``: pi_step reads the simulated pose (a dynamics-regulated policy, ``kin_poly``); False:
    its own kinematic pose, the controller following (an SL policy, ``sl_post``). ``loop``: more
    ``EstimateConfig`` fields (e.g. ``retries``, ``retry_window``, ``sim_heading``; the trainers check with
    the defaults). The policies are put in eval mode for it and left in the mode they were in."""
    from kinpoly.estimate import EstimateConfig, estimate, estimate_sequence_inputs, result_metrics
    from kinpoly.uhc.evaluate import controller_for

    modes = init_policy.training, step_policy.training
    init_policy.eval()
    step_policy.eval()
    cfg = EstimateConfig(failsafe_m=failsafe_m, fall_height=fall_height, regulated=regulated, **loop)
    try:
        rows = [result_metrics(seq, estimate(init_policy, step_policy, controller_for(controller, seq.object_class),
                                             **estimate_sequence_inputs(seq), config=cfg)) for seq in sequences]
    finally:
        init_policy.train(modes[0])
        step_policy.train(modes[1])
    return {"val_resets": float(np.mean([r["resets"] for r in rows])),
            "val_mpjpe_mm": float(np.mean([r["mpjpe_mm"] for r in rows])),
            "val_s_inter": float(np.mean([bool(r["s_inter"]) for r in rows]))}


def improved_best(best: dict | None, check: dict, step: int) -> dict | None:
    """The new best record ``{"key", "iteration", **check}`` when ``check`` beats ``best`` (higher
    S_inter, then lower MPJPE), else None."""
    key = (-check["val_s_inter"], check["val_mpjpe_mm"])
    if best is not None and key >= tuple(best["key"]):
        return None
    return {"key": list(key), "iteration": step, **check}
