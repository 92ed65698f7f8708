"""What the trainers share: stopping cleanly on SIGTERM, and fp16 weights for shipping."""

from __future__ import annotations

import signal
import threading

import torch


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


def half_parameters(state: dict, params: set[str]) -> dict:
    """A state dict with its parameters (not its buffers: normalizer counts overflow fp16) in fp16."""
    return {k: v.half() if k in params else v for k, v in state.items()}


def float_state(state: dict) -> dict:
    """fp16 tensors of a state dict back to fp32 (shipped weights are stored in fp16)."""
    return {k: v.float() if v.dtype == torch.float16 else v for k, v in state.items()}
