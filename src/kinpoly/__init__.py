"""kinpoly: physically plausible egocentric full-body motion estimation with a simulated SMPL humanoid."""

from kinpoly.errors import KinpolyError

__version__ = "0.1.0"
__all__ = ["KinpolyError", "__version__"]
