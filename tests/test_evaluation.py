"""The Table 1/2 evaluation (kinpoly.evaluation) and `kinpoly eval`: the report's schema for every
method, the markdown table, kinematic results judged by kinematic replay, and clear errors."""

from __future__ import annotations

import json
import re
from collections import Counter
from dataclasses import asdict

import numpy as np
import pytest
import torch
from test_kin_context import make_sequence

from kinpoly.baselines import BaselineConfig, BaselineTrainer
from kinpoly.cli.main import main
from kinpoly.errors import KinpolyError
from kinpoly.estimate import EstimateResult, kinematic_result
from kinpoly.evaluation import (CI_KEYS, FAILURE_CAUSES, KINEMATIC, METHODS, ROW_KEYS, evaluation_files,
                                failure_cause, markdown_table, sequence_interval)
from kinpoly.humanoid.skeleton import MUJOCO_NAMES
from kinpoly.kin.networks import NetworkConfig
from kinpoly.kin.supervised import SLConfig, SupervisedTrainer
from kinpoly.scene.sequence import save_sequence
from kinpoly.uhc.train import PolicyConfig, TrainConfig, build_networks

torch.set_num_threads(1)
ENTRY_KEYS = {*ROW_KEYS, "per_action", "resets_per_seq", "retries_per_seq", "residual_force_n", "residual_torque_nm", "residual_vertical_n", "target", "sequences", "repeats", "per_repeat",
              "failures", "ci95", "per_sequence"}


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    """Two tiny test sequences (a sit and a walk) and one-update kin, PoseReg and EgoPose runs."""
    root = tmp_path_factory.mktemp("eval")
    seqs = [make_sequence(14, seed=0), make_sequence(14, seed=1, with_object=False)]
    for s in seqs:
        save_sequence(s, root / "test" / f"{s.name}.npz")
    net = NetworkConfig(step_hidden=16, step_mlp=(16,), init_hidden=16, init_mlp=(16,), init_frames=5)
    SupervisedTrainer(seqs, root / "kin", SLConfig(window_min=6, window_max=8, batch_size=1, iterations=1,
                                                   network=net), progress=False).train()
    for method in ("posereg", "egopose"):
        cfg = BaselineConfig(method=method, hidden=16, mlp=(16,), init_frames=5, window_min=6, window_max=8,
                             batch_size=1, iterations=1)
        BaselineTrainer(seqs, root / method, cfg, progress=False).train()
    return root


def _args(root, methods=",".join(METHODS)):
    return ["eval", "--data", str(root / "test"), "--methods", methods, "--checkpoint", str(root / "kin"),
            "--dyna-no-rl", str(root / "kin"), "--sl-checkpoint", str(root / "kin"), "--posereg", str(root / "posereg"),
            "--egopose", str(root / "egopose"), "--uhc", "expert"]


def test_cli_eval_json_has_every_method_in_the_schema(setup, capsys):
    assert main(_args(setup) + ["--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert set(report) == {"methods"} and list(report["methods"]) == list(METHODS)
    for name, entry in report["methods"].items():
        assert set(entry) == ENTRY_KEYS, name
        assert entry["sequences"] == 2 and set(entry["per_action"]) == {"sit", "loco"}
        assert 0.0 <= entry["s_inter"] <= 1.0 and entry["mpjpe_mm"] > 0 and entry["resets_per_seq"] >= 0
        assert all(isinstance(entry[k], float) for k in ROW_KEYS)
        rows = entry["per_sequence"]
        assert len(rows) == 2 and {r["action"] for r in rows} == {"sit", "loco"}
        assert entry["s_inter"] == np.mean([r["s_inter"] for r in rows])
        assert entry["mpjpe_mm"] == pytest.approx(np.mean([r["mpjpe_mm"] for r in rows]))
        assert entry["repeats"] == 1 and {r["repeat"] for r in rows} == {0}
        assert entry["per_repeat"] == {k: [entry[k]] for k in ROW_KEYS}
        assert set(entry["ci95"]) == set(CI_KEYS)
        for key, (lo, hi) in entry["ci95"].items():  # two sequences: the interval spans their means
            values = [float(r[key]) for r in rows]
            assert min(values) - 1e-9 <= lo <= entry[key] <= hi <= max(values) + 1e-9, (name, key)
        # every failed run has its cause, and the counts add up to the failed runs
        assert all((r["failure"] is None) == r["s_inter"] for r in rows)
        counted = {a: sum(c.values()) for a, c in entry["failures"].items()}
        assert counted == dict(Counter(r["action"] for r in rows if not r["s_inter"]))
        for action, causes in entry["failures"].items():
            assert set(causes) <= {"reset", "fell", "other", *FAILURE_CAUSES[action]}
        if name not in KINEMATIC:  # the mean size of the residual root force and torque per frame
            assert entry["residual_force_n"] > 0 and entry["residual_torque_nm"] > 0
            assert entry["residual_force_n"] == pytest.approx(np.mean([r["residual_force_n"] for r in rows]))
    for name in KINEMATIC:
        assert report["methods"][name]["resets_per_seq"] == 0.0
        assert report["methods"][name]["residual_force_n"] is None  # no physics
        # a kinematic method's targets are its poses
        target, entry = report["methods"][name]["target"], report["methods"][name]
        assert target == pytest.approx({k: entry[k] for k in ("e_root", "mpjpe_mm", "e_acc")})
    # the simulated pose is not the kinematic target the controller was given
    assert report["methods"]["kin_poly"]["target"]["mpjpe_mm"] != report["methods"]["kin_poly"]["mpjpe_mm"]
    # the kinematic policy alone and its post-processed run start from the same pi_init but differ
    assert report["methods"]["kin_sl"]["mpjpe_mm"] != report["methods"]["sl_post"]["mpjpe_mm"]
    assert report["methods"]["kin_poly"] == report["methods"]["dyna_no_rl"]  # same runner, same weights


def test_cli_eval_prints_a_markdown_table_with_a_limit(setup, capsys):
    assert main(_args(setup, "kin_sl,egopose") + ["--limit", "1"]) == 0
    out = capsys.readouterr().out
    assert "| method | S_inter |" in out and "Kin_poly supervised (kinematic) †" in out and "EgoPose" in out
    assert "kinematic replay" in out and "| 1 |" in out
    egopose = next(line for line in out.splitlines() if line.startswith("| EgoPose"))
    # its targets' E_root / E_mpjpe and its mean residual root force (N)
    assert re.search(r"\| 1 \| \d+\.\d{3} / \d+\.\d \| \d+ \|$", egopose)


def test_json_output_drops_the_progress_bar_unless_asked(setup, capsys):
    args = _args(setup, "kin_sl") + ["--limit", "1", "--json"]
    assert main(args) == 0
    quiet = capsys.readouterr()
    assert "seq" not in quiet.err
    assert main(args + ["--progress"]) == 0
    shown = capsys.readouterr()
    assert "eval" in shown.err and "1/1" in shown.err  # the bar on stderr ...
    assert json.loads(shown.out) == json.loads(quiet.out)  # ... and stdout still one JSON object


def test_clean_inputs_replace_the_noisy_camera_and_detections(setup, capsys):
    from kinpoly.evaluation import clean_inputs

    seq = make_sequence(14, seed=0)
    clean = clean_inputs(seq)
    assert not np.allclose(seq.head_pose_input, seq.head_pose)
    np.testing.assert_array_equal(clean.head_pose_input, seq.head_pose)
    np.testing.assert_array_equal(clean.object_pose_input, seq.object_pose)
    args = _args(setup, "kin_sl") + ["--json"]
    assert main(args) == 0 and main(args + ["--clean-inputs"]) == 0
    noisy, clean_report = (json.loads(line) for line in capsys.readouterr().out.splitlines())
    assert noisy["methods"]["kin_sl"]["e_root"] != clean_report["methods"]["kin_sl"]["e_root"]


def test_repeats_run_simulated_methods_from_perturbed_starts(setup, capsys):
    args = _args(setup, "sl_post,egopose,kin_sl") + ["--json"]
    assert main(args) == 0 and main(args + ["--repeats", "3"]) == 0
    once, thrice = (json.loads(line)["methods"] for line in capsys.readouterr().out.splitlines())
    assert thrice["kin_sl"]["repeats"] == 1 and thrice["kin_sl"]["per_sequence"] == once["kin_sl"]["per_sequence"]
    for name in ("sl_post", "egopose"):
        entry = thrice[name]
        assert entry["repeats"] == 3 and entry["sequences"] == 2 and len(entry["per_sequence"]) == 6
        # repeat 0 is the unperturbed run; the row is the mean over every run
        assert entry["per_sequence"][0] == once[name]["per_sequence"][0]
        assert entry["per_repeat"]["mpjpe_mm"][0] == pytest.approx(once[name]["mpjpe_mm"])
        assert entry["mpjpe_mm"] == pytest.approx(np.mean(entry["per_repeat"]["mpjpe_mm"]))
        assert len(set(entry["per_repeat"]["mpjpe_mm"])) == 3  # the perturbed starts end elsewhere
    assert main(_args(setup, "sl_post") + ["--repeats", "2"]) == 0
    assert "over 2 repeats" in capsys.readouterr().out
    assert main(_args(setup, "sl_post") + ["--repeats", "0"]) == 2
    assert "--repeats must be at least 1" in capsys.readouterr().err
    assert main(_args(setup, "sl_post") + ["--repeats", "2", "--start-jitter", "-1"]) == 2
    assert "--start-jitter must be" in capsys.readouterr().err


def test_retries_reach_every_simulated_method(setup, capsys, monkeypatch):
    import kinpoly.evaluation as evaluation

    seen = []

    def spy(real):
        def run(*args, config, **kw):
            seen.append(config.retries)
            return real(*args, config=config, **kw)
        return run

    monkeypatch.setattr(evaluation, "estimate", spy(evaluation.estimate))
    monkeypatch.setattr(evaluation, "run_baseline", spy(evaluation.run_baseline))
    args = _args(setup, "sl_post,egopose,kin_sl") + ["--json", "--limit", "1"]
    assert main(args + ["--retries", "2"]) == 0
    assert seen == [2, 2]  # sl_post and egopose ran with them; kin_sl has no simulation
    report = json.loads(capsys.readouterr().out)["methods"]
    assert report["sl_post"]["retries_per_seq"] >= 0 and report["kin_sl"]["retries_per_seq"] == 0
    assert {"retried", "resets"} <= set(report["egopose"]["per_sequence"][0])
    assert main(_args(setup, "sl_post") + ["--retries", "-1"]) == 2
    assert "--retries must be >= 0" in capsys.readouterr().err


def test_a_controller_per_object_class_simulates_its_scenes(setup, capsys, monkeypatch):
    import kinpoly.evaluation as evaluation
    from kinpoly.uhc.evaluate import controller_for

    assert controller_for("one", "chair") == "one"
    pick = {None: "default", "chair": "seated"}
    assert [controller_for(pick, c) for c in ("chair", None, "step_box")] == ["seated", "default", "default"]
    seen = []

    def spy(real):
        def run(init, step, controller, *args, **kw):
            seen.append((kw["object_class"], controller))
            return real(init, step, controller, *args, **kw)
        return run

    monkeypatch.setattr(evaluation, "estimate", spy(evaluation.estimate))
    tiny = setup / "tiny_uhc.pt"
    torch.manual_seed(0)
    torch.save({"config": asdict(TrainConfig(policy=PolicyConfig(kind="mlp", mlp_hidden=(8,), value_hidden=(8,)))),
                "policy": build_networks(PolicyConfig(kind="mlp", mlp_hidden=(8,), value_hidden=(8,)))[0].state_dict()},
               tiny)
    assert main(_args(setup, "sl_post") + ["--json", "--uhc-for", f"chair={tiny}"]) == 0
    kinds = {cls: type(c).__name__ for cls, c in seen}
    assert kinds == {"chair": "GaussianPolicy", None: "ComputedTorqueExpert"}  # the sit's chair, the walk's default
    capsys.readouterr()
    assert main(_args(setup, "sl_post") + ["--uhc-for", "table=x.pt"]) == 2
    assert "--uhc-for takes CLASS=CKPT" in capsys.readouterr().err


def test_start_perturbed_moves_the_root_position_and_joints_only():
    from kinpoly.estimate import start_perturbed

    q = make_sequence(2, seed=3).qpos[0]
    assert start_perturbed(q, 0.0, 1) is q
    a, b = start_perturbed(q, 1e-3, 1), start_perturbed(q, 1e-3, 2)
    np.testing.assert_array_equal(a, start_perturbed(q, 1e-3, 1))  # deterministic per seed
    assert not np.allclose(a, b)
    np.testing.assert_array_equal(a[3:7], q[3:7])  # the root orientation is kept
    assert 0 < np.abs(a - q).max() < 5e-3 and np.all(a[:3] != q[:3]) and np.all(a[7:] != q[7:])


def test_markdown_table_shows_missing_values_as_dashes():
    row = {k: None for k in ROW_KEYS} | {"per_action": {"loco": None}, "resets_per_seq": 0.0, "sequences": 0,
                                          "repeats": 1}
    table = markdown_table({"methods": {"posereg": row}})
    assert "| PoseReg (kinematic) † | - | - |" in table and "by cause" not in table
    failed = row | {"failures": {"sit": {"one thigh": 2, "reset": 1}, "step": {"shin on the box": 1}}}
    table = markdown_table({"methods": {"kin_poly": failed}})
    assert "- Kin_poly (dynamics-regulated): sit: one thigh 2, reset 1; step: shin on the box 1" in table
    scored = row | {"s_inter": 0.9, "ci95": {"s_inter": [0.84, 0.955]}}
    assert "| 90.0% [95% CI over sequences 84-96%] |" in markdown_table({"methods": {"kin_poly": scored}})


def test_workers_share_the_sequences_and_give_the_same_report(setup, capsys):
    args = _args(setup, "sl_post,egopose,kin_sl") + ["--json", "--repeats", "2"]
    assert main(args) == 0 and main(args + ["--workers", "2"]) == 0
    one, two = (json.loads(line) for line in capsys.readouterr().out.splitlines())
    assert two == one  # the same runs in forked processes, gathered in the files' order
    assert main(args + ["--workers", "0"]) == 2
    assert "--workers must be at least 1" in capsys.readouterr().err


def test_sequence_interval_resamples_sequences_not_runs():
    # 10 sequences, 3 runs each (7 always succeed, 1 once, 2 never): a sequence and its runs are one draw
    rows = [{"sequence": f"s{i}", "s_inter": i < 7 or (i == 7 and r == 0), "mpjpe_mm": 10.0 * i, "repeat": r}
            for i in range(10) for r in range(3)]
    lo, hi = sequence_interval(rows, "s_inter")
    mean = np.mean([r["s_inter"] for r in rows])
    assert lo < mean < hi and 0.0 <= lo and hi <= 1.0
    assert sequence_interval(rows, "s_inter") == [lo, hi]  # seeded: the same report twice
    # against a normal approximation over the 10 sequence means (binomial-like spread)
    means = np.array([1.0] * 7 + [1 / 3] + [0.0] * 2)
    half = 1.96 * means.std() / np.sqrt(len(means))
    assert hi - lo == pytest.approx(2 * half, rel=0.25)
    # runs of the same sequence collapse: tripling every run changes nothing
    assert sequence_interval(rows * 3, "mpjpe_mm") == pytest.approx(sequence_interval(rows, "mpjpe_mm"))
    assert sequence_interval(rows[:3], "mpjpe_mm") == [0.0, 0.0]  # one sequence: no spread
    assert sequence_interval([{"sequence": "a", "e_root": None}], "e_root") is None
    wider = sequence_interval(rows, "s_inter", level=0.99)
    assert wider[0] <= lo and wider[1] >= hi


def test_evaluation_files_take_every_kth(tmp_path):
    for i in range(7):
        save_sequence(make_sequence(4, seed=i, with_object=False), tmp_path / f"s{i}.npz")
    assert len(evaluation_files(tmp_path)) == 7
    picked = evaluation_files(tmp_path, limit=3)
    assert [p.name for p in picked] == ["s0.npz", "s3.npz", "s6.npz"]
    with pytest.raises(KinpolyError, match="at least 1"):
        evaluation_files(tmp_path, limit=0)


def test_kinematic_result_contacts_come_from_a_kinematic_replay():
    seq = make_sequence(6, seed=2)
    obstacle = np.r_[seq.qpos[0, :2], 0.0, 1.0, 0.0, 0.0, 0.0]  # an obstacle where the humanoid stands
    result = kinematic_result(seq.qpos, "obstacle", None, obstacle)
    assert result.object_contact.shape == (6, 24) and result.object_contact[0].any()
    np.testing.assert_array_equal(result.object_pose, np.tile(obstacle, (6, 1)))
    far = kinematic_result(seq.qpos, "obstacle", None, obstacle + np.r_[50.0, 0, 0, 0, 0, 0, 0])
    assert not far.object_contact.any()
    assert kinematic_result(seq.qpos).object_pose is None


def test_cli_eval_bad_inputs_exit_2_naming_the_problem(setup, tmp_path, capsys):
    missing = tmp_path / "nope.pt"
    assert main(_args(setup, "posereg") + ["--posereg", str(missing)]) == 2
    assert f"{missing}: baseline checkpoint not found" in capsys.readouterr().err
    assert main(["eval", "--data", str(setup / "test"), "--methods", "kin_sl", "--sl-checkpoint", str(missing)]) == 2
    assert f"{missing}: checkpoint not found" in capsys.readouterr().err
    assert main(["eval", "--data", str(setup / "test"), "--methods", "kin_poly", "--uhc", "expert",
                 "--checkpoint", str(missing)]) == 2  # (without --checkpoint: the shipped kin_dyna.pt)
    assert f"{missing}: checkpoint not found" in capsys.readouterr().err
    assert main(_args(setup, "posereg,magic")) == 2
    assert "unknown method 'magic'" in capsys.readouterr().err
    assert main(_args(setup, "egopose") + ["--egopose", str(setup / "posereg")]) == 2
    assert "a posereg checkpoint was given for egopose" in capsys.readouterr().err
    assert main(_args(setup, "kin_sl") + ["--data", str(tmp_path / "empty")]) == 2
    assert "no such folder" in capsys.readouterr().err


def _failed(seq, sim_z=None, touching=(), frames=None, resets=(), box_moved=0.0):
    """A failed run of ``seq`` with the truth's poses simulated, its pelvis at ``sim_z`` (default the
    truth's), bodies ``touching`` (names) the object in ``frames`` (default all), the box moved along x."""
    sim = seq.qpos.copy()
    if sim_z is not None:
        sim[:, 2] = sim_z
    contact = np.zeros((seq.num_frames, len(MUJOCO_NAMES)), dtype=bool)
    for name, rows in touching:
        contact[rows, MUJOCO_NAMES.index(name)] = True
    pose = np.tile([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0], (seq.num_frames, 1))
    pose[:, 0] = np.linspace(0.0, box_moved, seq.num_frames)
    return EstimateResult(sim, seq.qpos, "chair", None, pose, contact, list(resets))


def test_failure_causes_follow_the_interaction_rules():
    from dataclasses import replace

    seq = make_sequence(20, seed=0)
    sit = replace(seq, meta={**seq.meta, "sit_frames": [5, 15]})
    assert failure_cause(sit, _failed(sit, resets=[7])) == {"cause": "reset", "first_reset": 7}
    assert failure_cause(sit, _failed(sit, sim_z=0.2))["cause"] == "fell"
    hover = failure_cause(sit, _failed(sit, sim_z=sit.qpos[:, 2] + 0.03))
    assert hover == {"cause": "hovers", "pelvis_above_truth_m": pytest.approx(0.03, abs=1e-3),
                     "targets_above_truth_m": 0.0, "root_offset_m": 0.0}
    assert failure_cause(sit, _failed(sit, touching=[("L_Hip", slice(8, 12))]))["cause"] == "one thigh"
    step = replace(seq, action="step")
    shin = failure_cause(step, _failed(step, touching=[("R_Knee", [4]), ("R_Toe", [9])]))
    assert shin["cause"] == "shin on the box" and shin["rise_m"] >= 0.0
    flat = failure_cause(step, _failed(step, sim_z=0.9, touching=[("R_Toe", [4]), ("R_Knee", [9])]))
    assert flat["cause"] == "no rise" and flat["rising_m_per_s"] == 0.0
    climbing = 0.9 + np.clip(np.arange(20) - 14, 0, None) * 0.2 / 30  # climbing at 0.2 m/s from frame 14 on
    late = failure_cause(step, _failed(step, sim_z=climbing, touching=[("R_Toe", [16])]))
    assert late["cause"] == "still rising" and late["rising_m_per_s"] == pytest.approx(0.2)
    truth_up = replace(step, qpos=step.qpos.copy())
    truth_up.qpos[12:, 2] += 0.3  # the truth stands 30 cm up from frame 12: the loop had 8 frames more
    assert failure_cause(truth_up, _failed(truth_up, sim_z=step.qpos[:, 2]))["frames_after_truth_rose"] == 8
    assert failure_cause(step, _failed(step))["cause"] == "shin on the box"  # no foot ever on the box
    # the leading ankle's height where the truth's is highest before it lands on the box
    stepping = replace(step, meta={**step.meta, "first_foot": "L", "step_frame": 10})
    ankle = seq.clip().joint_positions()[:11, MUJOCO_NAMES.index("L_Ankle"), 2]
    edge = failure_cause(stepping, _failed(stepping))["ankle_at_edge_m"]
    assert edge == {k: pytest.approx(ankle.max(), abs=1e-3) for k in ("truth", "targets", "sim")}
    push = replace(seq, action="push")
    hands = [("R_Hand", [0])]  # touched at frame 0: it moved 4 cm since
    assert failure_cause(push, _failed(push, touching=hands, box_moved=0.04)) == {"cause": "box still", "box_moved_m": 0.04}
    late = failure_cause(push, _failed(push, touching=[("R_Hand", [10])], box_moved=0.04))  # half of it before the touch
    assert late == {"cause": "box still", "box_moved_m": pytest.approx(0.02, abs=1.5e-3)}
    avoid = replace(seq, action="avoid", meta={**seq.meta, "end_pos": list(seq.qpos[-1, :3] + [0.7, 0.0, 0.0])})
    assert failure_cause(avoid, _failed(avoid, touching=[("L_Hand", [3])])) == {"cause": "hit the obstacle"}
    assert failure_cause(avoid, _failed(avoid)) == {"cause": "far from the end", "end_error_m": pytest.approx(0.7)}


def test_the_shipped_per_scene_controllers_are_there_and_load():
    from kinpoly.cli.main import SHIPPED_UHC_FOR
    from kinpoly.scene.objects import OBJECT_CLASSES
    from kinpoly.uhc.evaluate import load_controller

    for cls, path in SHIPPED_UHC_FOR.items():
        assert cls in OBJECT_CLASSES and path.is_file(), (cls, path)
        assert type(load_controller(str(path))).__name__ == "GaussianPolicy"


def test_a_kinematic_policy_per_object_class_estimates_its_scenes(setup, capsys, monkeypatch):
    import kinpoly.evaluation as evaluation
    from kinpoly.kin.supervised import export_policies
    from kinpoly.scene.objects import for_object_class

    assert for_object_class("one", "chair") == "one"
    pick = {None: "default", "chair": "seated"}
    assert [for_object_class(pick, c) for c in ("chair", None, "", "step_box")] == [
        "seated", "default", "default", "default"]
    seated = export_policies(setup / "kin", setup / "seated.pt")
    loaded, seen = {}, []

    def load(path):
        out = evaluation_load(path)
        loaded[id(out[0])] = str(path)
        return out

    def run(init, step, controller, *args, **kw):
        seen.append((kw["object_class"], loaded[id(init)]))
        return real_estimate(init, step, controller, *args, **kw)

    evaluation_load, real_estimate = evaluation.load_policies, evaluation.estimate
    monkeypatch.setattr(evaluation, "load_policies", load)
    monkeypatch.setattr(evaluation, "estimate", run)
    assert main(_args(setup, "kin_poly") + ["--json", "--kin-for", f"chair={seated}"]) == 0
    assert dict(seen) == {"chair": str(seated), None: str(setup / "kin")}  # the sit's chair, the walk's default
    seen.clear()
    assert main(_args(setup, "kin_poly") + ["--json"]) == 0  # --checkpoint given: no shipped per-scene policy
    assert dict(seen) == {"chair": str(setup / "kin"), None: str(setup / "kin")}
    capsys.readouterr()
    assert main(_args(setup, "kin_poly") + ["--kin-for", "table=x.pt"]) == 2
    assert "--kin-for takes CLASS=CKPT" in capsys.readouterr().err
    with pytest.raises(KinpolyError, match="one baseline file"):
        evaluation.method_runner("posereg", {None: setup / "posereg"})


def test_the_shipped_per_scene_policies_are_there_and_load_and_apply_by_default():
    from kinpoly.cli.main import SHIPPED_KIN, SHIPPED_KIN_FOR, _kin_for_paths, shipped_policies
    from kinpoly.kin.supervised import load_policies
    from kinpoly.scene.objects import OBJECT_CLASSES

    for cls, path in SHIPPED_KIN_FOR.items():
        assert cls in OBJECT_CLASSES and path.is_file(), (cls, path)
        assert load_policies(path)[2].__class__.__name__ == "DynaConfig"
    assert _kin_for_paths(None, False) == {c: str(p) for c, p in SHIPPED_KIN_FOR.items()}
    assert _kin_for_paths(["none", "step_box=x.pt"], False) == {"step_box": "x.pt"}
    assert _kin_for_paths(None, True) == {}
    assert shipped_policies() == {None: str(SHIPPED_KIN), **_kin_for_paths(None, False)}  # as eval's default
