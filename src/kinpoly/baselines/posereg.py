"""PoseReg (the kinematic baseline of EgoPose, Yuan & Kitani 2019; Kin_poly Table 1): a causal recurrent
network that regresses every frame's full pose directly from the egocentric inputs.

No integration of its own output and no physics: frame ``t``'s pose depends on the inputs up to ``t``
only (the GRU's memory), never on the pose it predicted before. As in the Kin_poly paper's comparison,
the inputs carry the object of interest besides the camera.

Frame features (:data:`FEATURE_DIM` = 31), in the heading frame of the camera at ``t``
--------------------------------------------------------------------------------------
The frame's origin is the camera's floor point ``(x, y, 0)``, its axes the world's turned about +Z by
the camera's heading (``kin.context.scene_frame`` of that camera):

==================  ====  ==============================================================================
term                size  definition
==================  ====  ==============================================================================
camera height          1  camera z above the floor
camera tilt            6  the camera's orientation with its heading removed, 6D
camera velocity        6  ``kin.context.camera_velocity`` from t-1 to t (linear, angular), rotated into
                          the frame; zero at the first frame (causal: nothing before it)
object facts           9  ``kin.context.object_static`` (present flag, class one-hot, padded size)
object pose            9  the detected object's position (3) and orientation 6D (6) in the frame; zeros
                          without an object
==================  ====  ==============================================================================

Every term is invariant to turning the scene about +Z and shifting it horizontally.

Output (``kin.networks.INIT_OUTPUT_DIM`` = 147 per frame), in the same frame: the root's offset from the
camera (3), root orientation and the 23 local joint rotations as ``6D - IDENTITY_6D``, decoded into qpos
by ``kin.networks.decode_init_output`` with the frame's camera (the layout ``pi_init`` uses for its one
frame).
"""

from __future__ import annotations

import time

import numpy as np
import torch
from torch import nn

from kinpoly.errors import KinpolyError
from kinpoly.estimate import EstimateResult, check_inputs, kinematic_result
from kinpoly.geometry import rotations as rot
from kinpoly.humanoid.skeleton import NQ
from kinpoly.kin.context import DT, OBJECT_STATIC_DIM, camera_velocity, object_static, pose_in_frame, scene_frame
from kinpoly.kin.networks import INIT_OUTPUT_DIM, NORM_EPS, _scale_last_layer, decode_init_output
from kinpoly.kin.supervised import LossWeights, SequenceBank, Window, supervised_loss
from kinpoly.rl.networks import MLP, RunningNorm

__all__ = ["FEATURE_DIM", "PoseRegNet", "posereg_features", "posereg_loss", "run_posereg"]

FEATURE_DIM = 1 + 6 + 6 + OBJECT_STATIC_DIM + 9  # 31


def posereg_features(camera: torch.Tensor, object_pose: torch.Tensor, object_static: torch.Tensor,
                     dt: float = DT) -> torch.Tensor:
    """Per-frame features (B, T, :data:`FEATURE_DIM`) of input cameras (B, T, 7), detected object poses
    (B, T, 7) (any unit pose without an object) and object facts (B, 9); see the module docstring."""
    camera, object_pose, object_static = (torch.as_tensor(x) for x in (camera, object_pose, object_static))
    if camera.ndim != 3 or camera.shape[-1] != 7 or camera.shape[1] < 1:
        raise KinpolyError(f"camera must have shape (B, T >= 1, 7), got {tuple(camera.shape)}")
    b, t = camera.shape[:2]
    if object_pose.shape != camera.shape or object_static.shape != (b, OBJECT_STATIC_DIM):
        raise KinpolyError(f"object_pose must be {(b, t, 7)} and object_static {(b, OBJECT_STATIC_DIM)}, got "
                           f"{tuple(object_pose.shape)} and {tuple(object_static.shape)}")
    object_pose, object_static = object_pose.to(camera.dtype), object_static.to(camera.dtype)
    origin, heading = (x.reshape(b, t, -1) for x in scene_frame(camera.reshape(b * t, 7)))
    _, cam_mat = pose_in_frame(origin, heading, camera)
    vel = camera_velocity(camera[:, :-1], camera[:, 1:], dt)
    vel = torch.cat([camera.new_zeros(b, 1, 6), vel], dim=1)
    vel = rot.quat_apply_inverse(heading[:, :, None], vel.reshape(b, t, 2, 3)).reshape(b, t, 6)
    obj_pos, obj_mat = pose_in_frame(origin, heading, object_pose)
    present = object_static[:, None, :1]
    return torch.cat([camera[..., 2:3], rot.matrix_to_6d(cam_mat), vel,
                      object_static[:, None].expand(b, t, OBJECT_STATIC_DIM), present * obj_pos,
                      present * rot.matrix_to_6d(obj_mat)], dim=-1)


class PoseRegNet(nn.Module):
    """PoseReg: features (B, T, 31) -> input normalizer -> GRU -> MLP -> per-frame pose output (B, T, 147).
    Its last layer starts scaled down, so an untrained net puts the rest pose below each camera."""

    def __init__(self, hidden: int = 256, mlp: tuple[int, ...] = (256,), activation: type[nn.Module] = nn.ReLU):
        super().__init__()
        self.norm = RunningNorm(FEATURE_DIM, eps=NORM_EPS)
        self.gru = nn.GRU(FEATURE_DIM, hidden, batch_first=True)
        self.head = MLP(hidden, tuple(mlp), INIT_OUTPUT_DIM, activation)
        _scale_last_layer(self.head)

    def forward(self, features: torch.Tensor, hidden: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """Outputs (B, T, 147) and the GRU state (1, B, H) after the last frame (pass it back to go on)."""
        if features.ndim != 3 or features.shape[-1] != FEATURE_DIM:
            raise KinpolyError(f"PoseReg features must have shape (B, T, {FEATURE_DIM}), got {tuple(features.shape)}")
        out, hidden = self.gru(self.norm(features), hidden)
        return self.head(out), hidden

    def qpos(self, camera: torch.Tensor, object_pose: torch.Tensor, object_static: torch.Tensor,
             dt: float = DT) -> torch.Tensor:
        """Every frame's pose (B, T, 76) from input cameras and object poses (B, T, 7), object facts (B, 9)."""
        dtype = self.gru.weight_hh_l0.dtype
        camera = torch.as_tensor(camera).to(dtype)
        out, _ = self(posereg_features(camera, torch.as_tensor(object_pose).to(dtype),
                                       torch.as_tensor(object_static).to(dtype), dt))
        b, t = camera.shape[:2]
        return decode_init_output(out.reshape(b * t, INIT_OUTPUT_DIM), camera.reshape(b * t, 7)).reshape(b, t, NQ)

    @torch.no_grad()
    def fit_normalizer(self, bank: SequenceBank) -> None:
        """Input statistics from every frame of ``bank`` (its input cameras and detections), then frozen."""
        for i in range(len(bank)):
            w = bank.whole(i)
            self.norm.update(posereg_features(w.camera.double(), w.object_input.double(), w.object_static.double(),
                                              bank.dt))
        self.norm.freeze()


def posereg_loss(net: PoseRegNet, window: Window, weights: LossWeights | None = None,
                 dt: float = DT) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """``L_SL`` (``kin.supervised.supervised_loss``, every term) of PoseReg's poses of a window against its
    ground truth, every frame counted."""
    pred = net.qpos(window.camera, window.object_input, window.object_static, dt)
    present = window.object_present[:, None].expand(-1, window.length)
    return supervised_loss(pred, window.qpos, window.object_true, present, weights)


@torch.no_grad()
def run_posereg(net: PoseRegNet, camera: np.ndarray, object_class: str | None = None, object_size=None,
                object_pose: np.ndarray | None = None) -> EstimateResult:
    """PoseReg over a whole input (camera poses (T, 7), the detected object's (T, 7) or (7,)) as a
    kinematic ``EstimateResult`` (``estimate.kinematic_result``), the arguments of ``estimate``."""
    camera, objects = check_inputs(camera, object_class, object_pose)
    start = time.perf_counter()
    if objects is None:
        objects = np.tile([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0], (len(camera), 1))
    static = object_static(object_class or "", object_size if object_class else None)
    qpos = net.eval().qpos(torch.as_tensor(camera[None]), torch.as_tensor(np.array(objects)[None]),
                           torch.as_tensor(static[None]))[0].double().numpy()
    seconds = time.perf_counter() - start
    return kinematic_result(qpos, object_class, object_size, objects if object_class else None, seconds)
