"""Dataset statistics, the camera-path overview, and the controller's physics check of sequences."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from kinpoly.geometry import rotations as rot
from kinpoly.humanoid.fk import rest_qpos
from kinpoly.scene.camera import head_camera_pose
from kinpoly.scene.sequence import EgoSequence, load_sequence, save_sequence
from kinpoly.scene.stats import dataset_stats, object_centred_camera_paths, walking_speed


def _walk(speed: float, seconds: float = 6.0, yaw: float = 0.0, action: str = "loco", obj=None) -> EgoSequence:
    """The rest pose gliding along heading ``yaw`` at ``speed`` m/s (exact walking speed known)."""
    t = np.arange(int(seconds * 30)) / 30.0
    q = np.repeat(rest_qpos()[None], len(t), axis=0)
    q[:, 0], q[:, 1] = speed * t * np.cos(yaw), speed * t * np.sin(yaw)
    q[:, 3:7] = rot.quat_from_yaw(np.full(len(t), yaw))
    kw = {}
    if obj is not None:
        cls, pose = obj
        kw = dict(object_class=cls, object_pose=np.repeat(np.asarray(pose, float)[None], len(t), axis=0))
    return EgoSequence(name=f"{action}-{speed}", action=action, qpos=q, head_pose=head_camera_pose(q),
                       meta={"synthetic": action != "loco"}, **kw)


def test_walking_speed_and_per_action_table():
    assert walking_speed(_walk(1.2)) == pytest.approx(1.2 * (1 - 0.5 / 6.0), rel=0.02)  # smoothing trims 0.5 s
    seqs = [_walk(0.8), _walk(1.2), _walk(0.5, action="push", obj=("push_box", [3, 0, 0, 1, 0, 0, 0]))]
    stats = dataset_stats(seqs)
    loco, push = stats["per_action"]["loco"], stats["per_action"]["push"]
    assert loco["count"] == 2 and loco["synthetic"] == 0 and push["synthetic"] == 1
    assert loco["speed_min"] < loco["speed_mean"] < loco["speed_max"]
    assert loco["speed_std"] == pytest.approx(np.std([walking_speed(s) for s in seqs[:2]]), abs=1e-3)
    assert set(stats["per_action"]) == {"loco", "push"}


def test_camera_paths_are_centred_on_the_object_and_its_yaw_removed():
    yaw = np.deg2rad(90.0)
    box = [0.0, 5.0, 0.0, *rot.quat_from_yaw(np.array([yaw]))[0]]
    seq = _walk(1.0, yaw=yaw, action="push", obj=("push_box", box))
    xy = object_centred_camera_paths(seq)
    # the walker heads along the box's +x axis, starting 5 m before the box
    assert xy[-1, 0] - xy[0, 0] == pytest.approx(6.0 * 179 / 180, rel=0.01)
    assert abs(xy[:, 1]).max() < 0.1 and xy[0, 0] == pytest.approx(-5.0 + 0.08 + 0.05, abs=0.1)


def test_stats_cli_json_and_plot(tmp_path, capsys):
    from kinpoly.cli.main import main

    for i, s in enumerate([_walk(0.8), _walk(1.1, action="avoid", obj=("obstacle", [3, 0, 0, 1, 0, 0, 0]))]):
        save_sequence(s, tmp_path / "seqs" / f"{i}.npz")
    assert main(["data", "stats", str(tmp_path / "seqs"), "--json", "--plot", str(tmp_path / "paths.png")]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["per_action"]["avoid"]["count"] == 1 and out["per_action"]["loco"]["synthetic"] == 0
    assert (tmp_path / "paths.png").stat().st_size > 5000
    assert main(["data", "stats", str(tmp_path / "missing")]) == 2
    assert "no such folder" in capsys.readouterr().err


def test_validate_without_a_controller_says_so(tmp_path, capsys, monkeypatch):
    from kinpoly.cli import main as cli
    from kinpoly.cli.main import main

    monkeypatch.setattr(cli, "SHIPPED_UHC", tmp_path / "none.pt")

    save_sequence(_walk(0.5), tmp_path / "a.npz")
    assert main(["data", "validate", str(tmp_path)]) == 2
    assert "no controller checkpoint" in capsys.readouterr().err


def test_validate_runs_each_sequence_through_the_controller_and_marks_it(tmp_path, capsys):
    from kinpoly.cli.main import main
    from kinpoly.uhc.train import Trainer

    from test_uhc_train import _swaying_clip, _tiny_config

    torch.set_num_threads(1)
    trainer = Trainer([_swaying_clip(40)], tmp_path / "run", _tiny_config(1), progress=False)
    trainer.train()
    trainer.env.close()
    save_sequence(_walk(0.0, seconds=1.0), tmp_path / "seqs" / "stand.npz")
    save_sequence(_walk(0.0, seconds=1.0, action="push", obj=("push_box", [0.6, 0, 0, 1, 0, 0, 0])),
                  tmp_path / "seqs" / "push.npz")
    assert main(["data", "validate", str(tmp_path / "seqs"), "--checkpoint", str(tmp_path / "run"), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["sequences"] == 2 and set(out["per_action"]) == {"loco", "push"}
    rows = {r["action"]: r for r in out["rows"]}
    # the walker never reaches the box: the push cannot succeed, whatever the controller does
    assert rows["push"]["success"] is False and rows["push"]["object_displacement_m"] < 0.10
    assert rows["loco"]["success"] == rows["loco"]["tracked"]
    marked = load_sequence(tmp_path / "seqs" / "push.npz")
    assert marked.meta["physics"]["success"] is False and marked.meta["synthetic"] is True
    assert {r["checkpoint"] for r in out["rows"]} == {str(tmp_path / "run")}

    # a controller per kind of scene (--uhc-for): the push-box scene with the teacher, the other as before
    assert main(["data", "validate", str(tmp_path / "seqs"), "--checkpoint", str(tmp_path / "run"),
                 "--uhc-for", "push_box=expert", "--json"]) == 0
    routed = {r["action"]: r for r in json.loads(capsys.readouterr().out)["rows"]}
    assert routed["push"]["checkpoint"] == "expert" and routed["loco"]["checkpoint"] == str(tmp_path / "run")
    assert routed["loco"]["mpjpe_mm"] == rows["loco"]["mpjpe_mm"]
    assert load_sequence(tmp_path / "seqs" / "push.npz").meta["physics"]["checkpoint"] == "expert"
    assert main(["data", "validate", str(tmp_path / "seqs"), "--uhc-for", "table=x.pt"]) == 2
    assert "--uhc-for takes CLASS=CKPT" in capsys.readouterr().err


def test_render_a_sequence_with_its_moving_object(tmp_path, capsys):
    from kinpoly.cli.main import main

    seq = _walk(0.5, seconds=0.4, action="push", obj=("push_box", [0.6, 0, 0, 1, 0, 0, 0]))
    seq.object_pose[:, 0] += np.linspace(0.0, 0.2, seq.num_frames)  # the box slides 20 cm
    save_sequence(seq, tmp_path / "push.npz")
    out = tmp_path / "push.mp4"
    assert main(["render", str(tmp_path / "push.npz"), "-o", str(out), "--width", "160", "--height", "120",
                 "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["frames"] == seq.num_frames and out.stat().st_size > 1000
