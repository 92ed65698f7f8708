"""Motion I/O benchmark and retargeting quality report.

Usage::

    python benchmarks/motion_io.py [--data DIR] [--repeats 3] [--json]

Speed (single-threaded torch, medians of ``--repeats``): ``bandai`` = every ``data/bandai/**/*.bvh`` through
``load_motion`` (no cache), clips/s and frames/s (output at 30 Hz), split into ``read_bvh`` / ``retarget_bvh`` by a
separate timed pass; ``samp`` = the same for ``data/samp/*.npz`` (``load_npz`` / ``read_world_joints`` minus its
read); ``cached`` = ``MotionLibrary`` over both with a fresh cache dir, first index (convert + write) vs second.

Quality, over every retargeted Bandai and SAMP clip: clips with any NaN; the largest |min foot z over the
first second| of a clip (ground alignment; as info, the lowest foot z over whole clips); joint-limit coverage of the 69
hinges against ``kinpoly.humanoid.mjcf.JOINT_LIMITS_DEG`` (given by axis; qpos slot i of body k is axis
``BODY_HINGE_ORDERS[k][i]``), overall, by set, as the fraction of frames with all hinges inside, and per
hinge for the bodies with the most out-of-range samples; gimbal proximity: how often a body's middle hinge
(qpos slot 1, whose +-90 deg is the lock of its nesting order) exceeds 80 deg.

Tables go to stdout, then one JSON line with every number (``--json``: the JSON line only).
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from kinpoly.errors import KinpolyError
from kinpoly.humanoid.hinges import BODY_HINGE_ORDERS
from kinpoly.humanoid.mjcf import JOINT_LIMITS_DEG
from kinpoly.humanoid.skeleton import MUJOCO_NAMES, NUM_JOINTS
from kinpoly.motion.bvh import read_bvh
from kinpoly.motion.clip import DEFAULT_FPS
from kinpoly.motion.fileio import load_npz
from kinpoly.motion.io import load_motion
from kinpoly.motion.library import MotionLibrary
from kinpoly.motion.retarget import retarget_bvh
from kinpoly.motion.world_joints import read_world_joints

DEFAULT_DATA = Path(__file__).resolve().parents[2] / "shared" / "data"
JOINT_BODIES = MUJOCO_NAMES[1:]  # the 23 bodies with hinges, MuJoCo order
# (23, 3, 2) degrees, in qpos slot order: slot i of body k is about axis BODY_HINGE_ORDERS[k][i]
SLOT_LIMITS = np.array([[JOINT_LIMITS_DEG[n]["xyz".index(a)] for a in order]
                        for n, order in zip(JOINT_BODIES, BODY_HINGE_ORDERS)], dtype=np.float64)
TOP_BODIES = 6
GIMBAL_DEG = 80.0


# --- speed ------------------------------------------------------------------------------------------------


def _time_load_all(files: list[Path]) -> tuple[float, list, list[tuple[str, str]]]:
    """Load every file with ``load_motion``; (seconds, clips, errors)."""
    clips, errors = [], []
    t0 = time.perf_counter()
    for p in files:
        try:
            clips.append(load_motion(p, fps=DEFAULT_FPS))
        except KinpolyError as exc:
            errors.append((str(p), str(exc)))
    return time.perf_counter() - t0, clips, errors


def _time_bvh_split(files: list[Path]) -> tuple[float, float]:
    """(seconds in read_bvh, seconds in retarget_bvh) over all files."""
    parse = retarget = 0.0
    for p in files:
        t0 = time.perf_counter()
        try:
            motion = read_bvh(p)
        except KinpolyError:
            continue
        t1 = time.perf_counter()
        try:
            retarget_bvh(motion, path=p, fps=DEFAULT_FPS)
        except KinpolyError:
            pass
        retarget += time.perf_counter() - t1
        parse += t1 - t0
    return parse, retarget


def _time_npz_split(files: list[Path]) -> tuple[float, float]:
    """(seconds reading the npz, seconds converting) over all files; conversion = read_world_joints - read."""
    parse = convert = 0.0
    for p in files:
        t0 = time.perf_counter()
        try:
            load_npz(p)
        except KinpolyError:
            continue
        t1 = time.perf_counter()
        try:
            read_world_joints(p, fps=DEFAULT_FPS)
        except KinpolyError:
            pass
        t2 = time.perf_counter()
        parse += t1 - t0
        convert += max(0.0, (t2 - t1) - (t1 - t0))
    return parse, convert


def bench_source(files: list[Path], repeats: int, split) -> tuple[dict, list]:
    totals, parses, converts, clips, errors = [], [], [], [], []
    for _ in range(repeats):
        t, clips, errors = _time_load_all(files)
        totals.append(t)
        p, c = split(files)
        parses.append(p)
        converts.append(c)
    frames = sum(c.num_frames for c in clips)
    total = statistics.median(totals)
    res = {"clips": len(clips), "errors": len(errors), "frames": frames, "total_s": round(total, 4),
           "clips_per_s": round(len(clips) / total, 2) if total > 0 else None,
           "frames_per_s": round(frames / total, 1) if total > 0 else None,
           "parse_s": round(statistics.median(parses), 4), "retarget_s": round(statistics.median(converts), 4),
           "total_s_all": [round(t, 4) for t in totals]}
    if errors:
        res["error_examples"] = [f"{Path(p).name}: {e}" for p, e in errors[:5]]
    return res, clips


def bench_cached(roots: list[Path], repeats: int) -> dict:
    firsts, seconds = [], []
    clips = frames = errors = 0
    for _ in range(repeats):
        with tempfile.TemporaryDirectory(prefix="kinpoly-bench-cache-") as tmp:
            t0 = time.perf_counter()
            libs = [MotionLibrary(r, cache_dir=tmp).index() for r in roots]
            t1 = time.perf_counter()
            libs2 = [MotionLibrary(r, cache_dir=tmp).index() for r in roots]
            t2 = time.perf_counter()
        firsts.append(t1 - t0)
        seconds.append(t2 - t1)
        clips = sum(len(lib.entries) for lib in libs2)
        frames = sum(e.frames for lib in libs2 for e in lib.entries)
        errors = sum(len(lib.errors) for lib in libs) + sum(len(lib.errors) for lib in libs2)
    first, second = statistics.median(firsts), statistics.median(seconds)
    return {"clips": clips, "frames": frames, "errors": errors,
            "first_index_s": round(first, 4), "second_index_s": round(second, 4),
            "first_clips_per_s": round(clips / first, 2), "first_frames_per_s": round(frames / first, 1),
            "second_clips_per_s": round(clips / second, 2), "second_frames_per_s": round(frames / second, 1),
            "speedup": round(first / second, 1) if second > 0 else None,
            "first_index_s_all": [round(t, 4) for t in firsts], "second_index_s_all": [round(t, 4) for t in seconds]}


# --- quality ----------------------------------------------------------------------------------------------


def _frac(mask) -> float:
    return round(float(np.mean(mask)), 5)


def _pct(a: np.ndarray, q: float) -> float:
    return round(float(np.percentile(a, q)), 1)


def quality(clips_by_set: dict[str, list]) -> dict:
    nan_clips, first_second, whole_min, angles, set_of_frame = [], [], [], [], []
    for set_name, clips in clips_by_set.items():
        for c in clips:
            label = f"{set_name}:{c.name}"
            if not np.all(np.isfinite(c.qpos)):
                nan_clips.append(label)
                continue
            foot_z = c.foot_lowest_z()
            first_second.append((float(abs(foot_z[: max(1, round(c.fps))].min())), label))
            whole_min.append((float(foot_z.min()), label))
            angles.append(np.rad2deg(c.qpos[:, 7:].reshape(-1, NUM_JOINTS, 3)))
            set_of_frame.append(np.full(c.num_frames, set_name))
    ang = np.concatenate(angles)  # (N, 23, 3) degrees, qpos slot order
    which = np.concatenate(set_of_frame)
    inside = (ang >= SLOT_LIMITS[..., 0]) & (ang <= SLOT_LIMITS[..., 1])
    gimbal = np.abs(ang[:, :, 1]) > GIMBAL_DEG  # (N, 23): middle hinge near its +-90 deg lock
    per_body = {name: {
        "order": order, "out_samples": int((~inside[:, k]).sum()), "in_range": _frac(inside[:, k]),
        "frames_all_in": _frac(inside[:, k].all(axis=1)), "gimbal_frames": _frac(gimbal[:, k]),
        "hinges": {axis: {"limit": SLOT_LIMITS[k, i].tolist(), "in_range": _frac(inside[:, k, i]),
                          "p0.5": _pct(ang[:, k, i], 0.5), "p99.5": _pct(ang[:, k, i], 99.5)}
                   for i, axis in enumerate(order)},
    } for k, (name, order) in enumerate(zip(JOINT_BODIES, BODY_HINGE_ORDERS))}
    worst_first = max(first_second)
    return {
        "clips": sum(len(v) for v in clips_by_set.values()), "frames": int(ang.shape[0]),
        "nan_clips": len(nan_clips), "nan_clip_names": nan_clips[:5],
        "max_abs_foot_z_first_s_m": float(f"{worst_first[0]:.3g}"), "max_abs_foot_z_first_s_clip": worst_first[1],
        "min_foot_z_worst": [[float(f"{z:.3g}"), n] for z, n in sorted(whole_min)[:3]],
        "limit_coverage": _frac(inside), "limit_coverage_frames_all_in": _frac(inside.all(axis=(1, 2))),
        "limit_coverage_by_set": {s: {"frames": int((which == s).sum()), "in_range": _frac(inside[which == s]),
                                      "frames_all_in": _frac(inside[which == s].all(axis=(1, 2)))}
                                  for s in clips_by_set},
        "gimbal_frames_any_body": _frac(gimbal.any(axis=1)), "gimbal_samples": _frac(gimbal),
        "gimbal_worst": sorted(per_body, key=lambda n: -per_body[n]["gimbal_frames"])[:3],
        "top_out_of_range": sorted(per_body, key=lambda n: -per_body[n]["out_samples"])[:TOP_BODIES],
        "per_body": per_body,
    }


# --- output -----------------------------------------------------------------------------------------------


def _table(rows: list[list], header: list[str]) -> str:
    widths = [max(len(str(x)) for x in col) for col in zip(header, *rows)]
    line = lambda r: "  ".join(str(x).rjust(w) if i else str(x).ljust(w)  # noqa: E731
                               for i, (x, w) in enumerate(zip(r, widths)))
    return "\n".join([line(header), "  ".join("-" * w for w in widths)] + [line(r) for r in rows])


def print_report(res: dict) -> None:
    b, s, c, q = res["bandai"], res["samp"], res["cached"], res["quality"]
    print(f"motion I/O benchmark: median of {res['repeats']} repeats, torch threads = {res['threads']}, "
          f"output at {DEFAULT_FPS:g} Hz")
    rows = [[label, r["clips"], r["frames"], f"{r['total_s']:.3f}", f"{r['clips_per_s']:.1f}",
             f"{r['frames_per_s']:.0f}", f"{r['parse_s']:.3f}", f"{r['retarget_s']:.3f}"]
            for label, r in (("bandai  load_motion (bvh)", b), ("samp    load_motion (npz)", s))]
    rows += [[label, c["clips"], c["frames"], f"{c[f'{k}_index_s']:.3f}", f"{c[f'{k}_clips_per_s']:.1f}",
              f"{c[f'{k}_frames_per_s']:.0f}", "-", "-"]
             for k, label in (("first", "library first index (cold)"), ("second", "library second index (cached)"))]
    print(_table(rows, ["path", "clips", "frames", "total_s", "clips/s", "frames/s", "parse_s", "retarget_s"]))
    print(f"(bandai parse = read_bvh, retarget = retarget_bvh; samp parse = load_npz, retarget = "
          f"read_world_joints - its npz read; cache speed-up {c['speedup']}x; load errors: bandai "
          f"{b['errors']}, samp {s['errors']}, library {c['errors']})")

    print(f"\nretarget quality over {q['clips']} clips / {q['frames']} frames (bandai + samp)")
    print(f"  clips with any NaN: {q['nan_clips']}")
    print(f"  max over clips of |min foot z in the first second| (ground alignment): {q['max_abs_foot_z_first_s_m']:.3g} m "
          f"({q['max_abs_foot_z_first_s_clip']})")
    print("  info: minimum foot z over whole clips, worst 3: "
          + ", ".join(f"{z:.3g} m ({n})" for z, n in q["min_foot_z_worst"]))
    sets = ", ".join(f"{k} {v['in_range']:.4f} / {v['frames_all_in']:.4f}"
                     for k, v in q["limit_coverage_by_set"].items())
    print(f"  joint-limit coverage, samples / frames with all 69 hinges inside: {q['limit_coverage']:.4f} / "
          f"{q['limit_coverage_frames_all_in']:.4f} ({sets})")
    pb = q["per_body"]
    worst = ", ".join(f"{n} ({pb[n]['order']}) {pb[n]['gimbal_frames']:.4f}" for n in q["gimbal_worst"])
    print(f"  gimbal proximity, |middle hinge| > {GIMBAL_DEG:g} deg: frames with any body "
          f"{q['gimbal_frames_any_body']:.4f}, samples {q['gimbal_samples']:.5f}; worst bodies: {worst}")
    print(f"  the {TOP_BODIES} bodies with the most out-of-range samples (degrees; hinges by axis in nesting order):")
    rows = []
    for name in q["top_out_of_range"]:
        body = pb[name]
        for i, (axis, h) in enumerate(body["hinges"].items()):
            lead = [name, body["order"], body["out_samples"], f"{body['frames_all_in']:.4f}"] if i == 0 else [""] * 4
            rows.append(lead + [axis, f"[{h['limit'][0]:g}, {h['limit'][1]:g}]", f"{h['in_range']:.4f}",
                                f"{h['p0.5']:.1f}", f"{h['p99.5']:.1f}"])
    print(_table(rows, ["body", "order", "out", "frames_in", "axis", "limit", "in_range", "p0.5", "p99.5"]))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", type=Path, default=DEFAULT_DATA, help=f"shared data folder (default {DEFAULT_DATA})")
    ap.add_argument("--repeats", type=int, default=3, help="timed repeats; the median is reported")
    ap.add_argument("--json", action="store_true", help="print only the JSON line")
    args = ap.parse_args(argv)
    if args.repeats < 1:
        ap.error("--repeats must be at least 1")
    data = args.data.resolve()
    bandai_dir, samp_dir = data / "bandai", data / "samp"
    bandai, samp = sorted(bandai_dir.rglob("*.bvh")), sorted(samp_dir.glob("*.npz"))
    if not bandai or not samp:
        sys.exit(f"motion_io benchmark: no .bvh under {bandai_dir} or no .npz in {samp_dir}; pass --data DIR "
                 f"pointing at the shared data (with bandai/ and samp/ inside)")

    torch.set_num_threads(1)
    t_start = time.perf_counter()
    res_b, clips_b = bench_source(bandai, args.repeats, _time_bvh_split)
    res_s, clips_s = bench_source(samp, args.repeats, _time_npz_split)
    res_c = bench_cached([bandai_dir, samp_dir], args.repeats)
    res = {"bandai": res_b, "samp": res_s, "cached": res_c, "quality": quality({"bandai": clips_b, "samp": clips_s}),
           "repeats": args.repeats, "threads": torch.get_num_threads(), "data": str(data),
           "wall_s": round(time.perf_counter() - t_start, 2)}
    if not args.json:
        print_report(res)
        print(f"(benchmark wall time {res['wall_s']:.1f} s)")
    print(json.dumps(res, separators=(",", ":")))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
