"""A motion library: index a folder of mixed-format clips, cache the converted clips, split train/test.

Each supported file under the folder (``.bvh``, ``.npz``, ``.pkl``; see ``motion.io``) is converted once
to our clip npz and cached under ``cache_dir`` keyed by (absolute path, size, mtime, frame rate, cache
version), so later runs load in milliseconds. Entries carry attributes that splits can use: ``name``,
``format``, ``folder`` (relative to the root), and, when the file name follows the Bandai convention
``dataset-N_<content>_<style>_<take>``, ``dataset``/``content``/``style``/``take``; sit clips carry
``action`` and ``object_class``.

Splits are deterministic: either the groups whose attribute value is listed go to the test split, or
each group (e.g. each style) goes to test when a hash of its value falls below ``test_fraction``.
Whole groups move together, so no style/content leaks between the splits.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
from dataclasses import asdict, dataclass, field
from pathlib import Path

from tqdm import tqdm

from kinpoly.errors import KinpolyError
from kinpoly.motion.clip import DEFAULT_FPS, MotionClip
from kinpoly.motion.fileio import atomic_path
from kinpoly.motion.io import MOTION_SUFFIXES, load_motion, read_clip_npz, write_clip_npz

CACHE_VERSION = 5  # bump whenever a reader or the retargeting changes its output
_BANDAI = re.compile(r"^dataset-(?P<dataset>\d+)_(?P<content>[^_]+)_(?P<style>[^_]+)_(?P<take>\d+)$")


def default_cache_dir() -> Path:
    return Path(os.environ.get("KINPOLY_CACHE", Path.home() / ".cache" / "kinpoly")) / "motion"


@dataclass
class LibraryEntry:
    path: str
    name: str
    format: str
    frames: int
    fps: float
    duration_s: float
    attributes: dict = field(default_factory=dict)

    def get(self, key: str) -> str:
        if key in ("name", "format", "path"):
            return str(getattr(self, key))
        return str(self.attributes.get(key, ""))


@dataclass
class LibraryError:
    path: str
    error: str


class MotionLibrary:
    """Clips of one folder (recursive), converted to ``fps`` and cached."""

    def __init__(self, root: str | Path, cache_dir: str | Path | None = None, fps: float = DEFAULT_FPS):
        self.root = Path(root)
        if not self.root.is_dir():
            raise KinpolyError("not a folder", self.root)
        self.cache_dir = Path(cache_dir) if cache_dir is not None else default_cache_dir()
        self.fps = fps
        self.entries: list[LibraryEntry] = []
        self.errors: list[LibraryError] = []

    def files(self) -> list[Path]:
        return sorted(p for p in self.root.rglob("*") if p.suffix.lower() in MOTION_SUFFIXES
                      and p.is_file() and not any(part.startswith(".") for part in p.relative_to(self.root).parts))

    def _cache_path(self, path: Path) -> Path:
        st = path.stat()
        key = f"{path.resolve()}|{st.st_size}|{st.st_mtime_ns}|{self.fps}|{CACHE_VERSION}"
        return self.cache_dir / f"{path.stem}-{hashlib.sha1(key.encode()).hexdigest()[:16]}.npz"

    def load(self, path: str | Path) -> MotionClip:
        """The converted clip of one file, from the cache when it is there."""
        path = Path(path)
        cached = self._cache_path(path)
        if cached.is_file():
            try:
                return read_clip_npz(cached)
            except KinpolyError:
                cached.unlink(missing_ok=True)  # a corrupt cache entry is rebuilt
        clip = load_motion(path, fps=self.fps)
        write_clip_npz(cached, clip)
        return clip

    def index(self, progress: bool = False) -> "MotionLibrary":
        """Convert (or load from cache) every file; unreadable files are listed in ``errors``."""
        self.entries, self.errors = [], []
        for path in tqdm(self.files(), desc="index", unit="clip", disable=not progress):
            try:
                clip = self.load(path)
            except KinpolyError as exc:
                self.errors.append(LibraryError(str(path), str(exc)))
                continue
            self.entries.append(LibraryEntry(
                path=str(path), name=path.stem, format=clip.source_format, frames=clip.num_frames,
                fps=clip.fps, duration_s=round(clip.duration_s, 4), attributes=self._attributes(path, clip)))
        return self

    def _attributes(self, path: Path, clip: MotionClip) -> dict:
        attrs = {"folder": str(path.parent.relative_to(self.root))}
        m = _BANDAI.match(path.stem)
        if m:
            attrs.update(m.groupdict())
        for key in ("action", "object_class", "skeleton"):
            if key in clip.meta:
                attrs[key] = clip.meta[key]
        return attrs

    def split(self, by: str = "style", test_values: list[str] | None = None,
              test_fraction: float = 0.2) -> tuple[list[LibraryEntry], list[LibraryEntry]]:
        """(train, test) entries; whole groups of attribute ``by`` go to one side (see module doc)."""
        if not self.entries:
            raise KinpolyError("the library is empty: call index() first or check the folder", self.root)
        values = {e.get(by) for e in self.entries}
        if values == {""}:
            raise KinpolyError(f"no clip has the attribute {by!r}; attributes available: "
                               f"{sorted({'name', 'format', *self.entries[0].attributes})}", self.root)
        if test_values is not None:
            unknown = set(test_values) - values
            if unknown:
                raise KinpolyError(f"{by} value(s) {sorted(unknown)} do not occur; present: {sorted(values)}",
                                   self.root)
            is_test = set(test_values).__contains__
        else:
            if not 0.0 <= test_fraction <= 1.0:
                raise KinpolyError(f"test fraction must be within [0, 1], got {test_fraction}")
            is_test = lambda v: _unit_hash(v) < test_fraction  # noqa: E731
        train = [e for e in self.entries if not is_test(e.get(by))]
        test = [e for e in self.entries if is_test(e.get(by))]
        return train, test

    def summary(self) -> dict:
        return {"root": str(self.root), "clips": len(self.entries),
                "frames": sum(e.frames for e in self.entries),
                "duration_s": round(sum(e.duration_s for e in self.entries), 2),
                "formats": sorted({e.format for e in self.entries}), "errors": len(self.errors)}

    def to_json(self) -> dict:
        return {**self.summary(), "entries": [asdict(e) for e in self.entries],
                "failed": [asdict(e) for e in self.errors]}

    def save_index(self, path: str | Path) -> None:
        with atomic_path(path) as tmp:
            tmp.write_text(json.dumps(self.to_json(), indent=1))


def _unit_hash(value: str) -> float:
    """A stable number in [0, 1) for a string (the same on every machine and Python run)."""
    return int(hashlib.sha1(value.encode()).hexdigest()[:12], 16) / float(16 ** 12)
