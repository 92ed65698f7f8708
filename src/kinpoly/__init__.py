"""kinpoly: physically plausible egocentric full-body motion estimation with a simulated SMPL humanoid."""

import os

# Offscreen rendering on the CPU; must be chosen before mujoco is first imported, which any kinpoly
# module may do. Users can still pick another backend (osmesa, glfw) by setting MUJOCO_GL themselves.
os.environ.setdefault("MUJOCO_GL", "egl")

from kinpoly.errors import KinpolyError  # noqa: E402

__version__ = "0.1.0"
__all__ = ["KinpolyError", "__version__"]
