"""PNG plots of motions: root trajectory (top view), per-frame joint error, and contacts over time.

Each ``plot_*`` function takes plain arrays (so the simulator, the metrics and the CLI can all feed it) and
writes one PNG atomically; ``plot_comparison`` draws all three for an estimate against ground truth.
Matplotlib runs with the non-interactive Agg backend.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from kinpoly.humanoid.skeleton import MUJOCO_NAMES  # noqa: E402
from kinpoly.motion.clip import MotionClip  # noqa: E402
from kinpoly.motion.fileio import atomic_path  # noqa: E402
from kinpoly.sim.replay import kinematic_replay  # noqa: E402


def _save(fig, out: str | Path) -> Path:
    out = Path(out)
    with atomic_path(out) as tmp:
        fig.savefig(tmp, format="png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    return out


def plot_root_trajectories(trajectories: dict[str, np.ndarray], out: str | Path,
                           objects: dict[str, np.ndarray] | None = None, fps: float = 30.0) -> Path:
    """Top view (x forward, y left) of root paths ``{label: (T, 2 or 3)}``; start o, end x;
    ``objects`` ``{label: (2 or 3,)}`` are drawn as squares."""
    fig, ax = plt.subplots(figsize=(5.5, 5.5))
    for label, path in trajectories.items():
        path = np.asarray(path)
        line, = ax.plot(path[:, 0], path[:, 1], label=f"{label} ({len(path) / fps:.1f} s)")
        ax.plot(path[0, 0], path[0, 1], "o", color=line.get_color())
        ax.plot(path[-1, 0], path[-1, 1], "x", color=line.get_color(), markersize=9)
    for label, pos in (objects or {}).items():
        ax.plot(pos[0], pos[1], "s", markersize=12, alpha=0.6, label=label)
    ax.set_xlabel("x (m, forward)")
    ax.set_ylabel("y (m, left)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    ax.set_title("root trajectory, top view (o start, x end)")
    return _save(fig, out)


def plot_joint_error(errors_mm: dict[str, np.ndarray], out: str | Path, fps: float = 30.0) -> Path:
    """Per-frame joint position error curves ``{label: (T,)}`` in mm against time."""
    fig, ax = plt.subplots(figsize=(8, 3.2))
    for label, err in errors_mm.items():
        err = np.asarray(err)
        ax.plot(np.arange(len(err)) / fps, err, label=f"{label} (mean {err.mean():.1f} mm)")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("joint error (mm)")
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    return _save(fig, out)


def plot_contacts(contacts: dict[str, np.ndarray], out: str | Path, fps: float = 30.0,
                  penetration_mm: np.ndarray | None = None) -> Path:
    """Contact timeline: one row per body/object pair ``{label: (T,) bool}``; optional per-frame
    penetration (mm) underneath."""
    rows = list(contacts.items())
    nplots = 2 if penetration_mm is not None else 1
    fig, axes = plt.subplots(nplots, 1, figsize=(8, 0.35 * len(rows) + 1.5 + 1.8 * (nplots - 1)),
                             sharex=True, squeeze=False)
    ax = axes[0, 0]
    for i, (label, on) in enumerate(rows):
        on = np.asarray(on, dtype=bool)
        t = np.flatnonzero(on) / fps
        ax.plot(t, np.full(len(t), i), "|", markersize=8)
    ax.set_yticks(range(len(rows)), [label for label, _ in rows], fontsize=8)
    ax.set_ylim(-0.7, len(rows) - 0.3)
    ax.set_title("contacts")
    ax.grid(alpha=0.3, axis="x")
    if penetration_mm is not None:
        pen = np.asarray(penetration_mm)
        axes[1, 0].plot(np.arange(len(pen)) / fps, pen)
        axes[1, 0].set_ylabel("penetration (mm)")
        axes[1, 0].grid(alpha=0.3)
    axes[-1, 0].set_xlabel("time (s)")
    return _save(fig, out)


def plot_comparison(pred: MotionClip, gt: MotionClip, out_dir: str | Path) -> list[Path]:
    """Root paths (top view), per-frame root-relative joint error and the estimate's foot contacts, as
    three PNGs in ``out_dir``."""
    out_dir = Path(out_dir)
    n = min(pred.num_frames, gt.num_frames)
    pred, gt = pred.trimmed(0, n), gt.trimmed(0, n)
    pj, gj = pred.joint_positions(), gt.joint_positions()
    err = np.linalg.norm((pj - pj[:, :1]) - (gj - gj[:, :1]), axis=-1).mean(axis=1) * 1000.0
    replay = kinematic_replay(pred)
    contacts = {f"{name} / floor": replay.floor_contact[:, MUJOCO_NAMES.index(name)]
                for name in ("L_Ankle", "L_Toe", "R_Ankle", "R_Toe", "Pelvis")}
    return [plot_root_trajectories({"estimate": pred.qpos[:, :3], "ground truth": gt.qpos[:, :3]},
                                   out_dir / "root_paths.png", fps=pred.fps),
            plot_joint_error({"estimate": err}, out_dir / "joint_error.png", fps=pred.fps),
            plot_contacts(contacts, out_dir / "contacts.png", fps=pred.fps,
                          penetration_mm=replay.penetration * 1000.0)]


def plot_trajectory_overview(paths: dict[str, list[np.ndarray]], out: str | Path) -> Path:
    """Top view of all camera paths per action ``{action: [(T, 2), ...]}``, each recentred on its
    object (the paper's Fig. 5): one panel per action, the object at the origin, start dots."""
    n = len(paths)
    fig, axes = plt.subplots(1, n, figsize=(3.6 * n, 3.8), squeeze=False)
    for ax, (action, group) in zip(axes[0], paths.items()):
        for xy in group:
            ax.plot(xy[:, 0], xy[:, 1], lw=0.7, alpha=0.6)
            ax.plot(xy[0, 0], xy[0, 1], "k.", ms=2)
        ax.plot(0.0, 0.0, "s", color="tab:red", ms=7)
        ax.set_title(f"{action} ({len(group)})")
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel("x (m)")
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("y (m)")
    fig.suptitle("camera paths, object at the origin (red)", fontsize=10)
    return _save(fig, out)


#: the panels of a training curve per kind of run (TensorBoard prefix)
CURVE_TAGS = {"uhc": ("mean_reward", "mean_episode_length", "reward_jp", "approx_kl"),
              "uhc_distill": ("bc_loss", "mean_reward", "val_success_rate", "val_scene_success_rate", "val_mpjpe_mm")}


def plot_training_curve(run_dir: str | Path, out: str | Path, tags: tuple[str, ...] | None = None) -> Path:
    """The training curve of a controller run from its TensorBoard log (``RUN/tb``): one panel per
    scalar ``<prefix>/<tag>`` against samples seen, where the prefix is ``uhc`` for a PPO run and
    ``uhc_distill`` for a DAgger run (``CURVE_TAGS`` gives each one's default panels)."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    from kinpoly.errors import KinpolyError

    log = Path(run_dir) / "tb"
    if not log.is_dir():
        raise KinpolyError("no TensorBoard log (tb/) in the run folder", run_dir)
    events = EventAccumulator(str(log), size_guidance={"scalars": 0})
    events.Reload()
    have = set(events.Tags()["scalars"])
    prefix = next((p for p in CURVE_TAGS if f"{p}/samples" in have), None)
    if prefix is None:
        raise KinpolyError("the log has no training iterations yet", log)
    # samples per iteration by step; iterations logged without it (older runs) count the median
    per_step = {e.step: e.value for e in events.Scalars(f"{prefix}/samples")}
    typical = float(np.median(list(per_step.values())))
    last = max(e.step for t in have if t.startswith(prefix + "/") for e in events.Scalars(t))
    seen = np.cumsum([per_step.get(step, typical if step else 0.0) for step in range(last + 1)])
    tags = [t for t in (tags or CURVE_TAGS[prefix]) if f"{prefix}/{t}" in have]
    fig, axes = plt.subplots(1, len(tags), figsize=(3.6 * len(tags), 3.2), squeeze=False)
    for ax, tag in zip(axes[0], tags):
        scalars = events.Scalars(f"{prefix}/{tag}")
        ax.plot(seen[[e.step for e in scalars]] / 1e6, [e.value for e in scalars], lw=1.2)
        ax.set_title(tag, fontsize=10)
        ax.set_xlabel("samples (millions)")
        ax.grid(alpha=0.3)
    kind = "DAgger from the model-based teacher" if prefix == "uhc_distill" else "PPO"
    fig.suptitle(f"UHC training ({kind}): {Path(run_dir).name}", fontsize=10)
    return _save(fig, out)
