"""Build an egocentric dataset from a folder of real motion: ``kinpoly data synth``.

Sources (any mix under ``--source``, read through the cached ``MotionLibrary``):

* sit clips (SAMP world-joint npz with ``action = "sit"``) -> ``sit`` sequences (real motion, fitted seat);
* Bandai locomotion, by content: ``walk-turn-*`` -> ``avoid``; ``walk`` -> ``push`` and ``step``;
  walking, turning and running -> ``loco``;
* other clips whose root moves at >= 0.3 m/s on average (e.g. CMU or AMASS walks) count as locomotion.

Each source clip is used in several variants (original and left-right mirrored, each with its own random
re-placement / object placement) until every action has ``per_action`` sequences or its sources are
exhausted. A sequence goes to the split of its source clip: Bandai clips by style (``test_styles``, as
the controller's split), other clips by a stable hash of their name (``test_fraction``), so no source
clip is on both sides. With ``val_fraction`` > 0 a share of the source clips that are not held out for
testing (by another stable hash of their name, whatever their style) makes a third split, ``val``, for
choosing between checkpoints; the test split is the same with or without it. ``val_styles`` sends
every clip of those Bandai styles to ``val`` as well, so that checkpoints can be chosen on styles no
training sequence has, as the test split's are (ours; hold them out of the controller's training too,
``uhc distill --test happy,youthful,<val styles>``). The camera the estimator
sees gets the VIO noise model and the object the detection noise model (``scene.noise``) unless ``clean``.
``speed`` != 1 (ours) plays every source clip that many times faster (resampled to its own rate) before
it is synthesized, for styles that walk faster or slower than the sources: the held-out test styles'
step-up walks are 1.21 m/s (median) where the training styles' are 1.08; the sequences' names get
``-x<speed>``, their meta ``speed``.

The whole dataset is written into a temporary folder beside ``out`` and renamed at the end, so an
interrupted build leaves no half dataset behind: ``out/{train,test[,val]}/<action>/<name>.npz`` and
``out/index.json`` (config, per-sequence rows with their checks, skipped sources and why).
"""

from __future__ import annotations

import hashlib
import json
import shutil
import tempfile
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Callable

import numpy as np
from tqdm import tqdm

from kinpoly.errors import KinpolyError
from kinpoly.motion.clip import MotionClip
from kinpoly.motion.library import LibraryEntry, MotionLibrary
from kinpoly.scene.noise import DetectionNoise, VioNoise, apply_detection_noise, apply_vio_noise
from kinpoly.scene.sequence import ACTIONS, EgoSequence, save_sequence
from kinpoly.synth.avoid import synth_avoid
from kinpoly.synth.common import SynthSkip
from kinpoly.synth.loco import synth_loco
from kinpoly.synth.mirror import mirror_clip
from kinpoly.synth.push import synth_push
from kinpoly.synth.sit import synth_sit
from kinpoly.synth.step import synth_step

SYNTHESIZERS: dict[str, Callable[..., EgoSequence]] = {
    "sit": synth_sit, "push": synth_push, "step": synth_step, "avoid": synth_avoid, "loco": synth_loco,
}
#: Bandai contents each action draws on
CONTENTS = {
    "avoid": ("walk-turn-left", "walk-turn-right"),
    "push": ("walk",),
    "step": ("walk",),
    "loco": ("walk", "walk-turn-left", "walk-turn-right", "walk-left", "walk-right", "walk-back", "run", "dash"),
}
MIN_LOCO_SPEED = 0.3  # m/s: an unlabelled clip moving slower than this is not used as locomotion


@dataclass
class SynthConfig:
    """What ``build_dataset`` makes; saved in ``index.json``."""

    per_action: int = 50  #: sequences per action (all splits together)
    seed: int = 0  #: one seed for the whole build; each sequence's own seed is in its meta
    actions: tuple[str, ...] = ACTIONS  #: which actions to build
    test_styles: tuple[str, ...] = ("happy", "youthful")  #: Bandai styles held out (the controller's split)
    test_fraction: float = 0.2  #: share of other source clips (by name hash) held out
    val_fraction: float = 0.0  #: share of the remaining source clips (another name hash) in ``val`` (ours)
    val_styles: tuple[str, ...] = ()  #: Bandai styles whose clips all go to ``val`` (ours; not test styles)
    max_variants: int = 4  #: uses of one source clip per action (alternately mirrored)
    speed: float = 1.0  #: every source clip played this many times faster before synthesis (ours; module doc)
    clean: bool = False  #: no VIO / detection noise on the inputs
    vio: VioNoise = field(default_factory=VioNoise)
    detection: DetectionNoise = field(default_factory=DetectionNoise)


def _hash_unit(text: str) -> float:
    return int(hashlib.sha1(text.encode()).hexdigest()[:12], 16) / float(16 ** 12)


def _split_of(entry: LibraryEntry, cfg: SynthConfig) -> str:
    style = entry.get("style")
    test = style in cfg.test_styles if style else _hash_unit(entry.name) < cfg.test_fraction
    if test:
        return "test"
    in_val = (style in cfg.val_styles) if style else False
    return "val" if in_val or _hash_unit(f"val:{entry.name}") < cfg.val_fraction else "train"


def _mean_speed(clip: MotionClip) -> float:
    xy = clip.qpos[:, :2]
    return float(np.linalg.norm(xy[-1] - xy[0]) / max(clip.duration_s, 1e-9))


def candidates(library: MotionLibrary, action: str) -> list[LibraryEntry]:
    """The library entries an action can be built from (module doc)."""
    out = []
    for e in library.entries:
        if action == "sit":
            if e.get("action") == "sit":
                out.append(e)
        elif e.get("content"):
            if e.get("content") in CONTENTS[action]:
                out.append(e)
        elif action == "loco" and e.get("action") != "sit" and e.duration_s >= 4.0:
            if _mean_speed(library.load(e.path)) >= MIN_LOCO_SPEED:
                out.append(e)
    return out


def _add_inputs(seq: EgoSequence, cfg: SynthConfig, rng: np.random.Generator) -> EgoSequence:
    """The camera and object as the estimator would receive them (noisy unless ``clean``)."""
    if cfg.clean:
        seq.meta["input_noise"] = None
        return seq
    seq.head_pose_input = apply_vio_noise(seq.head_pose, cfg.vio, rng)
    if seq.object_pose is not None:
        seq.object_pose_input = apply_detection_noise(seq.object_pose, seq.head_pose, cfg.detection, rng)
    seq.meta["input_noise"] = {"vio": asdict(cfg.vio), "detection": asdict(cfg.detection), "synthetic": True}
    return seq


def _make_one(library: MotionLibrary, action: str, entry: LibraryEntry, variant: int, seed: int,
              cfg: SynthConfig):
    """One sequence (or the reason it could not be made) for ``entry``'s ``variant``."""
    rng = np.random.default_rng(seed)
    clip = library.load(entry.path)
    if cfg.speed != 1.0:
        clip = replace(clip, fps=clip.fps * cfg.speed).resampled(clip.fps)
    mirrored = variant % 2 == 1
    if mirrored:
        clip = mirror_clip(clip)
    try:
        seq = SYNTHESIZERS[action](clip, rng)
    except SynthSkip as exc:
        return None, str(exc)
    speed = "" if cfg.speed == 1.0 else f"-x{cfg.speed:g}"
    seq.name = f"{action}-{entry.name}{speed}-v{variant}"
    seq.meta.update(seed=seed, variant=variant, mirrored=mirrored, source=entry.path, speed=cfg.speed)
    return _add_inputs(seq, cfg, rng), None


def build_dataset(source: str | Path, out: str | Path, config: SynthConfig | None = None,
                  overwrite: bool = False, progress: bool = True, cache_dir: str | Path | None = None) -> dict:
    """Build the dataset (module doc); returns the index written to ``out/index.json``."""
    cfg = config or SynthConfig()
    out = Path(out)
    unknown = set(cfg.actions) - set(ACTIONS)
    if unknown:
        raise KinpolyError(f"unknown action(s) {sorted(unknown)}; expected some of {', '.join(ACTIONS)}")
    if not 0.5 <= cfg.speed <= 2.0:
        raise KinpolyError(f"speed must be in [0.5, 2], got {cfg.speed}")
    if not 0.0 <= cfg.val_fraction < 1.0:
        raise KinpolyError(f"val_fraction must be in [0, 1), got {cfg.val_fraction}")
    shared = set(cfg.val_styles) & set(cfg.test_styles)
    if shared:
        raise KinpolyError(f"val_styles and test_styles share {sorted(shared)}; a style can be held out for one "
                           "of them only")
    if out.exists() and any(out.iterdir()) and not overwrite:
        raise KinpolyError("output folder exists and is not empty (pass --overwrite to replace it)", out)
    library = MotionLibrary(source, cache_dir=cache_dir).index(progress=progress)
    if not library.entries:
        raise KinpolyError("no readable motion files", source)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    rows, skipped, shortfall = [], [], {}
    try:
        for a_idx, action in enumerate(cfg.actions):
            pool = candidates(library, action)
            order = np.random.default_rng([cfg.seed, a_idx]).permutation(len(pool))
            made = 0
            bar = tqdm(total=cfg.per_action, desc=action, unit="seq", disable=not progress)
            for variant in range(cfg.max_variants):
                for i in order:
                    if made >= cfg.per_action:
                        break
                    entry = pool[i]
                    seed = int(np.random.default_rng([cfg.seed, a_idx, int(i), variant]).integers(2**31))
                    seq, why = _make_one(library, action, entry, variant, seed, cfg)
                    if seq is None:
                        if variant == 0:
                            skipped.append({"action": action, "source": entry.path, "why": why})
                        continue
                    split = _split_of(entry, cfg)
                    rel = Path(split) / action / f"{seq.name}.npz"
                    save_sequence(seq, tmp / rel)
                    rows.append({"file": str(rel), "split": split, **seq.info(),
                                 "checks": seq.meta.get("checks", {})})
                    made += 1
                    bar.update(1)
            bar.close()
            if made < cfg.per_action:
                shortfall[action] = {"made": made, "candidates": len(pool)}
        index = {"config": asdict(cfg), "source": str(source), "sequences": len(rows), "rows": rows,
                 "skipped_sources": skipped, "shortfall": shortfall}
        (tmp / "index.json").write_text(json.dumps(index, indent=1))
        if out.exists():
            shutil.rmtree(out)
        tmp.rename(out)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp)
    return index
