"""The one exception type users can cause (bad file, wrong shape, missing key, unknown skeleton)."""

from __future__ import annotations

from pathlib import Path


class KinpolyError(Exception):
    """A problem with user input. The message names the file (when there is one) and the problem.

    The CLI prints it without a traceback and exits with code 2.
    """

    def __init__(self, message: str, path: str | Path | None = None):
        self.path = None if path is None else Path(path)
        super().__init__(f"{self.path}: {message}" if self.path is not None else message)
