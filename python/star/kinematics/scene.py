"""A picture of a robot: MuJoCo's offscreen renderer, headless where there is no display.

`Scene(robot).frame(data, target)` draws the robot (and the target as a red sphere)
into an (H, W, 3) uint8 array, the camera aimed at the robot's task space. It serves
star.learning.envs.ReachEnv (render_mode "rgb_array") and star.deploy.render (the
films of `star render`).

Without a display MuJoCo needs EGL (or OSMesa): `import star` sets MUJOCO_GL=egl
when no display is set and MUJOCO_GL is unset, which has to happen before mujoco
is first imported. On a machine without EGL, install it
(Debian / Ubuntu: `apt-get install libegl1`) or OSMesa (`libosmesa6`, then
MUJOCO_GL=osmesa).
"""

from __future__ import annotations

import os
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from star.kinematics.robots import Robot


class GLUnavailableError(RuntimeError):
    """MuJoCo could not open an OpenGL context (no EGL / OSMesa / display)."""


class Scene:
    """An offscreen renderer for one robot, its camera aimed at the task space."""

    def __init__(self, robot: Robot, width: int = 480, height: int = 360) -> None:
        import mujoco

        # MuJoCo renders into the model's offscreen framebuffer (<visual><global offwidth
        # offheight>): a bigger frame is a size error, not a missing OpenGL
        vis = robot.model.vis.global_
        top_w, top_h = int(vis.offwidth), int(vis.offheight)
        if not (16 <= width <= top_w and 16 <= height <= top_h):
            raise ValueError(
                f"frame size must be 16-{top_w} x 16-{top_h} pixels ({robot.name}'s offscreen "
                f"framebuffer, <visual><global offwidth offheight> in its model), got "
                f"{width} x {height}"
            )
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


__all__ = ["GLUnavailableError", "Scene"]
