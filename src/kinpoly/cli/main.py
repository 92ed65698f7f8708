"""The ``kinpoly`` command: one subcommand per user task, thin over the library layers.

Every subcommand prints human-readable text, or one JSON object with ``--json`` (long ones then drop
their progress bar unless ``--progress`` keeps it, on stderr). A user error (bad file,
wrong shape, unknown skeleton, ...) prints ``error: <file>: <problem>`` without a traceback and exits 2.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from kinpoly.errors import KinpolyError


def _print(result: dict, as_json: bool) -> None:
    if as_json:
        print(json.dumps(result))
    else:
        for key, value in result.items():
            print(f"{key:>14}: {value}")


# -- humanoid ----------------------------------------------------------------------------------
def cmd_humanoid_info(args) -> None:
    from kinpoly.humanoid.mjcf import build_mjcf, humanoid_summary

    if args.xml:
        from kinpoly.motion.fileio import atomic_path

        with atomic_path(args.xml) as tmp:
            tmp.write_text(build_mjcf())
    _print(humanoid_summary(), args.json)


# -- motion ------------------------------------------------------------------------------------
def cmd_motion_info(args) -> None:
    from kinpoly.motion.io import load_motion

    clip = load_motion(args.file, fps=args.fps)
    info = clip.info()
    if not args.json:
        info["lowest_foot_z_m"] = round(float(clip.foot_lowest_z()[0]), 4)
        info.update({k: v for k, v in clip.meta.items() if not isinstance(v, list)})
    _print(info, args.json)


def cmd_motion_convert(args) -> None:
    from kinpoly.motion.io import load_motion, save_motion
    from kinpoly.motion.retarget import read_bvh_clip

    src = Path(args.input)
    if args.skeleton and src.suffix.lower() == ".bvh":
        clip = read_bvh_clip(src, skeleton=args.skeleton, fps=args.fps)
    else:
        clip = load_motion(src, fps=args.fps)
    save_motion(clip, args.output, fmt=args.format)
    _print({"input": str(src), "output": str(args.output), **clip.info()}, args.json)


def cmd_motion_index(args) -> None:
    from kinpoly.motion.library import MotionLibrary

    lib = MotionLibrary(args.dir, cache_dir=args.cache, fps=args.fps).index(progress=_progress(args))
    result = lib.summary()
    if args.split_by:
        test_values = args.test.split(",") if args.test else None
        train, test = lib.split(args.split_by, test_values, args.test_fraction)
        result.update({"split_by": args.split_by, "train": len(train), "test": len(test),
                       "test_values": sorted({e.get(args.split_by) for e in test})})
    if args.out:
        lib.save_index(args.out)
        result["index"] = str(args.out)
    for err in lib.errors if not args.json else []:
        print(f"skipped: {err.error}", file=sys.stderr)
    _print(result, args.json)


# -- sim / metrics -----------------------------------------------------------------------------
def cmd_sim_replay(args) -> None:
    from kinpoly.metrics.plausibility import replay_plausibility
    from kinpoly.motion.io import load_motion

    _print(replay_plausibility(load_motion(args.clip)), args.json)


def cmd_metrics(args) -> None:
    from kinpoly.metrics.plausibility import compare_motions
    from kinpoly.motion.io import load_motion
    from kinpoly.viz.plots import plot_comparison

    pred, gt = load_motion(args.pred), load_motion(args.gt)
    result = compare_motions(pred, gt, action=args.action)
    if args.plots:
        result["plots"] = [str(p) for p in plot_comparison(pred, gt, args.plots)]
    _print(result, args.json)


# -- uhc -----------------------------------------------------------------------------------------
def _train_split(args) -> tuple[list, list]:
    """The train clips (loaded) and the test entries of ``--data`` split as ``--split-by``/``--test`` say."""
    from kinpoly.motion.library import MotionLibrary

    lib = MotionLibrary(args.data, cache_dir=args.cache).index(progress=_progress(args))
    train, test = lib.split(args.split_by, args.test.split(",") if args.test else None, args.test_fraction)
    return [lib.load(e.path) for e in train], test


def cmd_uhc_train(args) -> None:
    """PPO training of the controller on the train split of a motion folder (resumable)."""
    from dataclasses import replace

    from kinpoly.uhc.train import PolicyConfig, TrainConfig, Trainer

    clips, test = _train_split(args)
    config = None
    if not args.resume:
        config = TrainConfig(n_envs=args.envs, iterations=args.iterations or 1000, seed=args.seed,
                             policy=PolicyConfig(kind=args.policy))
        config = replace(config, env=replace(config.env, nthread=args.threads),
                         ppo=replace(config.ppo, batch_size=args.batch))
    if args.init:
        config = None  # the weights' own config (their network shapes)
    trainer = Trainer(clips, args.run, config, resume=args.resume, progress=_progress(args), workers=args.workers,
                      ray_address=args.ray_address, init=args.init)
    if (args.resume or args.init) and args.iterations:
        trainer.config.iterations = args.iterations  # a resumed run may be given a new total
    try:
        history = trainer.train(max_minutes=args.minutes)
    finally:
        trainer.close()
    last = history[-1] if history else {}
    _print({"run": str(args.run), "train_clips": len(clips), "test_clips": len(test),
            "iteration": trainer.iteration, "workers": trainer.config.workers, "mean_reward": last.get("mean_reward"),
            "samples_per_s": last.get("samples_per_s")}, args.json)


def cmd_uhc_distill(args) -> None:
    """Train the controller by DAgger from the model-based teacher (checkpoints in --run; --resume)."""
    from dataclasses import asdict, replace

    import torch

    from kinpoly.scene.sequence import load_sequences
    from kinpoly.uhc.distill import DistillConfig, Distiller
    from kinpoly.uhc.train import PolicyConfig

    if args.threads:
        torch.set_num_threads(args.threads)  # the updates too: two runs on two cores do not contend
    saved = _saved_distill_config(args.run) if args.resume else None  # (a bad run folder fails before the indexing)
    clips, test = _train_split(args)
    scenes = load_sequences(args.scenes) if args.scenes else []
    config = None
    if not args.resume:
        config = DistillConfig(n_envs=args.envs, iterations=args.iterations or 400, seed=args.seed,
                               policy=PolicyConfig(kind=args.policy), scene_envs=args.scene_envs)
        if args.lr is not None:
            config = replace(config, lr=args.lr)
        if args.expert_decay is not None:
            config = replace(config, expert_decay_iterations=args.expert_decay)
        if args.action_noise is not None:
            config = replace(config, action_noise=args.action_noise)
        if args.heading_copies is not None:
            config = replace(config, heading_copies=args.heading_copies)
        if args.mirror:
            config = replace(config, mirror=True)
        if args.weight_average is not None:
            config = replace(config, weight_average=args.weight_average)
        if args.hard_fraction is not None:
            config = replace(config, hard_fraction=args.hard_fraction)
        config = replace(config, env=replace(config.env, nthread=args.threads, tip_fraction=args.tip_fraction,
                                             tip_max_deg=args.tip_deg),
                         expert=replace(config.expert, residual_down=_residual_down(args)))
        if args.loop_scenes:
            # the loop of estimate's defaults, recorded so that a resumed run keeps it when the defaults change
            config = replace(config, loop_frames=args.loop_frames, loop_scenes=args.loop_scenes,
                             loop_kin=_shipped(args.loop_kin, SHIPPED_KIN, "kinematic policy", "`kinpoly kin train`"),
                             loop_estimate=asdict(_distill_loop_config(config)))
    loop = _loop_labeller(config if config is not None else saved)
    distiller = Distiller(clips, args.run, config, resume=args.resume, progress=_progress(args), scenes=scenes,
                          init=args.init, loop=loop)
    if args.resume and args.iterations:
        distiller.config.iterations = args.iterations
    try:
        history = distiller.train(max_minutes=args.minutes)
    finally:
        distiller.close()
    last = history[-1] if history else {}
    _print({"run": str(args.run), "train_clips": len(clips), "test_clips": len(test),
            "scene_sequences": len(scenes), "iteration": distiller.iteration, "bc_loss": last.get("bc_loss"),
            "mean_reward": last.get("mean_reward"), "samples_per_s": last.get("samples_per_s")}, args.json)


def _saved_distill_config(run):
    """The distillation config saved in a run folder's checkpoint (a KinpolyError without one)."""
    import torch

    from kinpoly.uhc.distill import distill_config_from_dict

    ckpt = Path(run) / "checkpoint.pt"
    if not ckpt.is_file():
        raise KinpolyError("no checkpoint.pt to resume from", run)
    saved = torch.load(ckpt, weights_only=False, map_location="cpu")
    if "distill" not in saved:
        raise KinpolyError("not a distillation run (no 'distill' config in its checkpoint)", ckpt)
    return distill_config_from_dict(saved["distill"])


def _distill_loop_config(config):
    """The ``EstimateConfig`` of a distillation config's loop: the recorded one, or (none recorded) estimate's
    defaults with the residual limited as the teacher plans it."""
    from kinpoly.estimate import EstimateConfig

    if config.loop_estimate is not None:
        return EstimateConfig(**config.loop_estimate)
    return EstimateConfig(residual_down=config.expert.residual_down)


def _loop_labeller(config):
    """The closed loop's labeller of a distillation config (``loop_frames`` > 0), else None."""
    if not config.loop_frames:
        return None
    from kinpoly.loop_labels import LoopLabeller
    from kinpoly.scene.sequence import load_sequences

    return LoopLabeller(load_sequences(config.loop_scenes), config.loop_kin, config.expert, config.action_noise,
                        config.seed + 7, _distill_loop_config(config))


#: ``kin train --mode init``'s defaults: updates and windows per update (docs/RESULTS.md, *pi_init on its own loss*)
INIT_ITERATIONS, INIT_BATCH = 8000, 64


def cmd_kin_train(args) -> None:
    """Training of the kinematic policy on a folder of egocentric sequences: supervised (Alg. 1),
    dynamics-regulated (Alg. 2), or pi_init alone (ours)."""
    from dataclasses import replace

    import torch

    from kinpoly.kin.networks import NetworkConfig
    from kinpoly.kin.supervised import SLConfig, SupervisedTrainer

    if args.threads:
        torch.set_num_threads(args.threads)
    if args.mode == "dyna":
        return _kin_train_dyna(args)
    config = None
    if not args.resume:
        if args.init and args.small:
            raise KinpolyError("--small sizes a fresh network; a run with --init takes its sizes from that checkpoint")
        network = NetworkConfig()
        if args.small:
            network = replace(network, step_hidden=256, step_mlp=(256, 128), init_hidden=128, init_mlp=(128,))
        init_only = args.mode == "init"
        config = SLConfig(iterations=args.iterations or (INIT_ITERATIONS if init_only else SLConfig().iterations),
                          seed=args.seed, network=network, init_only=init_only,
                          batch_size=args.batch or (INIT_BATCH if init_only else SLConfig().batch_size),
                          init=args.init, loss=_loss_weights(args.loss),
                          validate_every=args.check_every or 0, validate_sequences=args.check_sequences)
        if config.validate_every:
            config.uhc = _shipped(args.uhc, SHIPPED_UHC, "controller", "`kinpoly uhc distill`")
    trainer = SupervisedTrainer(args.data, args.run, config, resume=args.resume, progress=_progress(args))
    if args.resume and args.iterations:
        trainer.config.iterations = args.iterations
    history = trainer.train(max_minutes=args.minutes)
    last = history[-1] if history else {}
    _print({"run": str(args.run), "sequences": len(trainer.bank), "step": trainer.step, "loss": last.get("loss"),
            "frames_per_s": last.get("frames_per_s"), "best": trainer.best}, args.json)


def _named_weights(items: list[str] | None, option: str, names, cls):
    """``--OPTION NAME=W`` items as ``cls(**{NAME: W})`` (the others at their defaults)."""
    weights = {}
    for item in items or []:
        name, _, value = item.partition("=")
        try:
            if name not in names:
                raise ValueError(name)
            weights[name] = float(value)
        except ValueError:
            raise KinpolyError(f"--{option} {item!r}: expected NAME=WEIGHT with NAME one of "
                               f"{', '.join(names)}") from None
    return cls(**weights)


def _loss_weights(items: list[str] | None):
    """``--loss NAME=W`` options as ``LossWeights``."""
    from kinpoly.kin.supervised import LOSS_TERMS, LossWeights

    return _named_weights(items, "loss", LOSS_TERMS, LossWeights)


def _kin_train_dyna(args) -> None:
    from kinpoly.kin.dyna import REWARD_TERMS, DynaConfig, DynaRewardWeights, DynaTrainer

    config = None
    if not args.resume:
        if not args.init and args.small:
            raise KinpolyError("--small sizes a fresh network; a dynamics-regulated run takes its sizes from --init")
        config = DynaConfig(iterations=args.iterations or DynaConfig().iterations, seed=args.seed, rl=not args.no_rl,
                            uhc=_shipped(args.uhc, SHIPPED_UHC, "controller", "`kinpoly uhc distill`"),
                            uhc_for=_uhc_for_paths(args, bool(args.uhc)),
                            init=args.init, loss=_loss_weights(args.loss), num_envs=args.envs,
                            rollout_updates=args.rollout_updates,
                            terminate_gt_m=args.terminate_gt, sl_epochs=args.sl_epochs,
                            sl_correction=args.sl_correction, weight_average=args.weight_average,
                            validate_sequences=args.check_sequences, sim_heading=args.sim_heading,
                            start=_start(args), check_data=args.check_data, residual_down=_residual_down(args),
                            root_momentum=args.root_momentum or 0.0,
                            floor_contact_time=args.floor_contact_time,
                            contact_margin=DynaConfig().contact_margin if args.contact_margin is None
                            else args.contact_margin,
                            object_input=args.object_input or DynaConfig().object_input,
                            object_placement=args.object_placement or DynaConfig().object_placement,
                            reward_weights=_named_weights(args.reward, "reward", REWARD_TERMS, DynaRewardWeights),
                            validate_every=DynaConfig().validate_every if args.check_every is None else args.check_every)
    trainer = DynaTrainer(args.data, args.run, config, resume=args.resume, progress=_progress(args),
                          workers=args.workers, ray_address=args.ray_address)
    if args.resume and args.iterations:
        trainer.config.iterations = args.iterations
    history = trainer.train(max_minutes=args.minutes)
    last = history[-1] if history else {}
    _print({"run": str(args.run), "iteration": trainer.iteration, "samples": trainer.samples,
            "reward": last.get("reward"), "sl_loss": last.get("sl_loss"), "samples_per_s": last.get("samples_per_s"),
            "best": trainer.best}, args.json)


def cmd_kin_export(args) -> None:
    """The kinematic policy of a run (or the average of several checkpoints of one run, or with
    ``--ensemble`` several policies as one ensemble; ``--member K``: member K of an ensemble) as a small
    fp16 file (for checkpoints/kin/)."""
    from kinpoly.kin.supervised import export_ensemble, export_member, export_policies

    if args.member is not None:
        if len(args.checkpoint) != 1 or args.ensemble or args.metrics:
            raise KinpolyError("--member takes one ensemble file, without --ensemble or --metrics")
        out = export_member(args.checkpoint[0], args.member, args.out)
    else:
        export = export_ensemble if args.ensemble else export_policies
        out = export(args.checkpoint, args.out, **_metrics_extra(args.metrics))
    _print({"output": str(out), "bytes": out.stat().st_size}, args.json)


def _metrics_extra(path: str | None) -> dict:
    if not path:
        return {}
    try:
        return {"metrics": json.loads(Path(path).read_text())}
    except (OSError, json.JSONDecodeError) as exc:
        raise KinpolyError(f"cannot read metrics JSON ({exc})", path) from None


def cmd_uhc_export(args) -> None:
    """The networks of a run as a small fp16 file (for shipping in checkpoints/ and evaluation)."""
    from kinpoly.uhc.train import export_weights

    out = export_weights(args.checkpoint, args.out, **_metrics_extra(args.metrics))
    _print({"output": str(out), "bytes": out.stat().st_size}, args.json)


def cmd_uhc_curve(args) -> None:
    from kinpoly.viz.plots import plot_training_curve

    _print({"output": str(plot_training_curve(args.run, args.out))}, args.json)


def cmd_uhc_eval(args) -> None:
    """Each clip from its first frame with the mean action; per-clip rows and the summary."""
    from kinpoly.motion.io import MOTION_SUFFIXES, load_motion
    from kinpoly.uhc.evaluate import evaluate_clip, heading_variants, load_controller, summarize
    from kinpoly.viz.render import render_mp4

    if args.torch and args.fast:
        raise KinpolyError("--torch and --fast exclude each other")
    files = []
    for item in map(Path, args.data):
        if item.is_dir():
            files += sorted(p for p in item.rglob("*") if p.suffix.lower() in MOTION_SUFFIXES)
        else:
            files.append(item)
    policy = load_controller(args.checkpoint)
    if not args.torch:
        from kinpoly.uhc.fast import controller_mean
        policy = controller_mean(policy)
    results = [evaluate_clip(policy, clip) for f in files for clip in heading_variants(load_motion(f), args.headings)]
    summary = {**summarize(results), "headings": args.headings}
    if args.render:
        render_mp4([load_motion(files[0]), results[0].simulated], args.render, progress=_progress(args))
        summary["video"] = str(args.render)
    if args.json:
        print(json.dumps({**summary, "per_clip": [r.row() for r in results]}))
    else:
        for r in results:
            print(json.dumps(r.row()))
        _print(summary, False)


# -- baselines / eval --------------------------------------------------------------------------
def cmd_baselines_train(args) -> None:
    """Supervised training of a baseline (PoseReg, or EgoPose by behaviour cloning), resumable."""
    import torch

    from kinpoly.baselines import BaselineConfig, BaselineTrainer

    torch.set_num_threads(args.threads)
    config = None
    if not args.resume:
        hidden, mlp = (128, (128,)) if args.small else (256, (256, 128))
        config = BaselineConfig(method=args.method, hidden=args.hidden or hidden, mlp=mlp, seed=args.seed,
                                batch_size=args.batch, iterations=args.iterations or BaselineConfig().iterations)
    trainer = BaselineTrainer(args.data, args.run, config, resume=args.resume, progress=_progress(args))
    if args.resume and args.method != trainer.config.method:
        raise KinpolyError(f"the run is a {trainer.config.method} run, not {args.method}", args.run)
    if args.resume and args.iterations:
        trainer.config.iterations = args.iterations
    history = trainer.train(max_minutes=args.minutes)
    last = history[-1] if history else {}
    _print({"run": str(args.run), "method": trainer.config.method, "sequences": len(trainer.bank),
            "step": trainer.step, "loss": last.get("loss"), "frames_per_s": last.get("frames_per_s")}, args.json)


def cmd_baselines_export(args) -> None:
    """A baseline run as a small fp16 file (for checkpoints/baselines/)."""
    from kinpoly.baselines import export_baseline

    out = export_baseline(args.checkpoint, args.out, **_metrics_extra(args.metrics))
    _print({"output": str(out), "bytes": out.stat().st_size}, args.json)


def cmd_eval(args) -> None:
    """The paper's Table 1/2 over a folder of test sequences: one row per method, JSON or markdown."""
    import torch

    from kinpoly.evaluation import KINEMATIC, START_JITTER, evaluate, markdown_table, method_runner

    torch.set_num_threads(1)  # the loops run one frame at a time, where one core is fastest
    methods = [m for m in args.methods.split(",") if m]
    sl = args.sl_checkpoint or str(SHIPPED_KIN_SL)
    kin_for = _kin_for_paths(args.kin_for, bool(args.checkpoint))
    kin_poly = args.checkpoint or str(SHIPPED_KIN)
    checkpoints = {"kin_poly": {None: kin_poly, **kin_for} if kin_for else kin_poly, "dyna_no_rl": args.dyna_no_rl or str(SHIPPED_KIN_NO_RL),
                   "kin_sl": sl, "sl_post": sl,
                   "posereg": args.posereg or str(SHIPPED_BASELINES / "posereg.pt"),
                   "egopose": args.egopose or str(SHIPPED_BASELINES / "egopose.pt")}
    controller = _controllers(args) if any(m not in KINEMATIC for m in methods) else None
    jitter = START_JITTER if args.start_jitter is None else args.start_jitter
    if not (np.isfinite(jitter) and jitter >= 0):
        raise KinpolyError(f"--start-jitter must be a finite number >= 0, got {jitter}")
    if args.retries < 0:
        raise KinpolyError(f"--retries must be >= 0, got {args.retries}")
    runners = {m: method_runner(m, checkpoints.get(m), controller, jitter, _loop_config(args)) for m in methods}
    report = evaluate(args.data, runners, limit=args.limit, progress=_progress(args), clean=args.clean_inputs,
                      repeats=args.repeats, workers=args.workers)
    print(json.dumps(report) if args.json else markdown_table(report))


# -- data --------------------------------------------------------------------------------------
def cmd_data_import_kinpoly(args) -> None:
    from kinpoly.scene.kinpoly_dataset import import_kinpoly_dataset

    result = import_kinpoly_dataset(args.pkl, args.meta, args.out, overwrite=args.overwrite)
    _print(result if args.json else {k: v for k, v in result.items() if not isinstance(v, (list, dict))},
           args.json)


def cmd_data_synth(args) -> None:
    from kinpoly.scene.sequence import ACTIONS
    from kinpoly.synth.build import SynthConfig, build_dataset

    actions = tuple(args.actions.split(",")) if args.actions else ACTIONS
    cfg = SynthConfig(per_action=args.per_action, seed=args.seed, actions=actions, clean=args.clean,
                      test_styles=tuple(args.test_styles.split(",")), val_fraction=args.val_fraction,
                      val_styles=tuple(args.val_styles.split(",")) if args.val_styles else (),
                      speed=args.speed)
    index = build_dataset(args.source, args.out, cfg, overwrite=args.overwrite, progress=_progress(args))
    counts = {}
    for row in index["rows"]:
        key = f"{row['action']}/{row['split']}"
        counts[key] = counts.get(key, 0) + 1
    _print({"out": str(args.out), "sequences": index["sequences"], "counts": counts,
            "shortfall": index["shortfall"], "skipped_sources": len(index["skipped_sources"])}, args.json)


def cmd_data_stats(args) -> None:
    from kinpoly.scene.sequence import load_sequence, sequence_files
    from kinpoly.scene.stats import dataset_stats, object_centred_camera_paths

    seqs = [load_sequence(p) for p in sequence_files(args.dir)]
    stats = dataset_stats(seqs)
    if args.plot:
        from kinpoly.viz.plots import plot_trajectory_overview

        paths: dict = {}
        for s in seqs:
            paths.setdefault(s.action, []).append(object_centred_camera_paths(s))
        stats["plot"] = str(plot_trajectory_overview(paths, args.plot))
    if args.json:
        print(json.dumps(stats))
        return
    print(f"{'action':>8} {'count':>6} {'synthetic':>9} {'speed mean':>10} {'min':>6} {'max':>6} {'std':>6}")
    for action, row in stats["per_action"].items():
        print(f"{action:>8} {row['count']:>6} {row['synthetic']:>9} {row['speed_mean']:>10.3f} "
              f"{row['speed_min']:>6.3f} {row['speed_max']:>6.3f} {row['speed_std']:>6.3f}")
    if args.plot:
        print(f"plot: {stats['plot']}")


#: the shipped weights, inside the package (``kinpoly/checkpoints``; the top-level ``checkpoints`` of a
#: checkout links to it): an installed wheel carries every file the commands load by default (pyproject's
#: package data), the rest of the record stays in the source tree
SHIPPED = Path(__file__).resolve().parents[1] / "checkpoints"
#: the shipped default controller
SHIPPED_UHC = SHIPPED / "uhc" / "uhc_loop.pt"


def cmd_data_validate(args) -> None:
    checkpoint = args.checkpoint or (SHIPPED_UHC if SHIPPED_UHC.is_file() else None)
    if checkpoint is None:
        raise KinpolyError("no controller checkpoint: pass --checkpoint RUN_OR_CKPT (train one with "
                           "`kinpoly uhc train`); without a controller the physics check cannot run")
    from kinpoly.uhc.validate import validate_dataset

    result = validate_dataset(args.dir, checkpoint, progress=_progress(args),
                              checkpoint_for=_uhc_for_paths(args, bool(args.checkpoint)))
    if args.json:
        print(json.dumps(result))
        return
    for row in result["rows"]:
        print(json.dumps(row))
    _print({k: v for k, v in result.items() if k != "rows"}, False)


# -- render / demo -----------------------------------------------------------------------------
def cmd_render(args) -> None:
    from kinpoly.motion.io import load_motion
    from kinpoly.scene.sequence import FORMAT, load_sequence
    from kinpoly.viz.render import render_mp4

    clips, objects, object_poses = [], [], []
    for path in args.clips:
        if path.endswith(".npz") and _npz_format(path) == FORMAT:  # an egocentric sequence: with its object
            seq = load_sequence(path)
            clips.append(seq.clip())
            if seq.object_class and not objects:
                objects.append(seq.scene_object())
                object_poses.append(_moving(seq.object_pose))
        else:
            clips.append(load_motion(path))
    extra = [_parse_object(spec, i) for i, spec in enumerate(args.object or ())]
    out = render_mp4(clips, args.output, width=args.width, height=args.height, egocentric=args.egocentric,
                     progress=_progress(args), objects=tuple(objects + extra),
                     object_poses=tuple(object_poses + [None] * len(extra)))
    _print({"output": str(out), "frames": max(c.num_frames for c in clips)}, args.json)


def _moving(poses: np.ndarray) -> np.ndarray | None:
    """An object's per-frame poses (T, 7) for rendering, or None when it never moves (it stays at its
    model pose)."""
    return poses if np.ptp(poses, axis=0).max() > 1e-9 else None


def _npz_format(path: str) -> str:
    from kinpoly.motion.fileio import load_npz

    data = load_npz(path)
    return str(data["format"]) if "format" in data else ""


def _parse_object(spec: str, index: int = 0):
    """``CLASS:x,y[,yaw_deg]`` -> a scene object on the floor at (x, y), turned by yaw about z."""
    from kinpoly.geometry.rotations import quat_from_yaw
    from kinpoly.scene.objects import OBJECT_CLASSES, make_object

    cls, _, where = spec.partition(":")
    try:
        values = [float(v) for v in where.split(",")] if where else [0.0, 0.0]
    except ValueError:
        values = []
    if cls not in OBJECT_CLASSES or len(values) not in (2, 3):
        raise KinpolyError(f"bad --object {spec!r}: expected CLASS:x,y[,yaw_deg] with CLASS one of "
                           f"{', '.join(OBJECT_CLASSES)}")
    yaw = np.deg2rad(values[2]) if len(values) == 3 else 0.0
    quat = tuple(quat_from_yaw(np.array([yaw]))[0])
    return make_object(cls, (values[0], values[1], 0.0), quat, name=f"{cls}_{index}")


#: the shipped kinematic policies: dynamics-regulated (Alg. 2; what estimate/demo run), the same without
#: its RL part (Table 2's ablation) and the supervised one (Alg. 1) they started from
SHIPPED_KIN = SHIPPED / "kin" / "kin_dyna.pt"
SHIPPED_KIN_NO_RL = SHIPPED_KIN.with_name("kin_dyna_no_rl.pt")
SHIPPED_KIN_SL = SHIPPED_KIN.with_name("kin_sl.pt")
#: the shipped baselines (posereg.pt, egopose.pt), from `kinpoly baselines train` + `export`
SHIPPED_BASELINES = SHIPPED / "baselines"


def _progress(args) -> bool:
    """Whether to show a progress bar (on stderr): always for text output, with ``--json`` on request."""
    return args.progress or not args.json


def _shipped(path: str | None, shipped: Path, what: str, train_hint: str) -> str:
    if path:
        return path
    if not shipped.is_file():
        raise KinpolyError(f"no {what} given and none shipped at {shipped}: pass one (train it with {train_hint})")
    return str(shipped)


#: ours: the shipped kinematic policies of particular scenes (object class -> file), used where no policy is
#: given: the default policy's last supervised pass left the sit-downs out and still loses some in the loop
SHIPPED_KIN_FOR: dict[str, Path] = {"chair": SHIPPED_KIN.with_name("kin_dyna_chair.pt")}

#: ours: the shipped controllers of particular scenes (object class -> file), used where --uhc is not given
SHIPPED_UHC_FOR: dict[str, Path] = {"step_box": SHIPPED_UHC.with_name("uhc_loop_step.pt"),
                                     "push_box": SHIPPED_UHC.with_name("uhc_loop_push.pt")}


def _uhc_for_paths(args, default_given: bool) -> dict[str, str]:
    """Object class -> controller file of the ``--uhc-for CLASS=CKPT`` entries, starting from the shipped
    :data:`SHIPPED_UHC_FOR` unless the default controller was given (``default_given``); ``--uhc-for
    none`` drops the entries before it."""
    return _for_paths(args.uhc_for, "--uhc-for", SHIPPED_UHC_FOR, default_given)


def _kin_for_paths(items: list[str] | None, default_given: bool) -> dict[str, str]:
    """Object class -> kinematic-policy file of the ``--kin-for CLASS=CKPT`` entries, starting from the
    shipped :data:`SHIPPED_KIN_FOR` unless the default policy was given (``default_given``); ``--kin-for
    none`` drops the entries before it."""
    return _for_paths(items, "--kin-for", SHIPPED_KIN_FOR, default_given)


def _for_paths(items: list[str] | None, flag: str, shipped: dict[str, Path], default_given: bool) -> dict[str, str]:
    """The per-scene files of ``flag``'s ``CLASS=CKPT`` / ``none`` items over ``shipped`` (see the two above)."""
    from kinpoly.scene.objects import OBJECT_CLASSES

    entries = {} if default_given else {c: str(p) for c, p in shipped.items()}
    for item in items or []:
        if item == "none":
            entries = {}
            continue
        cls, sep, path = item.partition("=")
        if not sep or cls not in OBJECT_CLASSES or not path:
            raise KinpolyError(f"{flag} takes CLASS=CKPT with CLASS one of {', '.join(OBJECT_CLASSES)}, or "
                               f"'none'; got {item!r}")
        entries[cls] = path
    return entries


def shipped_policies() -> dict:
    """The shipped dynamics-regulated policies as ``kinpoly eval``'s ``kin_poly`` loads them by default: object
    class -> file, the ``None`` entry (:data:`SHIPPED_KIN`) for every other scene (for the benchmarks)."""
    return {None: str(SHIPPED_KIN), **_kin_for_paths(None, default_given=False)}


def shipped_controllers(uhc: str | None = None):
    """``uhc``'s controller for every scene or, without one, the shipped ones per scene (:data:`SHIPPED_UHC`,
    :data:`SHIPPED_UHC_FOR`), as ``kinpoly eval`` loads them by default (for the benchmarks)."""
    from kinpoly.uhc.evaluate import load_controllers

    return load_controllers(uhc or SHIPPED_UHC, None if uhc else {c: str(p) for c, p in SHIPPED_UHC_FOR.items()})


def _controllers(args):
    """The controller of ``--uhc`` (default: the shipped one), or, with ``--uhc-for CLASS=CKPT`` entries
    (and, without ``--uhc``, the shipped :data:`SHIPPED_UHC_FOR`), a dict of object class -> controller
    whose ``None`` entry simulates every other scene (``uhc.evaluate.controller_for``); ``--uhc-for none``
    drops the shipped entries."""
    from kinpoly.uhc.evaluate import load_controllers

    return load_controllers(_shipped(args.uhc, SHIPPED_UHC, "controller", "`kinpoly uhc distill`"),
                            _uhc_for_paths(args, bool(args.uhc)))


def _estimator(args, object_class: str | None = None):
    """pi_init, pi_step and the controller of ``--kin``/``--kin-for``/``--uhc``/``--uhc-for`` (default: the
    shipped ones) for a scene with ``object_class``, on one torch thread: the loop runs one frame at a time,
    where one core is fastest (and what the FPS claims)."""
    import torch

    from kinpoly.kin.supervised import load_policies
    from kinpoly.uhc.evaluate import controller_for

    torch.set_num_threads(1)
    kin = _kin_for_paths(args.kin_for, bool(args.kin)).get(object_class or None)
    init, step, _ = load_policies(kin or _shipped(args.kin, SHIPPED_KIN, "kinematic policy", "`kinpoly kin train`"))
    return init, step, controller_for(_controllers(args), object_class)


def _render_estimate(clips: list, result, out, args) -> None:
    """MP4 of ``clips`` (ending with the estimate) with the estimate's object moving as simulated."""
    from kinpoly.viz.render import render_mp4

    obj = result.scene_object()
    render_mp4(clips, out, width=args.width, height=args.height, progress=_progress(args),
               objects=() if obj is None else (obj,),
               object_poses=() if obj is None else (_moving(result.object_pose),))


def cmd_estimate(args) -> None:
    """Camera trajectory (+ object) -> simulated full-body motion, by the kinematic policy and the controller."""
    from kinpoly.estimate import estimate, estimate_sequence_inputs, result_metrics
    from kinpoly.motion.clip import MotionClip
    from kinpoly.motion.io import save_motion
    from kinpoly.scene.sequence import load_sequence
    from kinpoly.scene.trajectory_io import load_camera_trajectory

    if bool(args.sequence) == bool(args.camera):
        raise KinpolyError("give either --camera TRAJ (with --object for an object) or --sequence SEQ.npz")
    seq = None
    if args.sequence:
        seq = load_sequence(args.sequence)
        inputs = estimate_sequence_inputs(seq)
    else:
        inputs = {"camera": load_camera_trajectory(args.camera, fmt=args.camera_format).pose}
        if args.object:
            obj = _parse_object(args.object)
            inputs.update(object_class=args.object.partition(":")[0], object_pose=np.r_[obj.pos, obj.quat])
    init, step, controller = _estimator(args, inputs.get("object_class"))
    result = estimate(init, step, controller, **inputs,
                      config=_loop_config(args, regulated=not args.post))
    result.save(args.out)
    report = {"output": args.out, "frames": result.num_frames, "resets": len(result.resets),
              "retried": len(result.retried), "fps": round(result.fps, 1)}
    if seq is not None:
        report.update({k: v for k, v in result_metrics(seq, result).items() if k not in report})
    sim = MotionClip(result.sim_qpos, name="estimate (simulated)")
    if args.bvh:
        save_motion(sim, args.bvh)
        report["bvh"] = args.bvh
    if args.render:
        _render_estimate([seq.clip(), sim] if seq is not None else [sim], result, args.render, args)
        report["video"] = args.render
    _print(report, args.json)


DEMO_SEQUENCE = Path(__file__).resolve().parents[1] / "data" / "demo_avoid.npz"


def cmd_demo(args) -> None:
    """The main job on built-in inputs: the demo sequence's camera (and obstacle) -> estimate -> metrics,
    result npz and an MP4 of ground truth beside the estimate."""
    from kinpoly.estimate import estimate, estimate_sequence_inputs, result_metrics
    from kinpoly.motion.clip import MotionClip
    from kinpoly.scene.sequence import load_sequence

    seq = load_sequence(args.sequence or DEMO_SEQUENCE)
    init, step, controller = _estimator(args, seq.object_class)
    result = estimate(init, step, controller, **estimate_sequence_inputs(seq))
    out = Path(args.out)
    result.save(out / "demo_estimate.npz")
    video = out / "demo_estimate.mp4"
    _render_estimate([seq.clip(), MotionClip(result.sim_qpos, name="estimate")], result, video, args)
    report = {"sequence": str(args.sequence or DEMO_SEQUENCE), "synthetic": seq.synthetic,
              **result_metrics(seq, result), "result": str(out / "demo_estimate.npz"), "video": str(video)}
    _print(report, args.json)


def _add_split_args(sp) -> None:
    """The motion-folder split options of the controller trainers."""
    sp.add_argument("--cache", help="motion cache folder")
    sp.add_argument("--split-by", default="style")
    sp.add_argument("--test", default="happy,youthful", help="held-out values of --split-by")
    sp.add_argument("--test-fraction", type=float, default=0.2)


UHC_FOR_HELP = ("ours, repeatable: simulate the scenes with that object class (chair, push_box, step_box, "
                "obstacle) with this controller, the others with the default one (--uhc; data validate: "
                "--checkpoint); 'none' drops the shipped per-scene controllers (default: the shipped ones, where "
                "no default controller is given)")
KIN_FOR_HELP = ("ours, repeatable: estimate the scenes with that object class (chair, push_box, step_box, "
                "obstacle) with this kinematic policy, the others with the default one (--kin, eval: --checkpoint); "
                "'none' drops the shipped per-scene policy (default: the shipped checkpoints/kin/kin_dyna_chair.pt "
                "for chairs, where no default policy is given)")
RESIDUAL_CAP_HELP = ("ours: cap the size of the controller's residual root force at N newtons and of its torque at "
                     "N newton-metres, to see how much of the motion the joints carry (default: no cap, the paper's)")
RETRIES_HELP = ("ours: before a fail-safe reset, simulate the last 30 frames again with 0.01 rad of noise on "
                "the targets, up to N times per failure (default 0: the paper's loop)")
START_HELP = ("ours: where the simulation starts: 'camera' moves pi_init's first pose so that its head camera "
              "is at the first input camera, 'camera_floor' so horizontally and onto the floor vertically; "
              "'pi_init': as pi_init gives it, the paper's loop (default: scene.camera.DEFAULT_START)")
SIM_HEADING_HELP = ("ours: simulate in a frame turned about the vertical so that the first camera frame heads DEG "
                    "degrees there (the result is turned back); 'none': the input's own world frame, the paper's "
                    "loop (default: %(default)s)")


OBJECT_PLACEMENT_HELP = ("ours: where the simulated object is until the humanoid first touches it: 'average', the "
                         "distance-weighted average of the detections so far, updated every frame "
                         "(scene.tracking); 'first': the first detected pose (default: average)")
OBJECT_INPUT_HELP = ("ours: the object pose the kinematic policy reads each frame: 'average', for a chair, step box "
                     "or obstacle (objects that stay put) the same average, for a push box its detection; "
                     "'detection': each frame's detection, the paper's input (default: average)")
OBJECT_SCALE_HELP = ("ours: the average's weights 1 / (1 + d / M)^2 for a detection d metres from the camera; "
                     "'inf' weights all alike (default 2, the noise model's)")
ROOT_MOMENTUM_HELP = ("ours: the share S (0-1) of the simulated root's own horizontal velocity in each target pose's "
                      "root step, the rest pi_step's (default: estimate.DEFAULT_ROOT_MOMENTUM, 0.5; 0: all pi_step's, the "
                      "paper's target; see *A target that keeps the body's momentum* in docs/RESULTS.md)")
FLOOR_CONTACT_HELP = ("ours: the floor's contact time constant, S seconds (MuJoCo's solref; default: the model's, "
                      "0.02): 0.005 keeps the feet within a millimetre of the floor (PT), but the shipped files were "
                      "trained at 0.02 (see *A harder floor* in docs/RESULTS.md)")
CONTACT_MARGIN_HELP = ("ours: every contact of the humanoid (floor, seat, box, obstacle) starts M metres outside "
                       "its geoms (their MuJoCo margin; the objects' own contacts with the floor keep none): the "
                       "soft contact's sink happens outside the body instead of in what it touches, as in a "
                       "compliant skin and sole (default 0.006, sim.simulator.DEFAULT_CONTACT_MARGIN; 0: the "
                       "model's contacts, the loop before stop 51; see *A floor that pushes from above* in "
                       "docs/RESULTS.md)")
RESIDUAL_DOWN_HELP = ("ours: the most the controller's residual root force may push the pelvis down, N newtons "
                      "(its upward and horizontal parts are left as they are); 'none': no limit, the paper's "
                      "residual (default: sim.simulator.DEFAULT_RESIDUAL_DOWN, 0)")


def _loop_config(args, **fields):
    """The closed loop's ``EstimateConfig`` from the estimate/eval options (and ``fields``)."""
    from kinpoly.estimate import DEFAULT_ROOT_MOMENTUM, EstimateConfig
    from kinpoly.scene.tracking import DEFAULT_OBJECT_INPUT, DEFAULT_OBJECT_PLACEMENT, DISTANCE_SCALE

    return EstimateConfig(retries=args.retries, sim_heading=args.sim_heading, start=_start(args),
                          residual_cap=args.residual_cap, residual_down=_residual_down(args),
                          object_placement=args.object_placement or DEFAULT_OBJECT_PLACEMENT,
                          object_input=args.object_input or DEFAULT_OBJECT_INPUT,
                          object_distance_scale=DISTANCE_SCALE if args.object_distance_scale is None
                          else args.object_distance_scale, root_momentum=DEFAULT_ROOT_MOMENTUM
                          if args.root_momentum is None else args.root_momentum,
                          floor_contact_time=args.floor_contact_time,
                          contact_margin=EstimateConfig().contact_margin if args.contact_margin is None
                          else args.contact_margin,
                          **fields)


def _residual_down(args) -> float | None:
    """``--residual-down``: newtons, None for 'none', the default where it was not given."""
    from kinpoly.sim.simulator import DEFAULT_RESIDUAL_DOWN

    if args.residual_down is None:
        return DEFAULT_RESIDUAL_DOWN
    return None if args.residual_down == "none" else args.residual_down


def _newtons_or_none(value: str) -> float | str:
    """``--residual-down``: a finite number >= 0, or 'none'."""
    if value.strip().lower() == "none":
        return "none"
    try:
        n = float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected newtons or 'none', got {value!r}") from None
    if not (np.isfinite(n) and n >= 0):
        raise argparse.ArgumentTypeError(f"expected a finite number of newtons >= 0 or 'none', got {value!r}")
    return n


def _start(args) -> str:
    """``--start``, or the default placement."""
    from kinpoly.scene.camera import DEFAULT_START

    return args.start or DEFAULT_START


def _heading(value: str) -> float | None:
    """``--sim-heading``: degrees, or 'none'."""
    if value.strip().lower() == "none":
        return None
    try:
        deg = float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected degrees or 'none', got {value!r}") from None
    if not np.isfinite(deg):
        raise argparse.ArgumentTypeError(f"expected finite degrees or 'none', got {value!r}")
    return deg


def _fraction(value: str) -> float:
    """A number in [0, 1] (``--sl-correction``)."""
    try:
        x = float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number in [0, 1], got {value!r}") from None
    if not 0.0 <= x <= 1.0:
        raise argparse.ArgumentTypeError(f"expected a number in [0, 1], got {value!r}")
    return x


def build_parser() -> argparse.ArgumentParser:
    from kinpoly import __version__

    p = argparse.ArgumentParser(prog="kinpoly", description=__doc__.splitlines()[0])
    p.add_argument("--version", action="version", version=f"kinpoly {__version__}")
    sub = p.add_subparsers(dest="command", required=True)

    def add(parent, name, func, help_):
        sp = parent.add_parser(name, help=help_, description=help_)
        sp.add_argument("--json", action="store_true", help="print one JSON object")
        sp.add_argument("--progress", action="store_true",
                        help="keep the progress bar (on stderr) with --json; it is off there by default")
        sp.set_defaults(func=func)
        return sp

    hum = sub.add_parser("humanoid", help="the simulated SMPL humanoid").add_subparsers(dest="sub", required=True)
    sp = add(hum, "info", cmd_humanoid_info, "model sizes, mass and height")
    sp.add_argument("--xml", help="also write the generated MJCF here")

    mot = sub.add_parser("motion", help="motion files: inspect, convert, index").add_subparsers(
        dest="sub", required=True)
    sp = add(mot, "info", cmd_motion_info, "frames, frame rate and duration of a motion file")
    sp.add_argument("file")
    sp.add_argument("--fps", type=float, default=30.0)
    sp = add(mot, "convert", cmd_motion_convert, "convert bvh/npz/pkl to npz (AMASS-style) or bvh")
    sp.add_argument("input")
    sp.add_argument("output")
    sp.add_argument("--format", choices=["amass", "clip", "world_joints"], default=None,
                    help="npz layout (default amass)")
    sp.add_argument("--skeleton", help="BVH rig name (default: detected from joint names)")
    sp.add_argument("--fps", type=float, default=30.0)
    sp = add(mot, "index", cmd_motion_index, "index and cache a folder of motion files")
    sp.add_argument("dir")
    sp.add_argument("--cache", help="cache folder (default $KINPOLY_CACHE/motion or ~/.cache/kinpoly/motion)")
    sp.add_argument("--fps", type=float, default=30.0)
    sp.add_argument("--split-by", help="attribute whose groups are split (style, content, object_class, ...)")
    sp.add_argument("--test", help="comma-separated values of --split-by that form the test split")
    sp.add_argument("--test-fraction", type=float, default=0.2, help="hash-based share of groups for test")
    sp.add_argument("--out", help="write the index (entries, splits) as JSON here")

    sim = sub.add_parser("sim", help="the MuJoCo humanoid simulator").add_subparsers(dest="sub", required=True)
    sp = add(sim, "replay", cmd_sim_replay, "kinematic replay of a clip: foot sliding and penetration")
    sp.add_argument("clip")

    sp = add(sub, "metrics", cmd_metrics, "the paper's metrics of an estimated motion against ground truth")
    sp.add_argument("pred")
    sp.add_argument("gt")
    sp.add_argument("--action", choices=["sit", "push", "step", "avoid", "loco"],
                    help="also judge interaction success (kinematic files support loco and avoid)")
    sp.add_argument("--plots", metavar="DIR", help="also write root-path, joint-error and contact PNGs here")

    uhc = sub.add_parser("uhc", help="the universal humanoid controller").add_subparsers(dest="sub", required=True)
    sp = add(uhc, "train", cmd_uhc_train, "train the controller with PPO (checkpoints in --run; --resume)")
    sp.add_argument("--data", required=True, help="motion folder (its train split is used)")
    sp.add_argument("--run", required=True, help="run folder: config.json, checkpoint.pt, tb/")
    sp.add_argument("--resume", action="store_true", help="continue the run in --run")
    sp.add_argument("--iterations", type=int, default=None,
                    help="total PPO updates (default 1000; with --resume: a new total)")
    sp.add_argument("--minutes", type=float, default=None, help="stop (and checkpoint) after this long")
    sp.add_argument("--envs", type=int, default=64)
    sp.add_argument("--batch", type=int, default=50000, help="samples per PPO update (the paper's 50000)")
    sp.add_argument("--threads", type=int, default=None, help="physics threads (default: all cores)")
    sp.add_argument("--init", metavar="WEIGHTS", help="start a new run from shipped weights (e.g. "
                    "checkpoints/uhc/uhc_mcp.pt): their config and iteration, fresh optimizers")
    sp.add_argument("--policy", choices=["mcp", "mlp"], default="mcp")
    sp.add_argument("--seed", type=int, default=0)
    sp.add_argument("--workers", type=int, default=None,
                    help="collect rollouts on this many Ray actors of --envs environments each (default 0: in "
                         "this process; needs pip install 'kinpoly[ray]'; with --resume: a new count)")
    sp.add_argument("--ray-address", default=None,
                    help="run the workers on this Ray cluster (e.g. auto, ray://head:10001; without --workers: "
                         "one per cluster CPU); default: a local Ray")
    _add_split_args(sp)

    sp = add(uhc, "distill", cmd_uhc_distill,
             "train the controller by DAgger from the model-based teacher (checkpoints in --run; --resume)")
    sp.add_argument("--data", required=True, help="motion folder (its train split is used)")
    sp.add_argument("--run", required=True, help="run folder: config.json, checkpoint.pt, tb/")
    sp.add_argument("--resume", action="store_true", help="continue the run in --run")
    sp.add_argument("--iterations", type=int, default=None, help="total iterations (default 400)")
    sp.add_argument("--minutes", type=float, default=None, help="stop (and checkpoint) after this long")
    sp.add_argument("--envs", type=int, default=64)
    sp.add_argument("--threads", type=int, default=None, help="physics and torch threads (default: all cores)")
    sp.add_argument("--policy", choices=["mcp", "mlp"], default="mcp")
    sp.add_argument("--seed", type=int, default=0)
    sp.add_argument("--scenes", default=None,
                    help="a folder of egocentric sequences (kinpoly data synth/import; their training split): "
                         "--scene-envs more environments imitate them with their objects simulated (sit, push, "
                         "step, avoid); give it again with --resume")
    sp.add_argument("--scene-envs", type=int, default=32, help="environments in the sequences' scenes")
    sp.add_argument("--loop-scenes", default=None,
                    help="ours: a folder of egocentric sequences (e.g. ego/train/step) whose closed loop of "
                         "`kinpoly estimate` (--loop-kin's policy, the student acting) the teacher labels too")
    sp.add_argument("--loop-kin", default=None,
                    help="the kinematic policy of that loop (default: the shipped checkpoints/kin/kin_dyna.pt)")
    sp.add_argument("--loop-frames", type=int, default=1024, help="closed-loop frames labelled per iteration")
    sp.add_argument("--init", default=None,
                    help="start from this controller's weights (checkpoint.pt, run folder or exported .pt)")
    sp.add_argument("--lr", type=float, default=None, help="initial learning rate (default 3e-4)")
    sp.add_argument("--expert-decay", type=int, default=None,
                    help="iterations over which the teacher's share of the executed actions falls to 0 (default 20)")
    sp.add_argument("--action-noise", type=float, default=None,
                    help="std of Gaussian noise on the policy's executed actions (action units; default 0): the "
                         "student visits states off its own path and learns the teacher's recovery from them")
    sp.add_argument("--heading-copies", type=int, default=None,
                    help="K more copies of each training clip, each turned to a random heading (default 0)")
    sp.add_argument("--mirror", action="store_true", help="also train on every clip mirrored left-right")
    sp.add_argument("--weight-average", type=float, default=None, metavar="D",
                    help="keep an exponential moving average of the policy's weights (decay D per iteration, "
                         "e.g. 0.95) and write it to RUN/average.pt with every checkpoint (default: none)")
    sp.add_argument("--hard-fraction", type=float, default=None, metavar="H",
                    help="draw this share of the start frames from the 2 s before where the student recently "
                         "fell (default 0: all by the speed weights)")
    sp.add_argument("--tip-fraction", type=float, default=0.0, metavar="F",
                    help="start this share of the episodes with the pelvis tipped about a random horizontal axis, "
                         "the rest of the body's orientation kept (humanoid.perturb.tip_pelvis; default 0): the "
                         "student learns the teacher's way back from the tipped pelvis of the closed loop")
    sp.add_argument("--tip-deg", type=float, default=40.0, help="largest tip angle, degrees (default 40)")
    sp.add_argument("--residual-down", type=_newtons_or_none, default=None, metavar="N",
                    help="ours: the teacher plans its residual root force to push the pelvis down by at most N "
                         "newtons, and the closed loop of --loop-scenes limits it so; 'none': the paper's "
                         "unlimited residual (default: sim.simulator.DEFAULT_RESIDUAL_DOWN, 0, as estimate)")
    _add_split_args(sp)

    sp = add(uhc, "export", cmd_uhc_export, "write a run's networks as a small fp16 weights file")
    sp.add_argument("checkpoint", help="checkpoint.pt or its run folder")
    sp.add_argument("out", help="output .pt")
    sp.add_argument("--metrics", help="a JSON file of the metrics it reached, stored beside the weights")

    sp = add(uhc, "curve", cmd_uhc_curve, "plot a run's training curve (from its TensorBoard log) to PNG")
    sp.add_argument("run", help="the run folder")
    sp.add_argument("out", help="output .png")

    sp = add(uhc, "eval", cmd_uhc_eval, "evaluate a controller checkpoint on clips (no early termination)")
    sp.add_argument("--checkpoint", required=True,
                    help="checkpoint.pt, its run folder, a weights file, or 'expert' (the model-based teacher)")
    sp.add_argument("--data", required=True, nargs="+", help="motion files or folders")
    sp.add_argument("--headings", type=int, default=1,
                    help="run each clip this many times, turned about the vertical by 360/K degree steps (rows "
                         "CLIP@yawD): the same motion at another heading can succeed or fail where a controller "
                         "is marginal, so K > 1 gives a steadier success rate")
    sp.add_argument("--torch", action="store_true",
                    help="a learned controller's mean by its torch modules (default: by their numpy mirror, "
                         "uhc.fast, as `estimate` runs it: the same to float32 rounding and about twice as fast)")
    sp.add_argument("--fast", action="store_true", help="the numpy mirror (the default; kept for older commands)")
    sp.add_argument("--render", metavar="OUT.mp4", help="reference vs simulated video of the first clip")

    sp = add(sub, "estimate", cmd_estimate, "estimate the wearer's simulated motion from a head-camera trajectory")
    sp.add_argument("--camera", help="camera trajectory (TUM, Aria MPS CSV; see --camera-format)")
    sp.add_argument("--camera-format", default="auto", help="auto, tum or aria")
    sp.add_argument("--object", metavar="CLASS:x,y[,yaw]", help="the object of interest on the floor (chair, "
                    "push_box, step_box, obstacle)")
    sp.add_argument("--sequence", help="an egocentric sequence (its input camera and detected object; its "
                    "ground truth gives the metrics)")
    sp.add_argument("--out", required=True, help="result .npz (AMASS-style + kinematic motion, object, resets)")
    sp.add_argument("--kin", help="kinematic policy checkpoint (default: the shipped checkpoints/kin/kin_dyna.pt)")
    sp.add_argument("--kin-for", action="append", metavar="CLASS=CKPT", help=KIN_FOR_HELP)
    sp.add_argument("--uhc", help="controller checkpoint or 'expert' (default: the shipped checkpoints/uhc/uhc_loop.pt)")
    sp.add_argument("--uhc-for", action="append", metavar="CLASS=CKPT", help=UHC_FOR_HELP)
    sp.add_argument("--post", action="store_true", help="the kinematic policy reads its own poses, the controller "
                    "only follows (the paper's 'SL + controller as post-processing' ablation)")
    sp.add_argument("--retries", type=int, default=0, help=RETRIES_HELP)
    sp.add_argument("--sim-heading", type=_heading, default=None, metavar="DEG", help=SIM_HEADING_HELP)
    sp.add_argument("--start", default=None, metavar="PLACEMENT", help=START_HELP)
    sp.add_argument("--residual-cap", type=float, default=None, metavar="N", help=RESIDUAL_CAP_HELP)
    sp.add_argument("--residual-down", type=_newtons_or_none, default=None, metavar="N", help=RESIDUAL_DOWN_HELP)
    sp.add_argument("--object-placement", default=None, metavar="PLACEMENT", help=OBJECT_PLACEMENT_HELP)
    sp.add_argument("--object-input", default=None, metavar="INPUT", help=OBJECT_INPUT_HELP)
    sp.add_argument("--object-distance-scale", type=float, default=None, metavar="M", help=OBJECT_SCALE_HELP)
    sp.add_argument("--root-momentum", type=float, default=None, metavar="S", help=ROOT_MOMENTUM_HELP)
    sp.add_argument("--floor-contact-time", type=float, default=None, metavar="S", help=FLOOR_CONTACT_HELP)
    sp.add_argument("--contact-margin", type=float, default=None, metavar="M", help=CONTACT_MARGIN_HELP)
    sp.add_argument("--bvh", help="also write the simulated motion as BVH")
    sp.add_argument("--render", metavar="OUT.mp4", help="video: ground truth (with --sequence) and the estimate")
    sp.add_argument("--width", type=int, default=640)
    sp.add_argument("--height", type=int, default=480)

    kin = sub.add_parser("kin", help="the kinematic policy").add_subparsers(dest="sub", required=True)
    sp = add(kin, "train", cmd_kin_train, "train the kinematic policy (checkpoints in --run; --resume)")
    sp.add_argument("--data", required=True, help="folder of egocentric training sequences (e.g. ego/train)")
    sp.add_argument("--run", required=True, help="run folder: config.json, checkpoint.pt, tb/")
    sp.add_argument("--mode", choices=["sl", "dyna", "init"], default="sl",
                    help="sl: supervised (Alg. 1); dyna: dynamics-regulated with the controller in the loop (Alg. 2); "
                         "init (ours): pi_init alone on its first-frame L_SL, pi_step kept from --init")
    sp.add_argument("--resume", action="store_true", help="continue the run in --run")
    sp.add_argument("--iterations", type=int, default=None, help="total updates (default 20000 sl, 1000 dyna, "
                    "8000 init)")
    sp.add_argument("--uhc", default=None, help="dyna, and the sl check: controller checkpoint or 'expert' (default: the shipped one)")
    sp.add_argument("--uhc-for", action="append", metavar="CLASS=CKPT", help="dyna: " + UHC_FOR_HELP)
    sp.add_argument("--init", default=None, help="a kinematic-policy checkpoint to start a new run from (its "
                    "network sizes and weights; dyna: Alg. 2's warm start)")
    sp.add_argument("--loss", action="append", metavar="NAME=W",
                    help="weight of an L_SL term (repeatable; e.g. foot_pos=1, ours and 0 by default)")
    sp.add_argument("--no-rl", action="store_true", help="dyna: SL on the simulated states only (no PPO)")
    sp.add_argument("--envs", type=int, default=32, help="dyna: environments stepped together (per Ray actor)")
    sp.add_argument("--rollout-updates", type=int, default=0,
                    help="dyna: Alg. 1 updates on ground-truth windows per iteration (holds the kinematic estimate)")
    sp.add_argument("--sl-epochs", type=int, default=10,
                    help="dyna: SL passes over each collected batch (0: PPO alone)")
    sp.add_argument("--sl-correction", type=_fraction, default=1.0, metavar="C",
                    help="dyna: L_SL's target from a simulated pose is the ground truth's own motion of that frame "
                         "plus C times the rest of the gap to the next ground-truth pose (1: the whole gap, the "
                         "paper's; kin/dyna.py: sl_target)")
    sp.add_argument("--terminate-gt", type=float, default=0.5,
                    help="dyna: mean joint distance (m) from the ground truth that ends an episode")
    sp.add_argument("--weight-average", type=float, default=0.0, metavar="D",
                    help="dyna (ours): keep an exponential moving average of pi_step's weights (decay D per "
                         "iteration, e.g. 0.98) and write it to RUN/average.pt with every checkpoint (default 0: none)")
    sp.add_argument("--check-every", type=int, default=None,
                    help="updates between closed-loop checks on training sequences that pick best.pt (the "
                    "controller tracks the policy's estimate; default: 20 dyna, never sl; 0: never)")
    sp.add_argument("--check-sequences", type=int, default=16, help="training sequences of that check")
    sp.add_argument("--check-data", default=None, metavar="DIR",
                    help="dyna (ours): take the check's sequences from DIR, e.g. the val split of `kinpoly data "
                         "synth --val-fraction`, instead of the training sequences")
    sp.add_argument("--reward", action="append", metavar="NAME=W",
                    help="dyna: a reward weight (repeatable; kin/dyna.py: DynaRewardWeights, the paper's by default; "
                         "ours: jp_gt, world joint positions vs the ground truth's)")
    sp.add_argument("--start", default=None, metavar="PLACEMENT",
                    help="dyna: where episodes from pi_init's pose start, as estimate --start (default: "
                         "scene.camera.DEFAULT_START)")
    sp.add_argument("--residual-down", type=_newtons_or_none, default=None, metavar="N",
                    help="dyna: " + RESIDUAL_DOWN_HELP + "; in training and in its check")
    sp.add_argument("--root-momentum", type=float, default=None, metavar="S",
                    help="dyna: as estimate --root-momentum, in training and in its check (default 0, the paper's "
                         "target; the shipped kin_dyna.pt was fine-tuned at 0.5)")
    sp.add_argument("--floor-contact-time", type=float, default=None, metavar="S",
                    help="dyna: as estimate --floor-contact-time, in training and in its check (default: the "
                         "model's, 0.02)")
    sp.add_argument("--contact-margin", type=float, default=None, metavar="M",
                    help="dyna: as estimate --contact-margin, in training and in its check (default: "
                         "kin.dyna.DynaConfig.contact_margin)")
    sp.add_argument("--object-input", default=None, metavar="INPUT",
                    help="dyna (ours): the object pose pi_step reads in training, as estimate --object-input "
                         "(default: detection, the paper's; the check runs with estimate's default)")
    sp.add_argument("--object-placement", default=None, metavar="PLACEMENT",
                    help="dyna (ours): where the simulated object stands in training: truth (default, the "
                         "paper's) or average (as estimate's default: a chair, step box or obstacle at the "
                         "average of the detections so far, until the humanoid touches it)")
    sp.add_argument("--sim-heading", type=_heading, default=None, metavar="DEG",
                    help="dyna (ours): each training sequence turned so that its first input camera heads DEG "
                         "degrees, the frame estimate --sim-heading simulates in (default: as recorded)")
    sp.add_argument("--workers", type=int, default=None, help="dyna: Ray rollout actors (default 0: in this process)")
    sp.add_argument("--ray-address", default=None, help="dyna: Ray cluster for the actors (default: a local Ray)")
    sp.add_argument("--minutes", type=float, default=None, help="stop (and checkpoint) after this long")
    sp.add_argument("--batch", type=int, default=None, help="windows per update (default 16; init 64)")
    sp.add_argument("--small", action="store_true", help="smaller networks than the paper's (GRU 256)")
    sp.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's, all cores)")
    sp.add_argument("--seed", type=int, default=0)

    sp = add(kin, "export", cmd_kin_export, "write a run's kinematic policy as a small fp16 file")
    sp.add_argument("checkpoint", nargs="+", help="checkpoint.pt or its run folder; several: the uniform "
                    "average of their parameters (checkpoints of one run, or of runs started from one checkpoint; ours)")
    sp.add_argument("out", help="output .pt")
    sp.add_argument("--ensemble", action="store_true", help="ours: keep the checkpoints as the members of "
                    "an ensemble for estimation (pi_step's action: the mean of theirs; pi_init: the first's)")
    sp.add_argument("--member", type=int, default=None, help="ours: member K (0-based) of an ensemble file, "
                    "as the plain file it was made from (to train or average it)")
    sp.add_argument("--metrics", help="a JSON file of the metrics it reached, stored beside the weights")

    bas = sub.add_parser("baselines", help="the paper's baselines: PoseReg, EgoPose").add_subparsers(
        dest="sub", required=True)
    sp = add(bas, "train", cmd_baselines_train, "train a baseline supervised (checkpoints in --run; --resume); "
             "EgoPose by behaviour cloning, not the original's RL")
    sp.add_argument("--method", required=True, choices=["posereg", "egopose"])
    sp.add_argument("--data", required=True, help="folder of egocentric training sequences (e.g. ego/train)")
    sp.add_argument("--run", required=True, help="run folder: config.json, checkpoint.pt, tb/")
    sp.add_argument("--resume", action="store_true", help="continue the run in --run")
    sp.add_argument("--iterations", type=int, default=None, help="total updates (default 20000)")
    sp.add_argument("--minutes", type=float, default=None, help="stop (and checkpoint) after this long")
    sp.add_argument("--batch", type=int, default=16, help="windows per update")
    sp.add_argument("--small", action="store_true", help="GRU 128 + MLP (128) instead of GRU 256 + MLP (256, 128)")
    sp.add_argument("--hidden", type=int, default=None, help="GRU hidden units (overrides --small's)")
    sp.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    sp.add_argument("--seed", type=int, default=0)
    sp = add(bas, "export", cmd_baselines_export, "write a baseline run as a small fp16 file")
    sp.add_argument("checkpoint", help="checkpoint.pt or its run folder")
    sp.add_argument("out", help="output .pt (e.g. checkpoints/baselines/posereg.pt)")
    sp.add_argument("--metrics", help="a JSON file of the metrics it reached, stored beside the weights")

    sp = add(sub, "eval", cmd_eval, "the paper's Table 1/2 on a folder of test sequences (JSON with --json, "
             "else a markdown table)")
    sp.add_argument("--data", required=True, help="folder of egocentric test sequences (e.g. ego/test)")
    sp.add_argument("--methods", default="kin_poly,kin_sl,posereg,egopose",
                    help="comma-separated: kin_poly, dyna_no_rl, sl_post, kin_sl, posereg, egopose")
    sp.add_argument("--checkpoint", help="kin_poly: a dynamics-regulated kinematic policy "
                    "(default: the shipped checkpoints/kin/kin_dyna.pt)")
    sp.add_argument("--kin-for", action="append", metavar="CLASS=CKPT", help="kin_poly: " + KIN_FOR_HELP)
    sp.add_argument("--dyna-no-rl", help="dyna_no_rl: a kinematic policy trained dynamics-regulated without RL "
                    "(default: the shipped checkpoints/kin/kin_dyna_no_rl.pt)")
    sp.add_argument("--sl-checkpoint", help="kin_sl, sl_post: a supervised kinematic policy "
                    "(default: the shipped checkpoints/kin/kin_sl.pt)")
    sp.add_argument("--posereg", help="posereg weights (default: the shipped checkpoints/baselines/posereg.pt)")
    sp.add_argument("--egopose", help="egopose weights (default: the shipped checkpoints/baselines/egopose.pt)")
    sp.add_argument("--uhc", help="controller checkpoint or 'expert' (default: the shipped checkpoints/uhc/uhc_loop.pt)")
    sp.add_argument("--uhc-for", action="append", metavar="CLASS=CKPT", help=UHC_FOR_HELP)
    sp.add_argument("--limit", type=int, default=None, help="every k-th sequence so that at most N run")
    sp.add_argument("--repeats", type=int, default=1,
                    help="runs of each simulated method per sequence, the later ones from a perturbed start; "
                         "the row is their mean, per_repeat their spread (default 1)")
    sp.add_argument("--start-jitter", type=float, default=None,
                    help="the repeats' start perturbation: root position (m) and joint angles (rad) N(0, s) "
                         "(default: evaluation.START_JITTER, 1e-3)")
    sp.add_argument("--clean-inputs", action="store_true",
                    help="feed the ground-truth camera and object instead of the noisy VIO/detector inputs")
    sp.add_argument("--retries", type=int, default=0, help=RETRIES_HELP)
    sp.add_argument("--sim-heading", type=_heading, default=None, metavar="DEG", help=SIM_HEADING_HELP)
    sp.add_argument("--start", default=None, metavar="PLACEMENT", help=START_HELP)
    sp.add_argument("--residual-cap", type=float, default=None, metavar="N", help=RESIDUAL_CAP_HELP)
    sp.add_argument("--residual-down", type=_newtons_or_none, default=None, metavar="N", help=RESIDUAL_DOWN_HELP)
    sp.add_argument("--object-placement", default=None, metavar="PLACEMENT", help=OBJECT_PLACEMENT_HELP)
    sp.add_argument("--object-input", default=None, metavar="INPUT", help=OBJECT_INPUT_HELP)
    sp.add_argument("--object-distance-scale", type=float, default=None, metavar="M", help=OBJECT_SCALE_HELP)
    sp.add_argument("--root-momentum", type=float, default=None, metavar="S", help=ROOT_MOMENTUM_HELP)
    sp.add_argument("--floor-contact-time", type=float, default=None, metavar="S", help=FLOOR_CONTACT_HELP)
    sp.add_argument("--contact-margin", type=float, default=None, metavar="M", help=CONTACT_MARGIN_HELP)
    sp.add_argument("--workers", type=int, default=1, metavar="N",
                    help="(ours) processes sharing the sequences, one core each; the same report as one "
                         "(default 1)")

    dat = sub.add_parser("data", help="egocentric sequences: import, synthesize, statistics, physics check"
                         ).add_subparsers(dest="sub", required=True)
    sp = add(dat, "import-kinpoly", cmd_data_import_kinpoly, "convert the Kin_poly MoCap dataset (pickle + meta YAML)")
    sp.add_argument("pkl", help="the dataset's joblib pickle")
    sp.add_argument("meta", help="its meta YAML (train/test takes)")
    sp.add_argument("out", help="output folder (train/, test/, index.json)")
    sp.add_argument("--overwrite", action="store_true", help="replace an existing output folder")
    sp = add(dat, "synth", cmd_data_synth, "build egocentric sequences of all actions from real motion")
    sp.add_argument("--source", required=True, help="folder of motion files (Bandai BVH, SAMP npz, ...)")
    sp.add_argument("--out", required=True, help="output folder")
    sp.add_argument("--per-action", type=int, default=50, help="sequences per action")
    sp.add_argument("--seed", type=int, default=0)
    sp.add_argument("--actions", help="comma-separated subset of sit,push,step,avoid,loco")
    sp.add_argument("--test-styles", default="happy,youthful", help="Bandai styles held out for test")
    sp.add_argument("--val-fraction", type=float, default=0.0, metavar="F",
                    help="(ours) a share F of the source clips not held out for test (by a hash of their "
                         "name) goes to a third split, OUT/val, for choosing checkpoints (default 0: none; "
                         "the test split is the same either way)")
    sp.add_argument("--val-styles", metavar="A,B",
                    help="(ours) Bandai styles whose clips all go to OUT/val (not test styles), so that "
                         "checkpoints are chosen on styles no training sequence has")
    sp.add_argument("--clean", action="store_true", help="no VIO / detection noise on the inputs")
    sp.add_argument("--speed", type=float, default=1.0, metavar="S",
                    help="(ours) play every source clip S times faster (0.5-2) before synthesizing it: walks "
                         "of faster styles; the names get -xS (default 1)")
    sp.add_argument("--overwrite", action="store_true", help="replace an existing output folder")
    sp = add(dat, "stats", cmd_data_stats, "per-action counts and walking speeds; camera-path plot")
    sp.add_argument("dir", help="folder of sequences (or one file)")
    sp.add_argument("--plot", metavar="OUT.png", help="top view of all camera paths, centred on the object")
    sp = add(dat, "validate", cmd_data_validate, "run each sequence through the controller (S_inter)")
    sp.add_argument("dir", help="folder of sequences")
    sp.add_argument("--checkpoint", help="controller checkpoint.pt or its run folder, or 'expert' (the "
                    "model-based teacher) (default: the shipped checkpoints/uhc/uhc_loop.pt, and the shipped "
                    "per-scene controllers)")
    sp.add_argument("--uhc-for", action="append", metavar="CLASS=CKPT", help=UHC_FOR_HELP)

    sp = add(sub, "render", cmd_render, "render one or two motions (or egocentric sequences, with their "
             "object) side by side to an MP4")
    sp.add_argument("clips", nargs="+", metavar="CLIP_OR_SEQUENCE")
    sp.add_argument("-o", "--output", required=True)
    sp.add_argument("--egocentric", action="store_true", help="view from the head-mounted camera")
    sp.add_argument("--object", action="append", metavar="CLASS:x,y[,yaw]",
                    help="add a scene object (chair, push_box, step_box, obstacle); repeatable")
    sp.add_argument("--width", type=int, default=640)
    sp.add_argument("--height", type=int, default=480)

    sp = add(sub, "demo", cmd_demo, "the main job on built-in defaults: estimate the demo sequence, print metrics, "
             "write an MP4")
    sp.add_argument("--sequence", help="another egocentric sequence instead of the built-in one")
    sp.add_argument("--kin", help="kinematic policy checkpoint (default: the shipped one)")
    sp.add_argument("--kin-for", action="append", metavar="CLASS=CKPT", help=KIN_FOR_HELP)
    sp.add_argument("--uhc", help="controller checkpoint or 'expert' (default: the shipped one)")
    sp.add_argument("--uhc-for", action="append", metavar="CLASS=CKPT", help=UHC_FOR_HELP)
    sp.add_argument("--out", default="out", help="output folder")
    sp.add_argument("--width", type=int, default=640)
    sp.add_argument("--height", type=int, default=480)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if getattr(args, "command", None) == "render" and len(args.clips) > 2:
        print("error: render takes one or two clips", file=sys.stderr)
        return 2
    try:
        args.func(args)
    except KinpolyError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
