"""Motion I/O benchmark and retargeting quality report.

Usage::

    python benchmarks/motion_io.py [--data DIR] [--repeats 3] [--json]

Section 1 (speed), single-threaded torch:

* ``bandai``: every ``data/bandai/**/*.bvh`` loaded and retargeted with ``kinpoly.motion.io.load_motion``
  (no cache), ``--repeats`` times; the median clips/s and frames/s (output frames at 30 Hz), and the split
  between BVH parsing (``read_bvh``) and retargeting (``retarget_bvh``) from a separate timed pass.
* ``samp``: the same for ``data/samp/*.npz``; the split is reading the npz (``load_npz``) against the
  conversion (``read_world_joints`` minus its own npz read).
* ``cached``: ``MotionLibrary`` over data/bandai and data/samp with a fresh temporary cache dir: the first
  index (convert + write the cache) against the second (read the cache).

Section 2 (quality), over all Bandai and SAMP clips as retargeted: clips with any NaN, the largest
|lowest foot z| at frame 0, and the joint-limit coverage: the fraction of frames x hinges whose angle lies
inside ``kinpoly.humanoid.mjcf.JOINT_LIMITS_DEG`` (hinges x, y, z per body, MuJoCo body order =
``qpos[7:].reshape(23, 3)``), overall and per body.

Hinge angles come from an intrinsic xyz Euler decomposition, whose middle (y) angle lies in [-90, 90] deg;
a rotation past 90 deg about y shows up as (x + 180, +-180 - y, z + 180). The report therefore also counts,
per body, the samples that are out of range as stored but whose equivalent other Euler branch is in range
("branch-fixable"), and gives percentiles on the branch that is closer to zero as well.

The table goes to stdout, followed by one JSON line with every number (``--json``: the JSON line only).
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
from kinpoly.humanoid.fk import forward_kinematics_np, geom_lowest_z
from kinpoly.humanoid.mjcf import JOINT_LIMITS_DEG
from kinpoly.humanoid.skeleton import FOOT_BODIES, HINGE_AXES, MUJOCO_NAMES, NUM_JOINTS
from kinpoly.motion.bvh import read_bvh
from kinpoly.motion.clip import DEFAULT_FPS
from kinpoly.motion.fileio import load_npz
from kinpoly.motion.io import load_motion
from kinpoly.motion.library import MotionLibrary
from kinpoly.motion.retarget import retarget_bvh
from kinpoly.motion.world_joints import read_world_joints

DEFAULT_DATA = Path(__file__).resolve().parents[2] / "shared" / "data"
JOINT_BODIES = MUJOCO_NAMES[1:]  # the 23 bodies with hinges, MuJoCo order
FOOT_IDX = [MUJOCO_NAMES.index(n) for n in FOOT_BODIES]
LIMITS = np.array([JOINT_LIMITS_DEG[n] for n in JOINT_BODIES], dtype=np.float64)  # (23, 3, 2) degrees
TOP_BODIES = 5


# ---------------------------------------------------------------------------------------------------------
# speed
# ---------------------------------------------------------------------------------------------------------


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
    totals, parses, converts = [], [], []
    clips, errors = [], []
    for _ in range(repeats):
        t, clips, errors = _time_load_all(files)
        totals.append(t)
        p, c = split(files)
        parses.append(p)
        converts.append(c)
    frames = sum(c.num_frames for c in clips)
    total = statistics.median(totals)
    res = {
        "clips": len(clips), "errors": len(errors), "frames": frames,
        "total_s": round(total, 4),
        "clips_per_s": round(len(clips) / total, 2) if total > 0 else None,
        "frames_per_s": round(frames / total, 1) if total > 0 else None,
        "parse_s": round(statistics.median(parses), 4),
        "retarget_s": round(statistics.median(converts), 4),
        "total_s_all": [round(t, 4) for t in totals],
    }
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
    return {
        "clips": clips, "frames": frames, "errors": errors,
        "first_index_s": round(first, 4), "second_index_s": round(second, 4),
        "first_clips_per_s": round(clips / first, 2), "first_frames_per_s": round(frames / first, 1),
        "second_clips_per_s": round(clips / second, 2), "second_frames_per_s": round(frames / second, 1),
        "speedup": round(first / second, 1) if second > 0 else None,
        "first_index_s_all": [round(t, 4) for t in firsts],
        "second_index_s_all": [round(t, 4) for t in seconds],
    }


# ---------------------------------------------------------------------------------------------------------
# quality
# ---------------------------------------------------------------------------------------------------------


def _wrap_deg(a: np.ndarray) -> np.ndarray:
    return (a + 180.0) % 360.0 - 180.0


def _other_branch(ang: np.ndarray) -> np.ndarray:
    """The equivalent intrinsic-xyz triple (x + 180, +-180 - y, z + 180), degrees, (..., 3)."""
    x, y, z = ang[..., 0], ang[..., 1], ang[..., 2]
    y2 = np.where(y >= 0, 180.0 - y, -180.0 - y)
    return np.stack([_wrap_deg(x + 180.0), y2, _wrap_deg(z + 180.0)], axis=-1)


def _inside(ang: np.ndarray) -> np.ndarray:
    """(N, 23, 3) degrees -> bool, inside the model's range (inclusive)."""
    return (ang >= LIMITS[..., 0]) & (ang <= LIMITS[..., 1])


def _pct(a: np.ndarray, q: float) -> float:
    return round(float(np.percentile(a, q)), 1)


def quality(clips_by_set: dict[str, list], errors_by_set: dict[str, int]) -> dict:
    nan_clips = 0
    foot0 = []  # (|z|, name)
    hinge_parts, set_of_frame = [], []
    for set_name, clips in clips_by_set.items():
        for c in clips:
            q = c.qpos
            if not np.all(np.isfinite(q)):
                nan_clips += 1
                continue
            pos, mats = forward_kinematics_np(q[:1])
            z0 = float(geom_lowest_z(pos, mats)[0, FOOT_IDX].min())
            foot0.append((abs(z0), f"{set_name}:{c.name}"))
            hinge_parts.append(np.rad2deg(q[:, 7:].reshape(-1, NUM_JOINTS, 3)))
            set_of_frame.append(np.full(q.shape[0], set_name))
    ang = np.concatenate(hinge_parts)  # (N, 23, 3) degrees
    which = np.concatenate(set_of_frame)
    inside = _inside(ang)
    alt = _other_branch(ang)
    alt_inside = _inside(alt)
    # Branch closer to zero per (frame, body): the other branch when it shrinks |x| + |z|.
    use_alt = (np.abs(alt[..., 0]) + np.abs(alt[..., 2])) < (np.abs(ang[..., 0]) + np.abs(ang[..., 2]))
    near = np.where(use_alt[..., None], alt, ang)
    near_inside = _inside(near)

    n = ang.shape[0]
    per_body = {}
    for b, name in enumerate(JOINT_BODIES):
        ins = inside[:, b]
        fixable = (~ins.all(axis=1)) & alt_inside[:, b].all(axis=1)
        per_body[name] = {
            "in_range": round(float(ins.mean()), 5),
            "out_samples": int((~ins).sum()),
            "frames_all_in": round(float(ins.all(axis=1).mean()), 5),
            "branch_fixable_frames": round(float(fixable.mean()), 5),
            "other_branch_frames": round(float(use_alt[:, b].mean()), 5),
            "near_branch_in_range": round(float(near_inside[:, b].mean()), 5),
            "hinges": {
                axis: {
                    "limit": [float(v) for v in LIMITS[b, h]],
                    "in_range": round(float(ins[:, h].mean()), 5),
                    "p1": _pct(ang[:, b, h], 1), "p99": _pct(ang[:, b, h], 99),
                    "p0.25": _pct(ang[:, b, h], 0.25), "p99.75": _pct(ang[:, b, h], 99.75),
                    "min": round(float(ang[:, b, h].min()), 1), "max": round(float(ang[:, b, h].max()), 1),
                    "near_p0.25": _pct(near[:, b, h], 0.25), "near_p1": _pct(near[:, b, h], 1),
                    "near_p99": _pct(near[:, b, h], 99), "near_p99.75": _pct(near[:, b, h], 99.75),
                }
                for h, axis in enumerate(HINGE_AXES)
            },
        }
    top = sorted(per_body, key=lambda k: -per_body[k]["out_samples"])[:TOP_BODIES]
    by_set, per_body_by_set = {}, {}
    for s in clips_by_set:
        m = which == s
        by_set[s] = {"frames": int(m.sum()), "in_range": round(float(inside[m].mean()), 5),
                     "frames_all_in": round(float(inside[m].all(axis=(1, 2)).mean()), 5)}
        per_body_by_set[s] = {
            name: {"in_range": round(float(inside[m, b].mean()), 5),
                   "median": [round(float(v), 1) for v in np.median(ang[m, b], axis=0)],
                   "near_p0.25": [_pct(near[m, b, h], 0.25) for h in range(3)],
                   "near_p99.75": [_pct(near[m, b, h], 99.75) for h in range(3)]}
            for b, name in enumerate(JOINT_BODIES)}
    worst = max(foot0)
    return {
        "clips": sum(len(v) for v in clips_by_set.values()),
        "frames": n,
        "load_errors": sum(errors_by_set.values()),
        "nan_clips": nan_clips,
        "max_abs_foot_z0_m": float(f"{worst[0]:.3g}"),
        "max_abs_foot_z0_clip": worst[1],
        "limit_coverage": round(float(inside.mean()), 5),
        "limit_coverage_frames_all_in": round(float(inside.all(axis=(1, 2)).mean()), 5),
        "limit_coverage_near_branch": round(float(near_inside.mean()), 5),
        "limit_coverage_by_set": by_set,
        "top_out_of_range": top,
        "per_body_by_set": per_body_by_set,
        "per_body": per_body,
    }


# ---------------------------------------------------------------------------------------------------------
# output
# ---------------------------------------------------------------------------------------------------------


def _table(rows: list[list[str]], header: list[str]) -> str:
    cols = list(zip(header, *rows))
    widths = [max(len(str(x)) for x in col) for col in cols]
    line = lambda r: "  ".join(str(x).rjust(w) if i else str(x).ljust(w)  # noqa: E731
                               for i, (x, w) in enumerate(zip(r, widths)))
    out = [line(header), "  ".join("-" * w for w in widths)]
    out += [line(r) for r in rows]
    return "\n".join(out)


def print_report(res: dict) -> None:
    b, s, c = res["bandai"], res["samp"], res["cached"]
    print(f"motion I/O benchmark: median of {res['repeats']} repeats, torch threads = {res['threads']}, "
          f"output at {DEFAULT_FPS:g} Hz")
    rows = [
        ["bandai  load_motion (bvh)", b["clips"], b["frames"], f"{b['total_s']:.3f}", f"{b['clips_per_s']:.1f}",
         f"{b['frames_per_s']:.0f}", f"{b['parse_s']:.3f}", f"{b['retarget_s']:.3f}"],
        ["samp    load_motion (npz)", s["clips"], s["frames"], f"{s['total_s']:.3f}", f"{s['clips_per_s']:.1f}",
         f"{s['frames_per_s']:.0f}", f"{s['parse_s']:.3f}", f"{s['retarget_s']:.3f}"],
        ["library first index (cold)", c["clips"], c["frames"], f"{c['first_index_s']:.3f}",
         f"{c['first_clips_per_s']:.1f}", f"{c['first_frames_per_s']:.0f}", "-", "-"],
        ["library second index (cached)", c["clips"], c["frames"], f"{c['second_index_s']:.3f}",
         f"{c['second_clips_per_s']:.1f}", f"{c['second_frames_per_s']:.0f}", "-", "-"],
    ]
    print(_table(rows, ["path", "clips", "frames", "total_s", "clips/s", "frames/s", "parse_s", "retarget_s"]))
    print(f"(bandai parse = read_bvh, retarget = retarget_bvh; samp parse = load_npz, retarget = "
          f"read_world_joints - its npz read; cache speed-up {c['speedup']}x; load errors: bandai "
          f"{b['errors']}, samp {s['errors']}, library {c['errors']})")
    q = res["quality"]
    print()
    print(f"retarget quality over {q['clips']} clips / {q['frames']} frames (bandai + samp)")
    print(f"  clips with any NaN: {q['nan_clips']}   load errors: {q['load_errors']}")
    print(f"  max |lowest foot z at frame 0|: {q['max_abs_foot_z0_m']:.3g} m ({q['max_abs_foot_z0_clip']})")
    sets = ", ".join(f"{k} {v['in_range']:.4f}" for k, v in q["limit_coverage_by_set"].items())
    print(f"  joint-limit coverage (frames x hinges inside JOINT_LIMITS_DEG): {q['limit_coverage']:.4f} "
          f"({sets}); frames with all 69 inside: {q['limit_coverage_frames_all_in']:.4f}")
    print(f"  coverage if each (frame, body) used the Euler branch closer to zero: "
          f"{q['limit_coverage_near_branch']:.4f}")
    print(f"  the {TOP_BODIES} bodies with the most out-of-range samples (angles in degrees):")
    rows = []
    for name in q["top_out_of_range"]:
        pb = q["per_body"][name]
        for i, axis in enumerate(HINGE_AXES):
            h = pb["hinges"][axis]
            lo, hi = h["limit"]
            rows.append([name if i == 0 else "", f"{pb['in_range']:.4f}" if i == 0 else "",
                         f"{pb['out_samples']}" if i == 0 else "",
                         f"{pb['branch_fixable_frames']:.4f}" if i == 0 else "",
                         axis, f"[{lo:g}, {hi:g}]", f"{h['in_range']:.4f}", f"{h['p1']:.1f}", f"{h['p99']:.1f}",
                         f"{h['near_p1']:.1f}", f"{h['near_p99']:.1f}"])
    print(_table(rows, ["body", "in_range", "out", "fixable", "hinge", "limit", "in_range", "p1", "p99",
                        "near_p1", "near_p99"]))
    print("  (fixable: fraction of frames out of range as stored whose other Euler branch is fully in range;"
          " near_*: percentiles on the branch closer to zero)")
    sets = list(q["per_body_by_set"])
    print("  per body and source: fraction of samples in range, median angle (x, y, z) in degrees:")
    rows = []
    for name in JOINT_BODIES:
        row = [name]
        for st in sets:
            pb = q["per_body_by_set"][st][name]
            row += [f"{pb['in_range']:.4f}", " ".join(f"{v:7.1f}" for v in pb["median"])]
        rows.append(row)
    print(_table(rows, ["body"] + [h for st in sets for h in (f"{st} in", f"{st} median x y z")]))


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
    for d in (bandai_dir, samp_dir):
        if not d.is_dir():
            sys.exit(f"motion_io benchmark: data folder {d} not found; pass --data DIR pointing at the shared "
                     f"data (with bandai/ and samp/ inside)")
    bandai = sorted(bandai_dir.rglob("*.bvh"))
    samp = sorted(samp_dir.glob("*.npz"))
    if not bandai or not samp:
        sys.exit(f"motion_io benchmark: no .bvh under {bandai_dir} or no .npz in {samp_dir}")

    torch.set_num_threads(1)
    t_start = time.perf_counter()
    res_b, clips_b = bench_source(bandai, args.repeats, _time_bvh_split)
    res_s, clips_s = bench_source(samp, args.repeats, _time_npz_split)
    res_c = bench_cached([bandai_dir, samp_dir], args.repeats)
    qual = quality({"bandai": clips_b, "samp": clips_s}, {"bandai": res_b["errors"], "samp": res_s["errors"]})
    res = {"bandai": res_b, "samp": res_s, "cached": res_c, "quality": qual, "repeats": args.repeats,
           "threads": torch.get_num_threads(), "data": str(data),
           "wall_s": round(time.perf_counter() - t_start, 2)}
    if not args.json:
        print_report(res)
        print(f"(benchmark wall time {res['wall_s']:.1f} s)")
    print(json.dumps(res, separators=(",", ":")))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
