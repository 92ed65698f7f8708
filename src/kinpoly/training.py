"""What every resumable trainer shares: stopping cleanly on SIGTERM."""

from __future__ import annotations

import signal
import threading


class StopOnTerm:
    """While training: SIGTERM (a scheduler's or ``kill``'s stop) ends the run after the current update,
    which then saves its checkpoint like a normal end. Only the main thread can install handlers."""

    def __init__(self):
        self.requested = False
        self._previous = None
        if threading.current_thread() is threading.main_thread():
            self._previous = signal.signal(signal.SIGTERM, self._handle)

    def _handle(self, signum, frame) -> None:
        self.requested = True

    def __bool__(self) -> bool:
        return self.requested

    def restore(self) -> None:
        if self._previous is not None:
            signal.signal(signal.SIGTERM, self._previous)
