"""Physics check of egocentric sequences: can the trained controller perform them in the simulator?

Each sequence's ground-truth motion is imitated from its first frame with the controller's mean action
(``evaluate.evaluate_clip``) in a scene holding the sequence's object at its first-frame pose, and the
interaction is judged by the paper's S_inter rules (``metrics.interaction``) on what the simulator
measured: seat contact of the pelvis/hips (sit), the box's displacement (push), the root's rise and a
foot on the box (step), no obstacle contact and the end within 0.5 m of the sequence's target (avoid),
no fall (all). Sequences the controller cannot perform are kept and marked: their ``meta["physics"]``
records the outcome.
"""

from __future__ import annotations

from pathlib import Path
from typing import Mapping

import numpy as np

from kinpoly.humanoid.skeleton import MUJOCO_NAMES
from kinpoly.metrics.interaction import interaction_success
from kinpoly.scene.sequence import EgoSequence, load_sequence, save_sequence, sequence_files
from kinpoly.uhc.evaluate import controller_for, evaluate_clip, load_controllers

#: the bodies S_inter's sit rule reads (the pelvis and the thighs) and its step rule's feet
RULE_BODIES = {n: MUJOCO_NAMES.index(n) for n in ("Pelvis", "L_Hip", "R_Hip")}
FOOT_BODIES = [MUJOCO_NAMES.index(n) for n in ("L_Ankle", "R_Ankle", "L_Toe", "R_Toe")]


def interaction_outcome(seq: EgoSequence, sim_qpos: np.ndarray, object_pos: np.ndarray | None,
                        object_contact: np.ndarray | None, fell: bool) -> tuple[bool, float]:
    """S_inter (the paper's rules, ``metrics.interaction``) of a simulated performance of ``seq``: its
    humanoid qpos (T, 76), its object's positions (T, 3) and contacts with the humanoid's bodies (T, 24)
    (None without an object), and whether it fell. Also returns the object's largest displacement (m)
    since the humanoid first touched it (:func:`moved_since_touch`)."""
    measured: dict = {"fell": fell}
    displacement = 0.0
    if object_pos is not None:
        touch = object_contact
        moved = moved_since_touch(object_pos, touch)
        measured.update(
            pelvis_contact=touch[:, RULE_BODIES["Pelvis"]], left_hip_contact=touch[:, RULE_BODIES["L_Hip"]],
            right_hip_contact=touch[:, RULE_BODIES["R_Hip"]], object_pos=moved,
            root_z=sim_qpos[:, 2], foot_on_box=touch[:, FOOT_BODIES].any(axis=1),
            obstacle_contact=touch.any(axis=1), end_pos=sim_qpos[-1, :3],
            gt_end_pos=np.asarray(seq.meta.get("end_pos", seq.qpos[-1, :3]), dtype=np.float64))
        displacement = float(np.linalg.norm(moved - moved[0], axis=1).max())
    return interaction_success(seq.action, **measured), displacement


def moved_since_touch(object_pos: np.ndarray, object_contact: np.ndarray) -> np.ndarray:
    """The object's positions (T', 3) from the first frame a humanoid body touches it (``object_contact``
    (T, 24)) on; the last one alone where none ever does. Push's rule (the box moved > 10 cm) reads these:
    before the first touch only the closed loop's placement can have moved it
    (``estimate.EstimateConfig.object_placement``), and the humanoid cannot push what it never touched."""
    touched = np.flatnonzero(np.asarray(object_contact).any(axis=1))
    return object_pos[int(touched[0]) if len(touched) else len(object_pos) - 1:]


def validate_sequence(policy, seq: EgoSequence) -> dict:
    """``{"success", "tracked", "mpjpe_mm", "residual_force_mean", ...}`` of one sequence (module doc)."""
    obj = seq.scene_object()
    result = evaluate_clip(policy, seq.clip(), objects=() if obj is None else (obj,))
    fell = not result.success
    success, displacement = interaction_outcome(
        seq, result.simulated.qpos, None if obj is None else result.object_pos[obj.name],
        None if obj is None else result.object_contact[obj.name], fell)
    return {"success": success, "tracked": not fell,
            "mpjpe_mm": round(result.mpjpe_mm, 2), "e_root": round(result.e_root, 4),
            "residual_force_mean": round(result.residual_force_mean, 2),
            "object_displacement_m": round(displacement, 4)}


def validate_dataset(folder: str | Path, checkpoint: str | Path, progress: bool = False,
                     checkpoint_for: Mapping[str, str | Path] | None = None) -> dict:
    """Validate every sequence under ``folder`` (with a controller checkpoint, or ``"expert"``: the
    model-based teacher; ``checkpoint_for``: object class -> the checkpoint of that class's scenes, as
    ``estimate --uhc-for``) and record the outcome and the checkpoint used in each file's
    ``meta["physics"]`` (rewritten atomically). Returns per-sequence rows and per-action success rates."""
    paths = {None: checkpoint, **(checkpoint_for or {})}
    policies = load_controllers(checkpoint, checkpoint_for)
    files = sequence_files(folder)
    rows = []
    iterator = files
    if progress:
        from tqdm import tqdm

        iterator = tqdm(files, desc="validate", unit="seq")
    for path in iterator:
        seq = load_sequence(path)
        used = str(controller_for(paths, seq.object_class))
        outcome = validate_sequence(controller_for(policies, seq.object_class), seq)
        seq.meta["physics"] = {**outcome, "checkpoint": used}
        save_sequence(seq, path)
        rows.append({"file": str(path), "action": seq.action, **outcome, "checkpoint": used})
    per_action = {}
    for action in sorted({r["action"] for r in rows}):
        ok = [r["success"] for r in rows if r["action"] == action]
        per_action[action] = {"count": len(ok), "success_rate": round(float(np.mean(ok)), 4)}
    return {"sequences": len(rows), "success_rate": round(float(np.mean([r["success"] for r in rows])), 4),
            "per_action": per_action, "rows": rows}
