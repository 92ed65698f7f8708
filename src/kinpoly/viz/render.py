"""Offscreen MP4 rendering of one or two motions side by side (``MUJOCO_GL=egl``, which ``import kinpoly``
selects unless set, works on the CPU).

Each panel replays a clip kinematically on the humanoid model (no dynamics) seen by a camera that
follows the pelvis (or the head-mounted ``egocentric`` camera); two clips are rendered with the same
camera path (the first clip's) and placed side by side.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import mujoco
import numpy as np
from tqdm import tqdm

from kinpoly.errors import KinpolyError
from kinpoly.humanoid.mjcf import HumanoidConfig, SceneObject, build_model, set_object_pose
from kinpoly.humanoid.skeleton import NQ
from kinpoly.motion.clip import MotionClip
from kinpoly.motion.fileio import atomic_path


def _tracking_lookat(clip: MotionClip, smoothing_s: float = 0.5) -> np.ndarray:
    """Pelvis path (T, 3) smoothed by an exponential filter, so the camera does not shake with the gait."""
    root = clip.qpos[:, :3].copy()
    alpha = 1.0 - np.exp(-clip.dt / smoothing_s) if smoothing_s > 0 else 1.0
    out = np.empty_like(root)
    out[0] = root[0]
    for t in range(1, len(root)):
        out[t] = out[t - 1] + alpha * (root[t] - out[t - 1])
    out[:, 2] = 0.9
    return out


def _add_placement_marker(scene: mujoco.MjvScene, meta: dict) -> None:
    """Draw a clip's recorded object placement (``meta["object_pos"]``, e.g. SAMP furniture) as a flat
    translucent disc on the floor with a bar along the object's x axis. It marks where the capture put
    the object; it is not the object's geometry (the scene layer builds that)."""
    if "object_pos" not in meta or scene.ngeom + 2 > scene.maxgeom:
        return
    pos = np.asarray(meta["object_pos"], dtype=np.float64)
    quat = np.asarray(meta.get("object_quat", (1.0, 0.0, 0.0, 0.0)), dtype=np.float64)
    mat = np.zeros(9)
    mujoco.mju_quat2Mat(mat, quat)
    rgba = np.array([0.2, 0.45, 0.85, 0.5], dtype=np.float32)
    for gtype, size, offset in ((mujoco.mjtGeom.mjGEOM_CYLINDER, [0.3, 0.004, 0.0], [0.0, 0.0, 0.004]),
                                (mujoco.mjtGeom.mjGEOM_BOX, [0.3, 0.02, 0.006], [0.15, 0.0, 0.006])):
        centre = pos + mat.reshape(3, 3) @ np.asarray(offset)
        mujoco.mjv_initGeom(scene.geoms[scene.ngeom], gtype, np.asarray(size), centre, mat, rgba)
        scene.ngeom += 1


def _moving_objects(model: mujoco.MjModel, objects, object_poses) -> list[tuple[int, np.ndarray]]:
    """(body id, poses (T, 7)) of each object given per-frame poses."""
    out = []
    for obj, poses in zip(objects, object_poses):
        if poses is None:
            continue
        body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, obj.name)
        poses = np.asarray(poses, dtype=np.float64)
        if poses.ndim != 2 or poses.shape[1] != 7:
            raise KinpolyError(f"per-frame poses of {obj.name!r} need shape (T, 7), got {poses.shape}")
        out.append((body, poses))
    return out


def render_frames(clips: list[MotionClip], width: int = 640, height: int = 480,
                  egocentric: bool = False, progress: bool = True, azimuth: float = 135.0,
                  smoothing_s: float = 0.5, distance: float = 4.0, objects: tuple[SceneObject, ...] = (),
                  object_poses: tuple[np.ndarray | None, ...] = ()):
    """Yield RGB frames (height, width * len(clips), 3) uint8 of the clips side by side, in a scene with
    ``objects`` (shown at their placed poses, or at ``object_poses[i][t]`` (T, 7), pivot position + quat
    wxyz, in frame t when given for object i: a box being pushed, an object the closed loop placed)."""
    if not 1 <= len(clips) <= 2:
        raise KinpolyError(f"render one or two clips, got {len(clips)}")
    model = build_model(HumanoidConfig(objects=tuple(objects)))
    moving = _moving_objects(model, objects, object_poses)
    renderer = mujoco.Renderer(model, height=height, width=width)
    datas = [mujoco.MjData(model) for _ in clips]
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.distance, cam.elevation, cam.azimuth = distance, -15.0, azimuth
    lookat = _tracking_lookat(clips[0], smoothing_s)
    n = max(c.num_frames for c in clips)
    try:
        for t in tqdm(range(n), desc="render", unit="frame", disable=not progress):
            panels = []
            for clip, data in zip(clips, datas):
                data.qpos[:NQ] = clip.qpos[min(t, clip.num_frames - 1)]
                for body, poses in moving:
                    set_object_pose(model, data, body, poses[min(t, len(poses) - 1)])
                mujoco.mj_forward(model, data)
                if egocentric:
                    renderer.update_scene(data, camera="egocentric")
                    # the shadow map cannot resolve a floor seen to the horizon from head height
                    renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False
                else:
                    cam.lookat[:] = lookat[min(t, len(lookat) - 1)]
                    renderer.update_scene(data, camera=cam)
                _add_placement_marker(renderer.scene, clip.meta)
                panels.append(renderer.render())
            yield np.concatenate(panels, axis=1)
    finally:
        renderer.close()


def render_mp4(clips: list[MotionClip], out: str | Path, width: int = 640, height: int = 480,
               egocentric: bool = False, progress: bool = True, objects: tuple[SceneObject, ...] = (),
               object_poses: tuple[np.ndarray | None, ...] = ()) -> Path:
    """Render clips (see ``render_frames``) to an H.264 MP4 at the first clip's frame rate, atomically."""
    import imageio.v2 as imageio

    out = Path(out)
    if out.suffix.lower() != ".mp4":
        raise KinpolyError("output must end in .mp4", out)
    with atomic_path(out) as tmp:
        with imageio.get_writer(tmp, fps=clips[0].fps, codec="libx264", quality=7,
                                macro_block_size=8, format="FFMPEG") as writer:
            for frame in render_frames(clips, width, height, egocentric, progress, objects=objects,
                                       object_poses=object_poses):
                writer.append_data(frame)
    return out


def render_png(clip: MotionClip, out: str | Path, frames: list[int], width: int = 480,
               height: int = 480, azimuth: float = 135.0, objects: tuple[SceneObject, ...] = (),
               object_poses: tuple[np.ndarray | None, ...] = ()) -> Path:
    """A contact sheet: the given frames of one clip side by side, as PNG (objects as in ``render_frames``)."""
    import imageio.v2 as imageio

    frames = [min(max(f, 0), clip.num_frames - 1) for f in frames]
    images = []
    stills = dataclasses.replace(clip, qpos=clip.qpos[frames])
    poses = tuple(None if p is None else np.asarray(p)[frames] for p in object_poses)
    for img in render_frames([stills], width, height, progress=False, azimuth=azimuth,
                             smoothing_s=0.0, distance=2.8, objects=objects, object_poses=poses):
        images.append(img)
    out = Path(out)
    with atomic_path(out) as tmp:
        imageio.imwrite(tmp, np.concatenate(images, axis=1), format="PNG")
    return out
