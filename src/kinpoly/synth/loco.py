"""``loco`` sequences: a real locomotion clip as captured, no object, optionally re-placed or mirrored."""

from __future__ import annotations

import numpy as np

from kinpoly.motion.clip import MotionClip
from kinpoly.scene.sequence import EgoSequence
from kinpoly.synth.common import SynthSkip, make_sequence, physics_checks
from kinpoly.synth.mirror import augmentation_record, draw_placement, mirror_clip, placed_clip

MIN_SECONDS = 4.0


def synth_loco(clip: MotionClip, rng: np.random.Generator, yaw: float | None = None, offset=None,
               mirror: bool = False, min_s: float = MIN_SECONDS) -> EgoSequence:
    """A ``loco`` sequence from a real clip (its ``valid_range``, if recorded).

    ``mirror`` mirrors it left-right; then the whole motion is rotated by ``yaw`` (rad) about z through
    the origin and moved by ``offset`` (2,) m, each drawn from ``rng`` when None (``draw_placement``).
    ``SynthSkip`` when the clip is shorter than ``min_s`` seconds.

    ``meta``: ``synthetic`` False, ``augmentation`` {yaw, offset, mirror}, ``source_frames`` [a, b),
    ``checks`` = ``physics_checks`` against the source frames.
    """
    lo, hi = clip.meta.get("valid_range", (0, clip.num_frames))
    lo, hi = max(int(lo), 0), min(int(hi), clip.num_frames)
    if (hi - lo) / clip.fps < min_s:
        raise SynthSkip(f"{clip.name}: {(hi - lo) / clip.fps:.1f} s is shorter than {min_s:g} s")
    source = clip.trimmed(lo, hi)
    yaw, offset = draw_placement(rng, yaw, offset)
    moved = placed_clip(mirror_clip(source) if mirror else source, yaw, offset)
    seq = make_sequence(f"loco-{clip.name}", "loco", moved.qpos, source, synthetic=False,
                        augmentation=augmentation_record(clip, yaw, offset, mirror),
                        source_frames=[lo, hi])
    seq.meta["checks"] = physics_checks(seq, source)
    return seq
