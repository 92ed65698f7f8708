"""The ``kinpoly`` command line, called in-process through ``main(argv)`` and once as a console script."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from kinpoly.cli.main import main
from kinpoly.humanoid.fk import rest_qpos
from kinpoly.humanoid.skeleton import MUJOCO_NAMES
from kinpoly.motion.bvh import read_bvh
from kinpoly.motion.clip import MotionClip
from kinpoly.motion.io import load_motion, save_motion

WALK = "bandai/dataset-1/dataset-1_walk_normal_001.bvh"


def run_json(capsys, argv):
    code = main(argv)
    captured = capsys.readouterr()
    assert code == 0, captured.err
    return json.loads(captured.out)


def test_motion_info_json(capsys, data_dir):
    path = data_dir / WALK
    info = run_json(capsys, ["motion", "info", str(path), "--json"])
    clip = load_motion(path)
    assert info == {"frames": clip.num_frames, "fps": 30.0, "duration_s": round(clip.num_frames / 30, 4),
                    "source_format": "bvh"}
    assert info["frames"] > 100


def test_motion_info_text(capsys, data_dir):
    assert main(["motion", "info", str(data_dir / WALK)]) == 0
    out = capsys.readouterr().out
    assert "frames" in out and "lowest_foot_z_m" in out and "bandai" in out


def test_convert_bvh_to_amass_npz(capsys, data_dir, tmp_path):
    out = tmp_path / "walk.npz"
    res = run_json(capsys, ["motion", "convert", str(data_dir / WALK), str(out), "--json"])
    assert res["output"] == str(out) and res["source_format"] == "bvh"
    with np.load(out) as z:
        assert {"poses", "trans", "mocap_framerate"} <= set(z.files)
        assert z["poses"].shape == (res["frames"], 72) and z["trans"].shape == (res["frames"], 3)
        assert float(z["mocap_framerate"]) == 30.0
    back = load_motion(out)
    np.testing.assert_allclose(back.joint_positions(), load_motion(data_dir / WALK).joint_positions(), atol=1e-6)


def test_convert_bvh_to_bvh_and_clip(capsys, data_dir, tmp_path):
    out = tmp_path / "walk_smpl.bvh"
    res = run_json(capsys, ["motion", "convert", str(data_dir / WALK), str(out), "--json"])
    motion = read_bvh(out)
    assert motion.skeleton.names == list(MUJOCO_NAMES) and motion.num_frames == res["frames"]
    assert motion.fps == pytest.approx(30.0)
    clip_out = tmp_path / "walk_clip.npz"
    run_json(capsys, ["motion", "convert", str(out), str(clip_out), "--format", "clip", "--json"])
    with np.load(clip_out) as z:
        assert z["qpos"].shape == (res["frames"], 76)
    run_json(capsys, ["motion", "convert", str(data_dir / WALK), str(tmp_path / "b.npz"), "--skeleton",
                      "bandai", "--json"])


def test_motion_index_split(capsys, data_dir, tmp_path):
    lib = tmp_path / "lib"
    lib.mkdir()
    for name in ("dataset-1_walk_happy_001", "dataset-1_walk_normal_001", "dataset-1_bow_happy_001"):
        clip = load_motion(data_dir / "bandai" / "dataset-1" / f"{name}.bvh").trimmed(0, 30)
        save_motion(clip, lib / f"{name}.npz", fmt="clip")
    index = tmp_path / "index.json"
    res = run_json(capsys, ["motion", "index", str(lib), "--json", "--cache", str(tmp_path / "cache"),
                            "--split-by", "style", "--test", "happy", "--out", str(index)])
    assert res["clips"] == 3 and res["errors"] == 0 and res["frames"] == 90
    assert (res["train"], res["test"]) == (1, 2) and res["test_values"] == ["happy"]
    assert res["split_by"] == "style" and res["index"] == str(index)
    assert json.loads(index.read_text())["clips"] == 3
    assert any((tmp_path / "cache").glob("*.npz"))
    # An unknown --test value is a user error.
    assert main(["motion", "index", str(lib), "--json", "--cache", str(tmp_path / "cache"), "--split-by",
                 "style", "--test", "sleepy"]) == 2
    assert "sleepy" in capsys.readouterr().err


BAD_BVH = "HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0 0\n  CHANNELS 3 Xposition Yposition\n}\nMOTION\n"


def _user_error_files(tmp_path: Path) -> dict[str, Path]:
    bad_bvh = tmp_path / "bad_text.bvh"
    bad_bvh.write_text(BAD_BVH)
    nan_npz = tmp_path / "nan_poses.npz"
    poses = np.zeros((5, 72))
    poses[2, 4] = np.nan
    np.savez(nan_npz, poses=poses, trans=np.zeros((5, 3)), mocap_framerate=30.0)
    return {"bad_bvh": bad_bvh, "missing": tmp_path / "missing_file.bvh", "nan_npz": nan_npz}


@pytest.mark.parametrize("kind", ["bad_bvh", "missing", "nan_npz"])
@pytest.mark.parametrize("command", ["info", "convert"])
def test_user_errors_exit_2_without_traceback(capsys, tmp_path, kind, command):
    src = _user_error_files(tmp_path)[kind]
    out = tmp_path / "out" / "converted.npz"
    argv = ["motion", "info", str(src)] if command == "info" else ["motion", "convert", str(src), str(out)]
    assert main(argv) == 2
    captured = capsys.readouterr()
    assert captured.err.startswith("error: ")
    assert src.name in captured.err
    assert "Traceback" not in captured.err and "Traceback" not in captured.out
    assert not out.exists()


def test_render_mp4(capsys, tmp_path):
    clip = MotionClip(np.tile(np.r_[0, 0, 0.95, 1, 0, 0, 0, np.zeros(69)], (10, 1)), fps=30.0)
    clip.qpos[:, 7 + 4] = np.linspace(0, 1.0, 10)  # bend a knee
    src = tmp_path / "ten.npz"
    save_motion(clip, src, fmt="clip")
    out = tmp_path / "video" / "ten.mp4"
    res = run_json(capsys, ["render", str(src), "-o", str(out), "--width", "160", "--height", "120", "--json"])
    assert res == {"output": str(out), "frames": 10}
    assert out.is_file() and out.stat().st_size > 1000
    import imageio.v2 as imageio

    reader = imageio.get_reader(out)
    frames = [f for f in reader]
    reader.close()
    assert len(frames) == 10 and frames[0].shape == (120, 160, 3)
    assert frames[0].std() > 5  # not a blank image
    assert sorted(p.name for p in out.parent.iterdir()) == ["ten.mp4"]


def test_render_bad_clip_exits_2(capsys, tmp_path):
    bad = tmp_path / "bad_clip.bvh"
    bad.write_text(BAD_BVH)
    out = tmp_path / "bad.mp4"
    assert main(["render", str(bad), "-o", str(out), "--width", "160", "--height", "120", "--json"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "bad_clip.bvh" in err
    assert not out.exists()
    # Three clips is a usage error too, caught before anything is loaded.
    assert main(["render", str(bad), str(bad), str(bad), "-o", str(out)]) == 2
    assert not out.exists()


def test_render_wrong_suffix_exits_2(capsys, tmp_path):
    clip = MotionClip(np.tile(np.r_[0, 0, 0.95, 1, 0, 0, 0, np.zeros(69)], (2, 1)))
    save_motion(clip, tmp_path / "two.npz", fmt="clip")
    assert main(["render", str(tmp_path / "two.npz"), "-o", str(tmp_path / "two.gif")]) == 2
    assert "mp4" in capsys.readouterr().err
    assert not (tmp_path / "two.gif").exists()


def test_console_script_help():
    exe = shutil.which("kinpoly", path=str(Path(sys.executable).parent)) or shutil.which("kinpoly")
    assert exe is not None, "the kinpoly console script is not installed"
    res = subprocess.run([exe, "--help"], capture_output=True, text=True, timeout=60,
                         env={**os.environ, "PYTHONWARNINGS": "ignore"})
    assert res.returncode == 0, res.stderr
    for word in ("humanoid", "motion", "render", "demo"):
        assert word in res.stdout
    res = subprocess.run([exe, "motion", "info", "/nonexistent/x.bvh"], capture_output=True, text=True,
                         timeout=60)
    assert res.returncode == 2 and res.stderr.startswith("error: ") and "Traceback" not in res.stderr


def test_demo_estimates_the_built_in_sequence_with_the_shipped_weights(capsys, tmp_path):
    code = main(["demo", "--out", str(tmp_path), "--width", "160", "--height", "120", "--json"])
    assert code == 0
    out = json.loads(capsys.readouterr().out)
    assert out["frames"] == 165 and out["action"] == "avoid" and out["synthetic"] is True
    assert np.isfinite(out["mpjpe_mm"]) and isinstance(out["s_inter"], bool) and out["resets"] >= 0
    video = Path(out["video"])
    assert video.parent == tmp_path and video.stat().st_size > 1000 and Path(out["result"]).is_file()


def test_version(capsys):
    from kinpoly import __version__

    with pytest.raises(SystemExit) as exit_:
        main(["--version"])
    assert exit_.value.code == 0 and capsys.readouterr().out.strip() == f"kinpoly {__version__}"


def test_demo_with_a_missing_sequence_exits_2(capsys, tmp_path):
    code = main(["demo", "--sequence", str(tmp_path / "nowhere.npz"), "--out", str(tmp_path), "--json"])
    assert code == 2
    err = capsys.readouterr().err
    assert err.startswith("error:") and "nowhere" in err and "Traceback" not in err
    assert not list(tmp_path.glob("*.mp4"))


def test_render_with_scene_objects(capsys, tmp_path):
    clip = tmp_path / "c.npz"
    save_motion(MotionClip(np.repeat(rest_qpos()[None], 6, axis=0)), clip)
    out = tmp_path / "scene.mp4"
    code = main(["render", str(clip), "-o", str(out), "--object", "chair:1,0,90", "--object", "push_box:0,1",
                 "--width", "160", "--height", "120", "--json"])
    assert code == 0 and out.stat().st_size > 1000
    capsys.readouterr()
    bad = tmp_path / "bad.mp4"
    assert main(["render", str(clip), "-o", str(bad), "--object", "sofa:1,2"]) == 2
    assert "bad --object" in capsys.readouterr().err and not bad.exists()


def test_estimate_and_eval_pass_the_floor_contact_time_and_margin_to_the_loop():
    from kinpoly.cli.main import _loop_config, build_parser
    from kinpoly.estimate import EstimateConfig

    for command in (["estimate", "--sequence", "S.npz", "--out", "o.npz"], ["eval", "--data", "D"]):
        args = build_parser().parse_args(command + ["--floor-contact-time", "0.005"])
        assert _loop_config(args).floor_contact_time == 0.005
        assert _loop_config(build_parser().parse_args(command)).floor_contact_time is None  # the model's own
        assert _loop_config(build_parser().parse_args(command + ["--contact-margin", "0.004"])).contact_margin == 0.004
        assert _loop_config(build_parser().parse_args(command)).contact_margin == EstimateConfig().contact_margin
