"""The paper's Table 1 / Table 2 evaluation over a folder of egocentric test sequences.

Each sequence's inputs (the camera as VIO reports it, the detected object:
``estimate.estimate_sequence_inputs``) go through every method; ``estimate.result_metrics`` judges the
result against the ground truth and ``metrics.summary`` averages over sequences.

=============  =====================================================================================
method         what runs
=============  =====================================================================================
``kin_poly``   the closed loop ``estimate.estimate`` (``regulated``: pi_step reads the simulated pose)
               with a dynamics-regulated kinematic policy (Table 1, "Kin_poly")
``dyna_no_rl`` the same loop with another checkpoint: dynamics-regulated training without its RL
               part (Table 2)
``sl_post``    a supervised kinematic policy reading its own poses, the controller following them as
               post-processing (``regulated=False``; Table 2, "SL + UHC")
``kin_sl``     the supervised kinematic policy alone, no physics (Table 1, "Kin_poly supervised")
``posereg``    ``baselines.posereg``: per-frame regression, no physics (Table 1, "PoseReg")
``egopose``    ``baselines.egopose``: target poses straight from the inputs for the same controller,
               with the same fail-safe (Table 1, "EgoPose"; trained by behaviour cloning here)
=============  =====================================================================================

Kinematic methods (:data:`KINEMATIC`) have no simulation: their S_inter is judged on a kinematic
replay of their poses (``estimate.kinematic_result``: the object stays put, contacts are geometric
overlaps, so a push never succeeds), which the paper does not report (it prints "-"); the table marks
them. A sequence that needed a fail-safe reset, or whose pelvis dropped below 0.3 m, fails S_inter.

Repeats: the closed loop is chaotic (a 1e-7 change of a float kernel - another CPU - can turn a
success into a fail-safe reset frames later), so a simulated row from one run carries chance. With
``repeats`` = K every simulated method runs each sequence K times: repeat 0 as test time does, repeat r
from its start pose perturbed by ``estimate.start_perturbed`` (``start_jitter``, 1 mm / 1 mrad by
default, seed r). The row is then the mean over all K x N runs and ``per_repeat`` lists each repeat's
own value, whose spread says how far one run of the row can be trusted. Kinematic methods are
deterministic and run once.

The report (:func:`evaluate`) is ``{"methods": {name: {"s_inter", "e_root", "mpjpe_mm", "e_acc",
"fs_mm", "pt_mm", "per_action": {action: s_inter}, "resets_per_seq", "retries_per_seq", "residual_force_n",
"residual_torque_nm", "residual_vertical_n", "target": {"e_root",
"mpjpe_mm", "e_acc"}, "sequences", "repeats", "per_repeat": {key: [one value per repeat]}, "failures":
{action: {cause: runs}}, "ci95": {key: [low, high]}, "per_sequence"}}}`` (``target``: the same errors of the kinematic targets the
controller was given, means over the runs, for a kinematic method the row's own; ``residual_*``: the
mean size of the residual root force (N) and torque (N m) the controller applied per simulated frame
and the force's mean vertical component (N, up positive), means over the runs, None for a kinematic method (ours: the paper reports neither); ``failures``: the runs
that failed S_inter, by :func:`failure_cause`; ``ci95``: 95% bootstrap intervals of S_inter, E_root and
E_mpjpe over the sequences, :func:`sequence_interval` (ours); ``per_sequence``: one row per sequence and repeat,
``{"sequence", "action", "repeat", "s_inter", ..., "resets", "retried", "failure"}``, ``failure`` the
cause or None); S_inter is a fraction (0..1) in the summary and a bool per sequence, positions in mm,
E_acc in mm/frame^2.
"""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Callable, Mapping
from dataclasses import replace
from pathlib import Path

import numpy as np

from kinpoly.baselines import load_baseline, run_baseline
from kinpoly.errors import KinpolyError
from kinpoly.estimate import (EstimateConfig, EstimateResult, estimate, estimate_sequence_inputs,
                              kinematic_result, result_metrics)
from kinpoly.humanoid.skeleton import MUJOCO_NAMES
from kinpoly.kin.supervised import estimate_sequence, load_policies
from kinpoly.motion.clip import MotionClip
from kinpoly.metrics import summary
from kinpoly.scene.objects import for_object_class
from kinpoly.scene.sequence import EgoSequence, load_sequence, sequence_files
from kinpoly.sim.simulator import FALL_PELVIS_HEIGHT
from kinpoly.uhc.evaluate import controller_for
from kinpoly.uhc.validate import FOOT_BODIES, RULE_BODIES, moved_since_touch

__all__ = ["FAILURE_CAUSES", "KINEMATIC", "METHODS", "ROW_KEYS", "evaluate", "clean_inputs", "failure_cause",
           "load_policy_set", "markdown_table", "method_runner", "evaluation_files", "run_metrics", "end_climb",
           "rise_frame"]

#: method name -> its Table row label
METHODS: dict[str, str] = {
    "kin_poly": "Kin_poly (dynamics-regulated)",
    "dyna_no_rl": "dynamics-regulated w/o RL",
    "sl_post": "SL + controller post-processing",
    "kin_sl": "Kin_poly supervised (kinematic)",
    "posereg": "PoseReg (kinematic)",
    "egopose": "EgoPose (dynamics, BC-trained)",
}
#: methods without physics (S_inter by kinematic replay)
KINEMATIC = frozenset({"kin_sl", "posereg"})
#: scalar entries of a method's report, in table order
ROW_KEYS = ("s_inter", "e_root", "mpjpe_mm", "e_acc", "fs_mm", "pt_mm")

#: one method on one sequence: ``run(sequence, repeat)`` (repeat 0: unperturbed; see the module docstring)
Runner = Callable[[EgoSequence, int], EstimateResult]
#: default start perturbation (m and rad) of the repeats after the first
START_JITTER = 1e-3
#: where ``kinpoly eval`` takes each method's checkpoint from (for the error of a missing one)
_FLAGS = {"kin_poly": "--checkpoint: a dynamics-regulated kinematic policy", "dyna_no_rl": "--dyna-no-rl",
          "sl_post": "--sl-checkpoint", "kin_sl": "--sl-checkpoint", "posereg": "--posereg", "egopose": "--egopose"}


def method_runner(method: str, checkpoint: str | Path | Mapping | None, controller=None,
                  start_jitter: float = START_JITTER, config: EstimateConfig = EstimateConfig()) -> Runner:
    """One method as ``(sequence, repeat) -> EstimateResult``, its weights loaded now (a missing or wrong
    file is an error naming it). ``checkpoint``: a kinematic-policy checkpoint for ``kin_poly``,
    ``dyna_no_rl``, ``sl_post`` and ``kin_sl`` (or a dict of object class -> checkpoint whose ``None`` entry
    runs every other scene: ours, ``--kin-for``), a baseline file for ``posereg``/``egopose``; ``controller``:
    the loaded controller (``uhc.evaluate.load_controller``) for the methods that simulate, or a dict of
    object class -> controller (``uhc.evaluate.controller_for``: ours, one per kind of scene); repeat r > 0
    starts the simulation perturbed by ``start_jitter`` with seed r (kinematic methods ignore it);
    ``config``: the simulated methods' loop (retries, simulation frame, start, residual limits; ``sl_post``
    runs it unregulated; ``kin_sl`` never simulates and keeps pi_init's first pose: placing it made its
    kinematic replay worse on training sequences)."""
    if method not in METHODS:
        raise KinpolyError(f"unknown method {method!r}; choose from {', '.join(METHODS)}")
    if checkpoint is None:
        raise KinpolyError(f"method {method} needs a checkpoint ({_FLAGS[method]})")
    if controller is None and method not in KINEMATIC:
        raise KinpolyError(f"method {method} runs in the simulator and needs a controller")
    if method in ("posereg", "egopose"):
        if isinstance(checkpoint, Mapping):
            raise KinpolyError(f"method {method} takes one baseline file, not one per object class")
        model, cfg = load_baseline(checkpoint)
        if cfg.method != method:
            raise KinpolyError(f"a {cfg.method} checkpoint was given for {method}", checkpoint)
        return lambda seq, repeat=0: run_baseline(model, cfg, controller_for(controller, seq.object_class),
                                                  **estimate_sequence_inputs(seq),
                                                  config=repeat_config(config, start_jitter, repeat))
    policies = load_policy_set(checkpoint)
    if method == "kin_sl":
        return lambda seq, repeat=0: _kinematic(*for_object_class(policies, seq.object_class), seq)
    config = replace(config, regulated=method != "sl_post")
    return lambda seq, repeat=0: estimate(*for_object_class(policies, seq.object_class),
                                          controller_for(controller, seq.object_class),
                                          **estimate_sequence_inputs(seq),
                                          config=repeat_config(config, start_jitter, repeat))


def load_policy_set(checkpoint: str | Path | Mapping) -> dict:
    """``(pi_init, pi_step)`` of a kinematic-policy checkpoint, or of each entry of a dict of object class ->
    checkpoint (``None``: every other scene), as a dict that ``scene.objects.for_object_class`` reads."""
    paths = checkpoint if isinstance(checkpoint, Mapping) else {None: checkpoint}
    return {cls: load_policies(path)[:2] for cls, path in paths.items()}


def repeat_config(config: EstimateConfig, start_jitter: float, repeat: int) -> EstimateConfig:
    """The loop's config of repeat ``repeat``: ``config`` itself for repeat 0, else its start perturbed
    by ``start_jitter`` with seed ``repeat``."""
    return replace(config, start_jitter=start_jitter, seed=repeat) if repeat else config


def _kinematic(init, step, seq: EgoSequence) -> EstimateResult:
    """The kinematic policy alone (Alg. 1's rollout on the inputs) as a kinematic result."""
    start = time.perf_counter()
    qpos = estimate_sequence(init, step, seq)
    inputs = estimate_sequence_inputs(seq)
    return kinematic_result(qpos, inputs["object_class"], inputs["object_size"], inputs["object_pose"],
                            time.perf_counter() - start)


#: what :func:`failure_cause` can give, by action (any action: ``reset``, ``fell``)
FAILURE_CAUSES = {"sit": ("hovers", "one thigh"), "step": ("shin on the box", "no rise", "still rising"),
                  "push": ("box still",),
                  "avoid": ("hit the obstacle", "far from the end"), "loco": ()}
_THIGHS = [RULE_BODIES["L_Hip"], RULE_BODIES["R_Hip"]]
_SHANKS = [MUJOCO_NAMES.index("L_Knee"), MUJOCO_NAMES.index("R_Knee")]
RISING_SPEED = 0.1  # m/s: a step-up whose root climbs faster than this over its last 0.1 s is "still rising"


def _first(mask: np.ndarray) -> int | None:
    hits = np.flatnonzero(mask)
    return int(hits[0]) if len(hits) else None


def rise_frame(root_z: np.ndarray, min_rise: float = 0.10) -> int | None:
    """The first frame the root (``root_z`` (T,), m) stands ``min_rise`` above its first height (step's
    rule), None if it never does."""
    return _first(root_z - root_z[0] >= min_rise)


def end_climb(root_z: np.ndarray, fps: float) -> float:
    """How fast (m/s) the root (``root_z`` (T,)) climbs over the last 0.1 s (0 for a single frame)."""
    k = max(len(root_z) - 1 - int(round(0.1 * fps)), 0)
    return float((root_z[-1] - root_z[k]) * fps / (len(root_z) - 1 - k)) if k < len(root_z) - 1 else 0.0


def failure_cause(seq: EgoSequence, result: EstimateResult) -> dict:
    """Why a run that failed S_inter failed (S_inter's rules, ``metrics.interaction``), as
    ``{"cause", ...measurements}``: ``reset`` (a fail-safe reset; ``first_reset`` its frame) or ``fell``
    (the pelvis below 0.3 m without one) for any action; then by action, sit: ``hovers`` (neither the
    pelvis nor a thigh ever touched the seat) or ``one thigh`` (a thigh did, never both at once, the
    pelvis never), with ``pelvis_above_truth_m``, ``targets_above_truth_m`` and ``root_offset_m``
    (medians over the truth's still, seated frames ``meta["sit_frames"]``: the simulated and the target
    pelvis's height above the truth's, the simulated root's horizontal distance from it); step: ``shin on
    the box`` (a shank - the ``*_Knee`` bodies - touched the box before any foot did, or no foot ever did)
    or, a foot on it and the root less than 10 cm up, ``still rising`` (the root climbing faster than
    :data:`RISING_SPEED` over the last 0.1 s: the sequence ended mid-climb) or ``no rise``, with
    ``rise_m``, ``rising_m_per_s`` (that last climb), ``frames_after_truth_rose`` (how many frames the
    sequence ran on after the truth's root first stood 10 cm up: the loop's slack) and
    ``ankle_at_edge_m`` {truth, targets, sim}: the leading foot's ankle height (``meta["first_foot"]``)
    at the frame where the truth's is highest before it lands on the box (``meta["step_frame"]``), i.e.
    as it passes over the edge; push: ``box still`` with ``box_moved_m`` (since the first touch); avoid: ``hit the obstacle`` or ``far from the
    end`` with ``end_error_m``; ``other`` where the action has no rule for it (a walk fails only by a
    reset or a fall)."""
    sim, kin, touch = result.sim_qpos, result.kin_qpos, result.object_contact
    if result.resets:
        return {"cause": "reset", "first_reset": int(result.resets[0])}
    if np.any(sim[:, 2] < FALL_PELVIS_HEIGHT):
        return {"cause": "fell"}
    if touch is None:
        return {"cause": "other"}
    if seq.action == "sit":
        a, b = seq.meta.get("sit_frames", (0, seq.num_frames))
        thigh = touch[:, _THIGHS].any()
        return {"cause": "one thigh" if thigh else "hovers",
                "pelvis_above_truth_m": round(float(np.median(sim[a:b, 2] - seq.qpos[a:b, 2])), 3),
                "targets_above_truth_m": round(float(np.median(kin[a:b, 2] - seq.qpos[a:b, 2])), 3),
                "root_offset_m": round(float(np.median(np.linalg.norm(sim[a:b, :2] - seq.qpos[a:b, :2], axis=1))), 3)}
    if seq.action == "step":
        foot = _first(touch[:, FOOT_BODIES].any(axis=1))
        shin = _first(touch[:, _SHANKS].any(axis=1))
        hit = foot is None or (shin is not None and shin < foot)
        rising = end_climb(sim[:, 2], seq.fps)
        risen = rise_frame(seq.qpos[:, 2])
        out = {"cause": "shin on the box" if hit else "still rising" if rising > RISING_SPEED else "no rise",
               "rise_m": round(float((sim[:, 2] - sim[0, 2]).max()), 3), "rising_m_per_s": round(rising, 3),
               "frames_after_truth_rose": None if risen is None else len(sim) - risen}
        if "first_foot" in seq.meta and "step_frame" in seq.meta:
            ankle = MUJOCO_NAMES.index(f"{seq.meta['first_foot']}_Ankle")
            heights = {name: MotionClip(q, fps=seq.fps).joint_positions()[:, ankle, 2]
                       for name, q in (("truth", seq.qpos), ("targets", kin), ("sim", sim))}
            edge = int(np.argmax(heights["truth"][:int(seq.meta["step_frame"]) + 1]))
            out["ankle_at_edge_m"] = {name: round(float(h[edge]), 3) for name, h in heights.items()}
        return out
    if seq.action == "push":
        pos = moved_since_touch(result.object_pose[:, :3], touch)
        moved = np.linalg.norm(pos - pos[0], axis=1).max()
        return {"cause": "box still", "box_moved_m": round(float(moved), 3)}
    if seq.action == "avoid":
        if touch.any():
            return {"cause": "hit the obstacle"}
        end = np.asarray(seq.meta.get("end_pos", seq.qpos[-1, :3]), dtype=np.float64)
        return {"cause": "far from the end", "end_error_m": round(float(np.linalg.norm(sim[-1, :2] - end[:2])), 3)}
    return {"cause": "other"}


def run_metrics(seq: EgoSequence, result: EstimateResult) -> dict:
    """``estimate.result_metrics`` of one run, with ``failure``: :func:`failure_cause`'s cause where it
    failed S_inter (None where it succeeded)."""
    row = result_metrics(seq, result)
    row["failure"] = None if row["s_inter"] else failure_cause(seq, result)["cause"]
    return row


def evaluation_files(data: str | Path, limit: int | None = None) -> list[Path]:
    """The sequence files of ``data``; with ``limit``, every k-th so that at most ``limit`` remain
    (spread over the sorted folder, hence over the actions)."""
    files = sequence_files(data)
    if limit is not None and limit < 1:
        raise KinpolyError(f"--limit must be at least 1, got {limit}")
    if limit and len(files) > limit:
        files = files[::int(np.ceil(len(files) / limit))]
    return files


def _report_row(rows: list[dict]) -> dict:
    """The row of one method from its per-run metrics (each with its ``repeat``): means over every run,
    and each repeat's own summary in ``per_repeat``."""
    s = summary(rows)
    out = {key: s[key] for key in ROW_KEYS}
    out["per_action"] = {action: entry["s_inter"] for action, entry in sorted(s["per_action"].items())}
    out["resets_per_seq"] = float(np.mean([r["resets"] for r in rows]))
    out["retries_per_seq"] = float(np.mean([r["retried"] for r in rows]))
    for key in ("residual_force_n", "residual_torque_nm", "residual_vertical_n"):  # None for a kinematic method
        values = [r[key] for r in rows if r.get(key) is not None]
        out[key] = float(np.mean(values)) if values else None
    target_keys = ("e_root", "mpjpe_mm", "e_acc")
    targets = summary([{key: r["target_" + key] for key in target_keys} for r in rows])
    out["target"] = {key: targets[key] for key in target_keys}
    repeats = sorted({r["repeat"] for r in rows})
    out["sequences"] = sum(r["repeat"] == 0 for r in rows)
    out["repeats"] = len(repeats)
    per = [summary([r for r in rows if r["repeat"] == k]) for k in repeats]
    out["per_repeat"] = {key: [p[key] for p in per] for key in ROW_KEYS}
    failures: dict[str, Counter] = {}
    for r in rows:
        if r["failure"] is not None:
            failures.setdefault(r["action"], Counter())[r["failure"]] += 1
    out["failures"] = {action: dict(c.most_common()) for action, c in sorted(failures.items())}
    out["ci95"] = {key: sequence_interval(rows, key) for key in CI_KEYS}
    out["per_sequence"] = [{"sequence": r["sequence"], "action": r["action"], "repeat": r["repeat"],
                            **{key: r[key] for key in ROW_KEYS}, "resets": r["resets"],
                            "retried": r["retried"], "residual_force_n": r.get("residual_force_n"),
                            "failure": r["failure"]} for r in rows]
    return out


#: the row's metrics that get a :func:`sequence_interval` (``ci95`` in the report)
CI_KEYS = ("s_inter", "e_root", "mpjpe_mm")


def sequence_interval(rows: list[dict], key: str, level: float = 0.95, draws: int = 2000,
                      seed: int = 0) -> list[float] | None:
    """Bootstrap interval (percentiles, ``level``) of the row's mean of ``key`` over the sequences:
    each sequence's mean over its runs (repeats), sequences drawn with replacement ``draws`` times
    (seeded, so a report is reproducible). How far the mean could move on another set of sequences like
    these, which the repeats' spread (the loop's chaos) does not show. None where no run has ``key``;
    ``[m, m]`` for a single sequence."""
    per: dict[str, list[float]] = {}
    for r in rows:
        if r.get(key) is not None:
            per.setdefault(r["sequence"], []).append(float(r[key]))
    if not per:
        return None
    means = np.array([np.mean(v) for v in per.values()])
    picks = np.random.default_rng(seed).integers(0, len(means), size=(draws, len(means)))
    tail = 50.0 * (1.0 - level)
    lo, hi = np.percentile(means[picks].mean(axis=1), [tail, 100.0 - tail])
    return [float(lo), float(hi)]


def clean_inputs(seq: EgoSequence) -> EgoSequence:
    """The sequence with noise-free inputs: the ground-truth head camera for the VIO camera and the true
    object pose for the detections (what the noise model, ``scene.noise``, was applied to)."""
    return replace(seq, head_pose_input=seq.head_pose, object_pose_input=seq.object_pose)


def _sequence_rows(runners: Mapping[str, Runner], path: Path, clean: bool, repeats: int) -> dict[str, list[dict]]:
    """Every method's runs of one sequence file: name -> one :func:`run_metrics` row per repeat."""
    seq = load_sequence(path)
    if clean:
        seq = clean_inputs(seq)
    return {name: [{**run_metrics(seq, run(seq, repeat)), "repeat": repeat}
                   for repeat in range(1 if name in KINEMATIC else repeats)] for name, run in runners.items()}


_WORKER_RUNNERS: Mapping[str, Runner] | None = None  # a forked worker's runners (inherited, never pickled)


def _worker_rows(task: tuple[Path, bool, int]) -> dict[str, list[dict]]:
    return _sequence_rows(_WORKER_RUNNERS, *task)


def evaluate(data: str | Path, runners: Mapping[str, Runner], limit: int | None = None,
             progress: bool = False, clean: bool = False, repeats: int = 1, workers: int = 1) -> dict:
    """Every method of ``runners`` (name -> :func:`method_runner`) on the test sequences of ``data``
    (:func:`evaluation_files`), the simulated ones ``repeats`` times; the report of the module docstring.
    ``clean``: every method reads :func:`clean_inputs` instead of the noisy ones (for the noisy-vs-clean
    camera comparison). ``workers`` > 1 (ours): the sequences are shared out among that many forked
    processes (each inherits the loaded runners; one torch thread each, as the caller set it); the runs
    are the same computations, so the report is the one a single process gives."""
    global _WORKER_RUNNERS
    if not runners:
        raise KinpolyError("no methods to evaluate")
    if repeats < 1:
        raise KinpolyError(f"--repeats must be at least 1, got {repeats}")
    if workers < 1:
        raise KinpolyError(f"--workers must be at least 1, got {workers}")
    files = evaluation_files(data, limit)
    tasks = [(path, clean, repeats) for path in files]
    pool = None
    if workers > 1 and len(files) > 1:
        import multiprocessing

        _WORKER_RUNNERS = runners
        pool = multiprocessing.get_context("fork").Pool(min(workers, len(files)))
        results = pool.imap(_worker_rows, tasks)  # in the files' order
    else:
        results = (_sequence_rows(runners, *task) for task in tasks)
    if progress:
        from tqdm import tqdm

        results = tqdm(results, total=len(files), desc="eval", unit="seq")
    rows: dict[str, list[dict]] = {name: [] for name in runners}
    try:
        for per_method in results:
            for name, runs in per_method.items():
                rows[name].extend(runs)
    finally:
        if pool is not None:
            pool.terminate()
            _WORKER_RUNNERS = None
    return {"methods": {name: _report_row(r) for name, r in rows.items()}}


def _targets(name: str, row: dict) -> str:
    """The kinematic targets' E_root / E_mpjpe of a simulated row ("-" for a kinematic one, whose
    targets are its poses, and for reports from before targets were recorded)."""
    target = row.get("target")
    if name in KINEMATIC or not target or target["e_root"] is None or target["mpjpe_mm"] is None:
        return "-"
    return f"{target['e_root']:.3f} / {target['mpjpe_mm']:.1f}"


def markdown_table(report: dict) -> str:
    """The report as a markdown table (Table 1 columns, resets, S_inter per action, the targets' errors)."""
    def cell(value, digits: int) -> str:
        return "-" if value is None else f"{value:.{digits}f}"

    lines = ["| method | S_inter | E_root | E_mpjpe (mm) | E_acc | FS (mm) | PT (mm) | resets/seq | "
             "S_inter per action | sequences | targets' E_root / E_mpjpe | residual force (N) |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for name, row in report["methods"].items():
        label = METHODS.get(name, name) + (" †" if name in KINEMATIC else "")
        s_inter = "-" if row["s_inter"] is None else f"{100 * row['s_inter']:.1f}%"
        if row["s_inter"] is not None and row["repeats"] > 1:
            runs = row["per_repeat"]["s_inter"]
            s_inter += f" ({100 * min(runs):.0f}-{100 * max(runs):.0f}% over {row['repeats']} repeats)"
        ci = (row.get("ci95") or {}).get("s_inter")  # reports from before the intervals have none
        if row["s_inter"] is not None and ci is not None:
            s_inter += f" [95% CI over sequences {100 * ci[0]:.0f}-{100 * ci[1]:.0f}%]"
        per = ", ".join(f"{a} {100 * v:.0f}%" for a, v in row["per_action"].items() if v is not None)
        resets = f"{row['resets_per_seq']:.2f}"
        if row.get("retries_per_seq"):  # reports from before retries have none
            resets += f" ({row['retries_per_seq']:.2f} retries)"
        lines.append(f"| {label} | {s_inter} | {cell(row['e_root'], 3)} | {cell(row['mpjpe_mm'], 1)} | "
                     f"{cell(row['e_acc'], 2)} | {cell(row['fs_mm'], 2)} | {cell(row['pt_mm'], 2)} | "
                     f"{resets} | {per} | {row['sequences']} | {_targets(name, row)} | "
                     f"{cell(row.get('residual_force_n'), 0)} |")
    failures = [(METHODS.get(name, name), row.get("failures")) for name, row in report["methods"].items()]
    failures = [(label, f) for label, f in failures if f]  # reports from before causes were recorded have none
    if failures:
        lines.append("")
        lines.append("Failed runs by cause (`evaluation.failure_cause`):")
        for label, by_action in failures:
            causes = "; ".join(f"{action}: " + ", ".join(f"{c} {n}" for c, n in counts.items())
                               for action, counts in by_action.items())
            lines.append(f"- {label}: {causes}")
    if any(name in KINEMATIC for name in report["methods"]):
        lines.append("")
        lines.append("† kinematic (no physics): S_inter judged on a kinematic replay (the object never moves; "
                     "contacts are overlaps), not comparable with the simulated rows")
    return "\n".join(lines)
