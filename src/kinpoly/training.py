"""What the trainers share: the loop's bookkeeping (TensorBoard, progress bar, periodic checkpoints, time
limit, stopping cleanly on SIGTERM) and fp16 weights for shipping."""

from __future__ import annotations

import math
import signal
import threading
import time
from pathlib import Path

import torch

from kinpoly.errors import KinpolyError


def open_run(run_dir: Path, resume: bool, load) -> dict | None:
    """The checkpoint of the run in ``run_dir`` to resume (``load(run_dir / "checkpoint.pt")``), or None
    for a new run; a new run in a folder that already holds one is refused."""
    ckpt = Path(run_dir) / "checkpoint.pt"
    if resume:
        return load(ckpt)
    if ckpt.exists():
        raise KinpolyError("already holds a run; resume it or choose another folder", run_dir)
    return None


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


@torch.no_grad()
def update_weight_average(average: torch.nn.Module, model: torch.nn.Module, decay: float) -> None:
    """One step of an exponential moving average of ``model``'s weights kept in ``average`` (a copy of
    it): parameters move ``1 - decay`` of the way to the model's, buffers (normalizers, fixed stds) are
    copied."""
    for a, p in zip(average.parameters(), model.parameters()):
        a.lerp_(p, 1.0 - decay)
    for a, b in zip(average.buffers(), model.buffers()):
        a.copy_(b)


def float_state(state: dict) -> dict:
    """fp16 tensors of a state dict back to fp32 (shipped weights are stored in fp16)."""
    return {k: v.float() if v.dtype == torch.float16 else v for k, v in state.items()}


class TrainingLoop:
    """The bookkeeping around every trainer's update loop, as a context manager.

    ``running()`` is true until ``stop`` updates in all, ``max_minutes`` of wall time or a SIGTERM;
    ``record(step, row, **postfix)`` writes the row's finite numbers to TensorBoard as ``<prefix>/<key>``,
    advances the progress bar and saves a checkpoint (``save()``) every ``checkpoint_minutes``; leaving
    the block (normally or by an exception) restores the signal handler, closes the log and saves once
    more. ``history`` keeps every recorded row.
    """

    def __init__(self, run_dir, prefix: str, save, done: int, stop: int, checkpoint_minutes: float,
                 max_minutes: float | None = None, progress: bool = True, desc: str = "train", unit: str = "it"):
        self.run_dir, self.prefix, self.save = run_dir, prefix, save
        self.done, self.stop = done, stop
        self.checkpoint_s = 60.0 * checkpoint_minutes
        self.max_s = None if max_minutes is None else 60.0 * max_minutes
        self.progress, self.desc, self.unit = progress, desc, unit
        self.history: list[dict] = []

    def __enter__(self) -> "TrainingLoop":
        from torch.utils.tensorboard import SummaryWriter
        from tqdm import tqdm

        self.writer = SummaryWriter(str(self.run_dir / "tb"))
        self.bar = tqdm(total=max(0, self.stop - self.done), desc=self.desc, unit=self.unit,
                        disable=not self.progress)
        self.start = self.last_save = time.perf_counter()
        self.stop_requested = StopOnTerm()
        self.timed_out = False
        return self

    def running(self) -> bool:
        return self.done < self.stop and not self.stop_requested and not self.timed_out

    def record(self, step: int, row: dict, **postfix) -> None:
        self.done = step
        self.history.append(row)
        for key, value in row.items():
            if key != "step" and isinstance(value, (int, float)) and math.isfinite(value):
                self.writer.add_scalar(f"{self.prefix}/{key}", value, step)
        self.bar.update(1)
        self.bar.set_postfix(**postfix)
        now = time.perf_counter()
        if now - self.last_save > self.checkpoint_s:
            self.save()
            self.last_save = now
        self.timed_out = self.max_s is not None and now - self.start > self.max_s

    def __exit__(self, *exc) -> None:
        self.stop_requested.restore()
        self.bar.close()
        self.writer.close()
        self.save()
