"""Shared fixtures and helpers for the kinpoly tests.

The real motion data lives outside the repository, in ``../shared/data`` (see its README); tests that
need it take the ``data_dir`` fixture and are skipped when the folder is absent.
"""

from __future__ import annotations

import os

# Offscreen rendering on machines without a display; must be set before mujoco is first imported.
os.environ.setdefault("MUJOCO_GL", "egl")

from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from kinpoly.humanoid.skeleton import NQ, NUM_JOINTS  # noqa: E402

DATA_DIR = Path(__file__).resolve().parents[2] / "shared" / "data"


@pytest.fixture(scope="session")
def data_dir() -> Path:
    """``../shared/data`` from the project root; skips the test when it is not there."""
    if not DATA_DIR.is_dir():
        pytest.skip("../shared/data not found: the shared motion data is needed for this test")
    return DATA_DIR


def random_qpos(rng: np.random.Generator, n: int, hinge_max: float = 1.0) -> np.ndarray:
    """``n`` random valid poses (n, 76): root position near standing height, a normalized random root
    quaternion (w >= 0), hinge angles uniform in ``[-hinge_max, hinge_max]`` rad."""
    q = np.zeros((n, NQ))
    q[:, :2] = rng.uniform(-2.0, 2.0, size=(n, 2))
    q[:, 2] = rng.uniform(0.7, 1.1, size=n)
    quat = rng.normal(size=(n, 4))
    quat /= np.linalg.norm(quat, axis=1, keepdims=True)
    quat[quat[:, 0] < 0] *= -1
    q[:, 3:7] = quat
    q[:, 7:] = rng.uniform(-hinge_max, hinge_max, size=(n, 3 * NUM_JOINTS))
    return q


def quat_close_up_to_sign(a: np.ndarray, b: np.ndarray, atol: float) -> bool:
    """True when unit quaternions ``a`` and ``b`` (..., 4) are the same rotation to ``atol``."""
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    err = np.minimum(np.abs(a - b).max(axis=-1), np.abs(a + b).max(axis=-1))
    return bool(np.all(err < atol))


def bandai_files(data_dir: Path) -> list[Path]:
    return sorted((data_dir / "bandai").glob("dataset-*/*.bvh"))


@pytest.fixture
def applied_residuals(monkeypatch) -> list:
    """The residual (6,) of every ``HumanoidSim.step`` call from now on, in order (None where none was
    given): a spy on what a loop actually applies to the simulator."""
    from kinpoly.sim.simulator import HumanoidSim

    applied: list = []
    step = HumanoidSim.step

    def spy(self, target, residual=None):
        applied.append(None if residual is None else np.array(residual))
        return step(self, target, residual)

    monkeypatch.setattr(HumanoidSim, "step", spy)
    return applied
