"""Reading and writing BVH (Biovision Hierarchy) motion files.

Conventions (the usual ones):

* ``HIERARCHY`` holds one ``ROOT`` block; each block has an ``OFFSET x y z``, an optional
  ``CHANNELS n name...`` line, child ``JOINT`` blocks and at most one ``End Site``.
* Channel names are ``Xposition Yposition Zposition Xrotation Yrotation Zrotation`` in any
  order, on any joint.  Rotation channels are in degrees and are applied intrinsically in
  the listed order: local rotation = R_first @ R_second @ R_third.
* Position channels *replace* the matching components of ``OFFSET``; the components without
  a position channel come from ``OFFSET``.
* ``MOTION`` holds ``Frames: N``, ``Frame Time: dt`` and N lines with one value per channel,
  in joint order (the order the joints appear in the file) and channel order.

Joints are stored in file order (depth-first), so a parent always comes before its
children.  Any user-caused problem raises :class:`kinpoly.errors.KinpolyError` naming the
file and, where it helps, the line.
"""

from __future__ import annotations

import os
import re
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from kinpoly.errors import KinpolyError
from kinpoly.geometry.rotations import euler_to_matrix, matrix_to_euler

__all__ = [
    "CHANNEL_NAMES",
    "BvhSkeleton",
    "BvhMotion",
    "read_bvh",
    "parse_bvh",
    "write_bvh",
    "format_bvh",
]

#: The six channel names BVH knows, in their canonical spelling.
CHANNEL_NAMES = ("Xposition", "Yposition", "Zposition", "Xrotation", "Yrotation", "Zrotation")
_CANONICAL = {name.lower(): name for name in CHANNEL_NAMES}
_AXIS = {"X": 0, "Y": 1, "Z": 2}

_FRAMES_RE = re.compile(r"^\s*frames\s*:?\s*(\S*)\s*(.*)$", re.IGNORECASE)
_FRAME_TIME_RE = re.compile(r"^\s*frame\s+time\s*:?\s*(\S*)\s*(.*)$", re.IGNORECASE)


def _canonical_channel(name: str) -> str | None:
    return _CANONICAL.get(name.lower())


# --------------------------------------------------------------------------------------
# Data classes
# --------------------------------------------------------------------------------------


@dataclass
class BvhSkeleton:
    """A BVH joint hierarchy.

    names:     joint names, J of them (End Sites are not joints).
    parents:   (J,) int, -1 for the root; ``parents[j] < j`` for every other joint.
    offsets:   (J, 3) float, the OFFSET of each joint relative to its parent.
    channels:  per joint, its channel names in file order (may be empty).
    end_sites: joint index -> (3,) OFFSET of that joint's End Site.
    """

    names: list[str]
    parents: np.ndarray
    offsets: np.ndarray
    channels: list[list[str]]
    end_sites: dict[int, np.ndarray] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.names = [str(n) for n in self.names]
        num = len(self.names)
        if num == 0:
            raise KinpolyError("BVH skeleton has no joints")
        if len(set(self.names)) != num:
            dup = sorted({n for n in self.names if self.names.count(n) > 1})
            raise KinpolyError(f"BVH skeleton has duplicate joint names: {dup}")
        parents = np.asarray(self.parents)
        if parents.shape != (num,) or (parents.size and not np.issubdtype(parents.dtype, np.integer)):
            raise KinpolyError(f"BVH skeleton parents must be {num} integers, got shape {parents.shape}")
        self.parents = parents.astype(np.int64)
        if self.parents[0] != -1:
            raise KinpolyError("BVH skeleton: joint 0 must be the root (parent -1)")
        for j in range(1, num):
            if not 0 <= self.parents[j] < j:
                raise KinpolyError(
                    f"BVH skeleton: joint {j} ({self.names[j]!r}) has parent {self.parents[j]}; "
                    "every non-root joint needs a parent with a smaller index"
                )
        offsets = np.asarray(self.offsets, dtype=np.float64)
        if offsets.shape != (num, 3):
            raise KinpolyError(f"BVH skeleton offsets must have shape ({num}, 3), got {offsets.shape}")
        if not np.all(np.isfinite(offsets)):
            raise KinpolyError("BVH skeleton offsets contain NaN or infinite values")
        self.offsets = offsets
        if len(self.channels) != num:
            raise KinpolyError(f"BVH skeleton needs channels for {num} joints, got {len(self.channels)}")
        chans: list[list[str]] = []
        for j, joint_channels in enumerate(self.channels):
            if isinstance(joint_channels, str):
                raise KinpolyError(f"BVH skeleton: channels of joint {self.names[j]!r} must be a list of names")
            canon = []
            for c in joint_channels:
                cc = _canonical_channel(str(c))
                if cc is None:
                    raise KinpolyError(f"BVH skeleton: unknown channel {c!r} on joint {self.names[j]!r}")
                canon.append(cc)
            if len(set(canon)) != len(canon):
                raise KinpolyError(f"BVH skeleton: joint {self.names[j]!r} repeats a channel: {canon}")
            chans.append(canon)
        self.channels = chans
        sites: dict[int, np.ndarray] = {}
        for key, off in dict(self.end_sites).items():
            k = int(key)
            if not 0 <= k < num:
                raise KinpolyError(f"BVH skeleton: End Site on joint index {key}, which does not exist")
            arr = np.asarray(off, dtype=np.float64)
            if arr.shape != (3,) or not np.all(np.isfinite(arr)):
                raise KinpolyError(f"BVH skeleton: End Site offset of joint {self.names[k]!r} must be 3 finite numbers")
            sites[k] = arr
        self.end_sites = sites

    # -- convenience -------------------------------------------------------------------

    @property
    def num_joints(self) -> int:
        return len(self.names)

    @property
    def num_channels(self) -> int:
        """Total channel count, i.e. the number of values in each MOTION line."""
        return sum(len(c) for c in self.channels)

    def channel_starts(self) -> np.ndarray:
        """(J,) index of each joint's first column in the MOTION values."""
        counts = np.array([len(c) for c in self.channels], dtype=np.int64)
        return np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)

    def index(self, name: str) -> int:
        """Index of the joint called ``name``."""
        try:
            return self.names.index(name)
        except ValueError:
            raise KinpolyError(f"BVH skeleton has no joint named {name!r}") from None

    def children(self, j: int) -> list[int]:
        return [int(c) for c in np.nonzero(self.parents == j)[0]]

    def depth_first_order(self) -> list[int]:
        """Joint indices in the order BVH writes them (pre-order, children by index)."""
        kids: list[list[int]] = [[] for _ in self.names]
        for j in range(1, self.num_joints):
            kids[int(self.parents[j])].append(j)
        order: list[int] = []
        stack = [0]
        while stack:
            j = stack.pop()
            order.append(j)
            stack.extend(reversed(kids[j]))
        return order

    def column_name(self, col: int) -> str:
        """'joint Channel' for a MOTION column index (for messages)."""
        for j, chans in enumerate(self.channels):
            if col < len(chans):
                return f"{self.names[j]} {chans[col]}"
            col -= len(chans)
        raise IndexError(col)


@dataclass
class BvhMotion:
    """A skeleton plus raw channel values.

    values: (T, skeleton.num_channels) float, exactly as in the MOTION lines (degrees for
    rotation channels).
    """

    skeleton: BvhSkeleton
    frame_time: float
    values: np.ndarray

    def __post_init__(self) -> None:
        if not isinstance(self.skeleton, BvhSkeleton):
            raise KinpolyError("BvhMotion.skeleton must be a BvhSkeleton")
        try:
            ft = float(self.frame_time)
        except (TypeError, ValueError):
            raise KinpolyError(f"BVH frame time must be a number, got {self.frame_time!r}") from None
        if not np.isfinite(ft) or ft <= 0:
            raise KinpolyError(f"BVH frame time must be positive and finite, got {self.frame_time!r}")
        self.frame_time = ft
        vals = np.asarray(self.values, dtype=np.float64)
        c = self.skeleton.num_channels
        if vals.ndim != 2 or vals.shape[1] != c:
            raise KinpolyError(f"BVH values must have shape (frames, {c}), got {vals.shape}")
        self.values = vals

    @property
    def fps(self) -> float:
        return 1.0 / self.frame_time

    @property
    def num_frames(self) -> int:
        return int(self.values.shape[0])

    # -- channel decoding --------------------------------------------------------------

    def local_rotations(self) -> np.ndarray:
        """(T, J, 3, 3) local rotation of each joint relative to its parent."""
        sk = self.skeleton
        t, num = self.num_frames, sk.num_joints
        out = np.empty((t, num, 3, 3), dtype=np.float64)
        out[:] = np.eye(3)
        starts = sk.channel_starts()
        # Group joints by (completed) rotation order so each order is one batched call.
        groups: dict[str, tuple[list[int], list[list[int]]]] = {}
        for j, chans in enumerate(sk.channels):
            rot = [(c[0], int(starts[j]) + k) for k, c in enumerate(chans) if c.endswith("rotation")]
            if not rot:
                continue
            order = "".join(a for a, _ in rot)
            cols = [col for _, col in rot]
            # One or two rotation channels: append the missing axes with angle 0.
            order_full = order + "".join(a for a in "XYZ" if a not in order)
            js, colss = groups.setdefault(order_full, ([], []))
            js.append(j)
            colss.append(cols + [-1] * (3 - len(cols)))
        vals_deg = np.concatenate([self.values, np.zeros((t, 1))], axis=1)  # column -1 == 0
        for order, (js, colss) in groups.items():
            angles = np.deg2rad(vals_deg[:, np.asarray(colss)])  # (T, k, 3)
            out[:, js] = euler_to_matrix(angles, order)
        return out

    def local_translations(self) -> np.ndarray:
        """(T, J, 3) translation of each joint in its parent's frame.

        The OFFSET, with components replaced by the joint's position channels where present.
        """
        sk = self.skeleton
        out = np.repeat(sk.offsets[None], self.num_frames, axis=0)
        starts = sk.channel_starts()
        js, axes, cols = [], [], []
        for j, chans in enumerate(sk.channels):
            for k, c in enumerate(chans):
                if c.endswith("position"):
                    js.append(j)
                    axes.append(_AXIS[c[0]])
                    cols.append(int(starts[j]) + k)
        if js:
            out[:, js, axes] = self.values[:, cols]
        return out

    def world_transforms(self) -> tuple[np.ndarray, np.ndarray]:
        """Forward kinematics: (world_pos (T, J, 3), world_rot (T, J, 3, 3))."""
        sk = self.skeleton
        loc_rot = self.local_rotations()
        loc_pos = self.local_translations()
        world_rot = np.empty_like(loc_rot)
        world_pos = np.empty_like(loc_pos)
        world_rot[:, 0] = loc_rot[:, 0]
        world_pos[:, 0] = loc_pos[:, 0]
        for j in range(1, sk.num_joints):
            p = int(sk.parents[j])
            world_rot[:, j] = world_rot[:, p] @ loc_rot[:, j]
            world_pos[:, j] = world_pos[:, p] + (world_rot[:, p] @ loc_pos[:, j, :, None])[..., 0]
        return world_pos, world_rot

    def world_positions(self) -> np.ndarray:
        """(T, J, 3) world joint positions."""
        return self.world_transforms()[0]

    def end_site_positions(self) -> dict[int, np.ndarray]:
        """joint index -> (T, 3) world position of that joint's End Site."""
        pos, rot = self.world_transforms()
        return {j: pos[:, j] + rot[:, j] @ off for j, off in self.skeleton.end_sites.items()}

    # -- construction from rotations ----------------------------------------------------

    @classmethod
    def from_local(
        cls,
        skeleton: BvhSkeleton,
        local_rot: np.ndarray,
        root_pos: np.ndarray | None,
        frame_time: float,
    ) -> "BvhMotion":
        """Channel values reproducing the given local rotations and root position.

        local_rot: (T, J, 3, 3) rotation of each joint relative to its parent.
        root_pos:  (T, 3) root translation, or None to use the root's OFFSET.  Components
                   without a root position channel must equal the root OFFSET.
        Position channels on non-root joints are filled with the joint's OFFSET.
        A joint with fewer than three rotation channels must be given rotations it can
        express (about its channel axes only).
        """
        sk = skeleton
        local_rot = np.asarray(local_rot, dtype=np.float64)
        num = sk.num_joints
        if local_rot.ndim != 4 or local_rot.shape[1:] != (num, 3, 3):
            raise KinpolyError(f"local rotations must have shape (frames, {num}, 3, 3), got {local_rot.shape}")
        t = local_rot.shape[0]
        if root_pos is None:
            root = np.repeat(sk.offsets[0][None], t, axis=0)
        else:
            root = np.asarray(root_pos, dtype=np.float64)
            if root.shape != (t, 3):
                raise KinpolyError(f"root positions must have shape ({t}, 3), got {root.shape}")
        if not np.all(np.isfinite(local_rot)) or not np.all(np.isfinite(root)):
            raise KinpolyError("local rotations / root positions contain NaN or infinite values")
        values = np.zeros((t, sk.num_channels), dtype=np.float64)
        starts = sk.channel_starts()
        for j, chans in enumerate(sk.channels):
            s = int(starts[j])
            pos_src = root if j == 0 else np.repeat(sk.offsets[j][None], t, axis=0)
            have = set()
            for k, c in enumerate(chans):
                if c.endswith("position"):
                    values[:, s + k] = pos_src[:, _AXIS[c[0]]]
                    have.add(_AXIS[c[0]])
            if j == 0:
                missing = [a for a in range(3) if a not in have]
                if missing and not np.allclose(root[:, missing], sk.offsets[0, missing], atol=1e-9):
                    raise KinpolyError(
                        f"root joint {sk.names[0]!r} has no position channel for axes "
                        f"{[('XYZ')[a] for a in missing]}, but root positions there differ from its OFFSET"
                    )
            rot = [(c[0], s + k) for k, c in enumerate(chans) if c.endswith("rotation")]
            if not rot:
                if not np.allclose(local_rot[:, j], np.eye(3), atol=1e-6):
                    raise KinpolyError(f"joint {sk.names[j]!r} has no rotation channels but is given rotations")
                continue
            order = "".join(a for a, _ in rot)
            order_full = order + "".join(a for a in "XYZ" if a not in order)
            ang = np.rad2deg(matrix_to_euler(local_rot[:, j], order_full))  # (T, 3)
            if len(rot) < 3:
                if not np.allclose(euler_to_matrix(np.deg2rad(_with_zeros(ang, len(rot))), order_full),
                                   local_rot[:, j], atol=1e-6):
                    raise KinpolyError(
                        f"joint {sk.names[j]!r} has only rotation channels {order}, "
                        "which cannot express the given rotations"
                    )
            for k, (_, col) in enumerate(rot):
                values[:, col] = ang[:, k]
        return cls(skeleton=sk, frame_time=frame_time, values=values)


def _with_zeros(ang: np.ndarray, keep: int) -> np.ndarray:
    out = np.zeros_like(ang)
    out[:, :keep] = ang[:, :keep]
    return out


# --------------------------------------------------------------------------------------
# Reading
# --------------------------------------------------------------------------------------


def read_bvh(path: str | Path) -> BvhMotion:
    """Read a BVH file."""
    p = Path(path)
    if not p.exists():
        raise KinpolyError("BVH file not found", p)
    if p.is_dir():
        raise KinpolyError("expected a BVH file, got a directory", p)
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise KinpolyError(f"cannot read BVH file: {exc.strerror or exc}", p) from None
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        text = raw.decode("latin-1")
    return parse_bvh(text, path=p)


def parse_bvh(text: str, path: str | Path | None = None) -> BvhMotion:
    """Parse the text of a BVH file; ``path`` only names the file in error messages."""
    return _Parser(text, path).parse()


class _Parser:
    def __init__(self, text: str, path: str | Path | None):
        self.path = path
        if text.startswith("\ufeff"):
            text = text[1:]
        self.text = text

    def fail(self, message: str, line: int | None = None) -> KinpolyError:
        if line is not None:
            message = f"line {line}: {message}"
        return KinpolyError(message, self.path)

    # -- top level ---------------------------------------------------------------------

    def parse(self) -> BvhMotion:
        if not self.text.strip():
            raise self.fail("BVH file is empty")
        lines = self.text.splitlines()
        first = next(i for i, l in enumerate(lines) if l.strip())
        first_tok = lines[first].split()[0]
        if first_tok.upper() != "HIERARCHY":
            raise self.fail(f"missing HIERARCHY: the file must start with 'HIERARCHY', found {first_tok[:40]!r}", first + 1)
        if len(lines[first].split()) > 1:
            raise self.fail("unexpected text after HIERARCHY", first + 1)
        motion_at = None
        for i in range(first + 1, len(lines)):
            toks = lines[i].split(None, 1)
            if toks and toks[0].upper() == "MOTION":
                motion_at = i
                break
        hierarchy_end = motion_at if motion_at is not None else len(lines)
        skeleton = self.parse_hierarchy(lines, first + 1, hierarchy_end, motion_at)
        if motion_at is None:
            raise self.fail("missing MOTION section")
        if lines[motion_at].split()[1:]:
            raise self.fail("unexpected text after MOTION", motion_at + 1)
        return self.parse_motion(lines, motion_at + 1, skeleton)

    # -- HIERARCHY ---------------------------------------------------------------------

    def parse_hierarchy(self, lines: list[str], start: int, end: int, motion_at: int | None) -> BvhSkeleton:
        toks: list[tuple[str, int]] = []
        for i in range(start, end):
            line = lines[i]
            if "{" in line or "}" in line:
                line = line.replace("{", " { ").replace("}", " } ")
            toks.extend((t, i + 1) for t in line.split())

        names: list[str] = []
        parents: list[int] = []
        offsets: list[np.ndarray | None] = []
        channels: list[list[str] | None] = []
        end_sites: dict[int, np.ndarray] = {}
        # Open blocks: [kind ('joint' or 'end'), joint index, opening line, offset seen]
        stack: list[list] = []
        pending: tuple[str, int, int] | None = None  # (kind, joint index, header line)
        n = len(toks)
        i = 0

        def rest_of_line(k: int) -> tuple[list[str], int]:
            """Tokens after toks[k] on the same line (stopping at a brace), next index."""
            ln = toks[k][1]
            out = []
            k += 1
            while k < n and toks[k][1] == ln and toks[k][0] not in "{}":
                out.append(toks[k][0])
                k += 1
            return out, k

        def label(kind: str, j: int) -> str:
            return f"End Site of joint {names[j]!r}" if kind == "end" else f"joint {names[j]!r}"

        while i < n:
            tok, ln = toks[i]
            up = tok.upper()
            if pending is not None:
                kind, j, hline = pending
                if tok != "{":
                    raise self.fail(f"expected '{{' after the header of {label(kind, j)} (line {hline}), found {tok!r}", ln)
                stack.append([kind, j, ln, False])
                pending = None
                i += 1
                continue
            if not stack:
                if up == "ROOT":
                    if names:
                        raise self.fail("more than one ROOT; only one skeleton per file is supported", ln)
                    words, i = rest_of_line(i)
                    if not words:
                        raise self.fail("ROOT without a name", ln)
                    names.append(" ".join(words))
                    parents.append(-1)
                    offsets.append(None)
                    channels.append(None)
                    pending = ("joint", 0, ln)
                    continue
                if tok == "}":
                    raise self.fail("unbalanced braces: '}' without a matching '{'", ln)
                if up in ("JOINT", "END", "OFFSET", "CHANNELS"):
                    raise self.fail(f"{tok} outside of a ROOT block", ln)
                raise self.fail(f"unexpected {tok!r} in HIERARCHY (expected ROOT)", ln)

            top = stack[-1]
            kind, j = top[0], top[1]
            if tok == "}":
                if not top[3]:
                    raise self.fail(f"{label(kind, j)} (opened at line {top[2]}) has no OFFSET", ln)
                if kind == "joint" and channels[j] is None:
                    channels[j] = []
                stack.pop()
                i += 1
                continue
            if tok == "{":
                raise self.fail(f"unexpected '{{' inside {label(kind, j)}", ln)
            if up == "OFFSET":
                if top[3]:
                    raise self.fail(f"second OFFSET in {label(kind, j)}", ln)
                words, i = rest_of_line(i)
                off = self.parse_offset(words, ln, label(kind, j))
                top[3] = True
                if kind == "end":
                    end_sites[j] = off
                else:
                    offsets[j] = off
                continue
            if kind == "end":
                raise self.fail(f"unexpected {tok!r} in {label(kind, j)} (an End Site holds only an OFFSET)", ln)
            if up == "CHANNELS":
                if channels[j] is not None:
                    raise self.fail(f"second CHANNELS line in {label(kind, j)}", ln)
                words, i = rest_of_line(i)
                channels[j] = self.parse_channels(words, ln, label(kind, j))
                continue
            if up == "JOINT":
                words, i = rest_of_line(i)
                if not words:
                    raise self.fail("JOINT without a name", ln)
                name = " ".join(words)
                if name in names:
                    raise self.fail(f"duplicate joint name {name!r}", ln)
                names.append(name)
                parents.append(j)
                offsets.append(None)
                channels.append(None)
                pending = ("joint", len(names) - 1, ln)
                continue
            if up == "END":
                if j in end_sites:
                    raise self.fail(f"second End Site in {label(kind, j)}", ln)
                _, i = rest_of_line(i)  # usually "Site"
                pending = ("end", j, ln)
                continue
            raise self.fail(f"unexpected {tok!r} inside {label(kind, j)}", ln)

        where = f"line {motion_at + 1} (MOTION)" if motion_at is not None else "the end of the file"
        if pending is not None:
            kind, j, hline = pending
            raise self.fail(f"{label(kind, j)} at line {hline} has no '{{' block before {where}")
        if stack:
            kind, j, oline = stack[-1][0], stack[-1][1], stack[-1][2]
            raise self.fail(
                f"unbalanced braces: {label(kind, j)} opened at line {oline} is not closed before {where}"
            )
        if not names:
            raise self.fail("the HIERARCHY has no joints (no ROOT)")
        return BvhSkeleton(
            names=names,
            parents=np.asarray(parents, dtype=np.int64),
            offsets=np.stack(offsets),
            channels=channels,
            end_sites=end_sites,
        )

    def parse_offset(self, words: list[str], ln: int, what: str) -> np.ndarray:
        if len(words) != 3:
            raise self.fail(f"OFFSET of {what} needs 3 numbers, got {len(words)}", ln)
        try:
            off = np.array([float(w) for w in words])
        except ValueError:
            bad = next(w for w in words if not _is_float(w))
            raise self.fail(f"OFFSET of {what} has a non-numeric value {bad!r}", ln) from None
        if not np.all(np.isfinite(off)):
            raise self.fail(f"OFFSET of {what} has a NaN or infinite value", ln)
        return off

    def parse_channels(self, words: list[str], ln: int, what: str) -> list[str]:
        if not words:
            raise self.fail(f"CHANNELS of {what} has no channel count", ln)
        try:
            count = int(words[0])
        except ValueError:
            raise self.fail(f"CHANNELS of {what}: count {words[0]!r} is not an integer", ln) from None
        names = words[1:]
        if count < 0 or count != len(names):
            raise self.fail(f"CHANNELS of {what} says {words[0]} channels but lists {len(names)}", ln)
        out = []
        for w in names:
            c = _canonical_channel(w)
            if c is None:
                raise self.fail(
                    f"unknown channel {w!r} in CHANNELS of {what} (known: {' '.join(CHANNEL_NAMES)})", ln
                )
            if c in out:
                raise self.fail(f"CHANNELS of {what} lists {c} twice", ln)
            out.append(c)
        return out

    # -- MOTION ------------------------------------------------------------------------

    def parse_motion(self, lines: list[str], start: int, skeleton: BvhSkeleton) -> BvhMotion:
        i = self.next_nonblank(lines, start)
        if i is None:
            raise self.fail("MOTION section has no 'Frames:' line")
        m = _FRAMES_RE.match(lines[i])
        if not m:
            raise self.fail(f"expected 'Frames: N' after MOTION, found {lines[i].strip()!r}", i + 1)
        if m.group(2):
            raise self.fail(f"unexpected text after the frame count: {m.group(2)!r}", i + 1)
        try:
            frames = int(m.group(1))
        except ValueError:
            raise self.fail(f"frame count {m.group(1)!r} is not an integer", i + 1) from None
        if frames < 0:
            raise self.fail(f"frame count {frames} is negative", i + 1)

        i2 = self.next_nonblank(lines, i + 1)
        if i2 is None:
            raise self.fail("MOTION section has no 'Frame Time:' line")
        m = _FRAME_TIME_RE.match(lines[i2])
        if not m:
            raise self.fail(f"expected 'Frame Time: dt' after 'Frames:', found {lines[i2].strip()[:60]!r}", i2 + 1)
        if m.group(2):
            raise self.fail(f"unexpected text after the frame time: {m.group(2)[:60]!r}", i2 + 1)
        try:
            frame_time = float(m.group(1))
        except ValueError:
            raise self.fail(f"frame time {m.group(1)!r} is not a number", i2 + 1) from None
        if not np.isfinite(frame_time) or frame_time <= 0:
            raise self.fail(f"frame time must be positive, got {m.group(1)}", i2 + 1)

        first_data = i2 + 1
        data = [l for l in lines[first_data:] if l and not l.isspace()]
        ncols = skeleton.num_channels
        if ncols == 0:
            # No channels: every frame is an empty line, which is indistinguishable from a blank one.
            if data:
                raise self.fail(f"the skeleton has no channels, but MOTION has {len(data)} non-empty data lines")
            return BvhMotion(skeleton=skeleton, frame_time=frame_time, values=np.zeros((frames, 0)))
        if len(data) != frames:
            more = "more" if len(data) > frames else "fewer"
            hint = "" if len(data) > frames else " (truncated file?)"
            raise self.fail(f"'Frames: {frames}' but the MOTION section has {len(data)} data lines, {more} than declared{hint}")
        if frames == 0:
            values = np.zeros((0, ncols))
        else:
            try:
                values = np.loadtxt(data, dtype=np.float64, ndmin=2, comments=None)
            except ValueError:
                values = None
            if values is None or values.shape != (frames, ncols):
                self.diagnose_data(lines, first_data, ncols)
                raise self.fail("could not read the MOTION values")  # pragma: no cover
            bad = ~np.isfinite(values)
            if bad.any():
                row, col = (int(v) for v in np.argwhere(bad)[0])
                lineno = self.data_line_numbers(lines, first_data)[row]
                raise self.fail(
                    f"frame {row} has a NaN or infinite value ({values[row, col]}) for channel "
                    f"{skeleton.column_name(col)}", lineno
                )
        return BvhMotion(skeleton=skeleton, frame_time=frame_time, values=values)

    @staticmethod
    def next_nonblank(lines: list[str], i: int) -> int | None:
        while i < len(lines):
            if lines[i].strip():
                return i
            i += 1
        return None

    @staticmethod
    def data_line_numbers(lines: list[str], first: int) -> list[int]:
        return [k + 1 for k in range(first, len(lines)) if lines[k].strip()]

    def diagnose_data(self, lines: list[str], first: int, ncols: int) -> None:
        """Find the first bad data line and raise a precise error about it (slow path)."""
        for frame, lineno in enumerate(self.data_line_numbers(lines, first)):
            words = lines[lineno - 1].split()
            if len(words) != ncols:
                raise self.fail(f"frame {frame} has {len(words)} values, expected {ncols} (one per channel)", lineno)
            for k, w in enumerate(words):
                if not _is_float(w):
                    raise self.fail(f"frame {frame} has a non-numeric value {w[:40]!r} (value {k + 1})", lineno)


def _is_float(word: str) -> bool:
    try:
        float(word)
    except ValueError:
        return False
    return True


# --------------------------------------------------------------------------------------
# Writing
# --------------------------------------------------------------------------------------

_NAME_RE = re.compile(r"^[^\s{}]+( [^\s{}]+)*$")


def format_bvh(motion: BvhMotion, precision: int = 6, path: str | Path | None = None) -> str:
    """The BVH text of ``motion``; numbers use ``precision`` decimals (frame time is exact).

    Joints are written depth-first (children in index order); if the skeleton's joints
    are in another (still parent-first) order, reading the text back gives the joints in
    depth-first order, with the MOTION columns permuted to match.
    """
    if not isinstance(motion, BvhMotion):
        raise KinpolyError("write_bvh needs a BvhMotion", path)
    if not isinstance(precision, (int, np.integer)) or not 0 <= precision <= 17:
        raise KinpolyError(f"precision must be an integer from 0 to 17, got {precision!r}", path)
    sk = motion.skeleton
    for name in sk.names:
        if not _NAME_RE.match(name):
            raise KinpolyError(f"joint name {name!r} cannot be written to BVH (empty, braces or odd whitespace)", path)
    if not np.all(np.isfinite(motion.values)):
        raise KinpolyError("cannot write NaN or infinite channel values", path)

    num = f"%.{int(precision)}f"
    order = sk.depth_first_order()
    kids: list[list[int]] = [[] for _ in sk.names]
    for j in range(1, sk.num_joints):
        kids[int(sk.parents[j])].append(j)

    out: list[str] = ["HIERARCHY"]

    def vec(v: np.ndarray) -> str:
        return " ".join(num % float(x) for x in v)

    def emit(j: int, depth: int) -> None:
        ind = "  " * depth
        out.append(f"{ind}{'ROOT' if j == 0 else 'JOINT'} {sk.names[j]}")
        out.append(f"{ind}{{")
        out.append(f"{ind}  OFFSET {vec(sk.offsets[j])}")
        out.append(f"{ind}  CHANNELS {len(sk.channels[j])}" + "".join(" " + c for c in sk.channels[j]))
        for c in kids[j]:
            emit(c, depth + 1)
        if j in sk.end_sites:
            out.append(f"{ind}  End Site")
            out.append(f"{ind}  {{")
            out.append(f"{ind}    OFFSET {vec(sk.end_sites[j])}")
            out.append(f"{ind}  }}")
        out.append(f"{ind}}}")

    # Depth-first emission; recursion depth = tree depth, guarded by an explicit check.
    if max(_depths(sk.parents)) > 500:
        raise KinpolyError("skeleton is too deep to write (more than 500 levels)", path)
    emit(0, 0)

    starts = sk.channel_starts()
    cols = np.concatenate(
        [np.arange(starts[j], starts[j] + len(sk.channels[j]), dtype=np.int64) for j in order]
    ) if sk.num_channels else np.zeros(0, dtype=np.int64)
    values = motion.values[:, cols]
    out.append("MOTION")
    out.append(f"Frames: {motion.num_frames}")
    out.append(f"Frame Time: {motion.frame_time!r}")
    if values.shape[1]:
        row_fmt = " ".join([num] * values.shape[1])
        out.extend(row_fmt % tuple(row) for row in values.tolist())
    return "\n".join(out) + "\n"


def _depths(parents: np.ndarray) -> list[int]:
    depth = [0] * len(parents)
    for j in range(1, len(parents)):
        depth[j] = depth[int(parents[j])] + 1
    return depth


def write_bvh(path: str | Path, motion: BvhMotion, precision: int = 6) -> None:
    """Write ``motion`` to ``path`` atomically (temp file in the same folder, then rename)."""
    p = Path(path)
    text = format_bvh(motion, precision=precision, path=p)
    folder = p.parent
    if not folder.is_dir():
        raise KinpolyError(f"cannot write BVH: folder {str(folder)!r} does not exist", p)
    if p.is_dir():
        raise KinpolyError("cannot write BVH: the path is a directory", p)
    tmp_name = None
    try:
        fd, tmp_name = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=folder)
        with os.fdopen(fd, "w", encoding="utf-8", newline="\n") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp_name, _new_file_mode(p))
        os.replace(tmp_name, p)
        tmp_name = None
    except OSError as exc:
        raise KinpolyError(f"cannot write BVH file: {exc.strerror or exc}", p) from None
    finally:
        if tmp_name is not None:
            try:
                os.unlink(tmp_name)
            except OSError:
                pass


def _new_file_mode(p: Path) -> int:
    try:
        return p.stat().st_mode & 0o7777
    except OSError:
        pass
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask
