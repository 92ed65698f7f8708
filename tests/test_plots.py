"""The PNG plots are written (atomically) and are real images of the expected size class."""

from __future__ import annotations

import numpy as np

from kinpoly.viz.plots import plot_contacts, plot_joint_error, plot_root_trajectories

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _is_png(path) -> bool:
    data = path.read_bytes()
    return data[:8] == PNG_MAGIC and len(data) > 5000


def test_plots_write_pngs(tmp_path):
    t = np.linspace(0, 2 * np.pi, 60)
    path = np.stack([np.cos(t), np.sin(t), np.zeros_like(t)], axis=1)
    out = plot_root_trajectories({"gt": path, "pred": path * 1.1}, tmp_path / "traj.png",
                                 objects={"box": np.array([0.0, 0.0])})
    assert _is_png(out)
    assert _is_png(plot_joint_error({"pred": np.abs(np.sin(t)) * 50}, tmp_path / "err.png"))
    contacts = {"L_Toe/floor": np.sin(t) > 0, "R_Toe/floor": np.sin(t) < 0}
    assert _is_png(plot_contacts(contacts, tmp_path / "contacts.png", penetration_mm=np.abs(np.cos(t))))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["contacts.png", "err.png", "traj.png"]
