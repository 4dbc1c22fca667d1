"""Pictures of the arm: MuJoCo's offscreen renderer, headless where there is no display.

`Scene.frame(data, target)` draws the robot (and the target as a red sphere)
into an (H, W, 3) uint8 array; `reach_frames` films a pool's actors reaching a
few targets (one inference each, then the PD servo moving the arm in MuJoCo
physics); `write_animation` stores frames as a GIF (Pillow) or one PNG.

Without a display MuJoCo needs EGL (or OSMesa): `import star` sets MUJOCO_GL=egl
when no display is set and MUJOCO_GL is unset, which has to happen before mujoco
is first imported. On a machine without EGL, install it
(Debian / Ubuntu: `apt-get install libegl1`) or OSMesa (`libosmesa6`, then
MUJOCO_GL=osmesa).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np


class GLUnavailableError(RuntimeError):
    """MuJoCo could not open an OpenGL context (no EGL / OSMesa / display)."""


class Scene:
    """An offscreen renderer for one robot, its camera aimed at the task space."""

    def __init__(self, robot: Any, width: int = 480, height: int = 360) -> None:
        import mujoco

        if not (16 <= width <= 4096 and 16 <= height <= 4096):
            raise ValueError(f"frame size must be 16-4096 pixels, got {width} x {height}")
        try:
            self.renderer = mujoco.Renderer(robot.model, height, width)
        except Exception as exc:  # no GL context: say how to get one
            raise GLUnavailableError(
                f"MuJoCo could not open an OpenGL context (MUJOCO_GL="
                f"{os.environ.get('MUJOCO_GL', 'unset')}): {exc}. Headless, install EGL "
                "(apt-get install libegl1) or OSMesa (libosmesa6, MUJOCO_GL=osmesa)"
            ) from exc
        from star.kinematics.task_space import fit_task_space

        b = fit_task_space(robot)
        self.camera = mujoco.MjvCamera()
        self.camera.lookat[:] = (0.0, 0.0, 0.35 * b.r_max)
        self.camera.distance = 2.0 * b.r_max
        self.camera.azimuth = 135.0
        self.camera.elevation = -20.0
        self._mujoco = mujoco

    def frame(self, data: Any, target: np.ndarray | None = None) -> np.ndarray:
        """(H, W, 3) uint8 picture of `data`'s pose, the target (m) as a red sphere."""
        mj = self._mujoco
        self.renderer.update_scene(data, self.camera)
        if target is not None:
            scene = self.renderer.scene
            if scene.ngeom < scene.maxgeom:
                mj.mjv_initGeom(
                    scene.geoms[scene.ngeom],
                    mj.mjtGeom.mjGEOM_SPHERE,
                    np.array([0.03, 0.0, 0.0]),
                    np.asarray(target, dtype=np.float64),
                    np.eye(3).ravel(),
                    np.array([0.9, 0.1, 0.1, 0.8], dtype=np.float32),
                )
                scene.ngeom += 1
        return self.renderer.render().copy()

    def close(self) -> None:
        self.renderer.close()


def reach_frames(
    robot: Any,
    pool: Any,
    targets: np.ndarray,
    *,
    fps: int = 20,
    seconds_per_target: float = 1.5,
    width: int = 480,
    height: int = 360,
    q_start: np.ndarray | None = None,
) -> tuple[list[np.ndarray], list[float]]:
    """Frames of the arm reaching each target in turn (m, (N, 3)) with the pool's
    actor of the target's partition (one inference, then the servo moves the arm),
    and each task's final distance (m)."""
    import mujoco

    from star.learning.envs import observation
    from star.pool import layers_forward

    targets = np.atleast_2d(np.asarray(targets, dtype=np.float64))
    data = robot.new_data(q_start)
    scene = Scene(robot, width, height)
    steps_per_frame = max(1, round(1.0 / (fps * robot.model.opt.timestep)))
    frames, dist = [], []
    try:
        for tar in targets:
            q = np.asarray(data.qpos[: robot.dof], dtype=np.float64)
            obs = observation(q[None], robot.ee_pos(data)[None], tar[None])
            q_tar = robot.clip_q(layers_forward(pool.actor(int(pool.select(tar))), obs)[0])
            robot.command(data, q_tar)
            for _ in range(max(1, round(seconds_per_target * fps))):
                for _ in range(steps_per_frame):
                    mujoco.mj_step(robot.model, data)
                mujoco.mj_forward(robot.model, data)
                frames.append(scene.frame(data, tar))
            dist.append(float(np.linalg.norm(robot.ee_pos(data) - tar)))
    finally:
        scene.close()
    return frames, dist


def write_animation(frames: list[np.ndarray], path: str | Path, fps: int = 20) -> Path:
    """Frames as an animated GIF (.gif), or the last frame as a PNG (.png)."""
    from PIL import Image

    path = Path(path)
    if not frames:
        raise ValueError("no frames to write")
    images = [Image.fromarray(f) for f in frames]
    if path.suffix.lower() == ".png":
        images[-1].save(path)
    elif path.suffix.lower() == ".gif":
        images[0].save(
            path, save_all=True, append_images=images[1:], duration=round(1000 / fps), loop=0
        )
    else:
        raise ValueError(f"{path}: write a .gif (animation) or a .png (last frame)")
    return path


__all__ = ["GLUnavailableError", "Scene", "reach_frames", "write_animation"]
