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


# Frames a film may hold in memory (bytes): each frame is kept as an RGB array and, for
# a GIF, once more by the encoder; a film beyond this is refused before it is rendered.
MAX_FILM_BYTES = 2 << 30


def check_film_size(n_frames: int, width: int, height: int) -> None:
    """ValueError, with the estimate and the limit, if n_frames frames of width x height
    pixels would not fit in MAX_FILM_BYTES."""
    need = 2 * 3 * n_frames * width * height
    if need > MAX_FILM_BYTES:
        raise ValueError(
            f"{n_frames} frames of {width} x {height} need about {need / 1e9:.1f} GB in "
            f"memory, over the limit of {MAX_FILM_BYTES / 1e9:.1f} GB; film fewer targets, "
            "seconds or frames per second, smaller frames, or write a .png (the last frame)"
        )


class Scene:
    """An offscreen renderer for one robot, its camera aimed at the task space."""

    def __init__(self, robot: Any, width: int = 480, height: int = 360) -> None:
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
    last_only: bool = False,
) -> tuple[list[np.ndarray], list[float]]:
    """Frames of the arm reaching each target in turn (m, (N, 3)) with the pool's
    actor of the target's partition (one inference, then the servo moves the arm),
    and each task's final distance (m). With last_only, only the last frame is kept
    (any length then fits in memory); else a film over MAX_FILM_BYTES is refused."""
    import mujoco

    from star.deploy.runtime import check_pool_robot
    from star.learning.envs import check_start_q, check_targets, observation
    from star.pool import layers_forward

    check_pool_robot(pool, robot)
    targets = np.atleast_2d(check_targets(targets))
    per_target = max(1, round(seconds_per_target * fps))
    if not last_only:
        check_film_size(len(targets) * per_target, width, height)
    data = robot.new_data(None if q_start is None else check_start_q(robot, q_start))
    scene = Scene(robot, width, height)
    steps_per_frame = max(1, round(1.0 / (fps * robot.model.opt.timestep)))
    frames: list[np.ndarray] = []
    dist: list[float] = []
    try:
        for tar in targets:
            q = np.asarray(data.qpos[: robot.dof], dtype=np.float64)
            obs = observation(q[None], robot.ee_pos(data)[None], tar[None])
            q_tar = robot.clip_q(layers_forward(pool.actor(int(pool.select(tar))), obs)[0])
            robot.command(data, q_tar)
            for _ in range(per_target):
                for _ in range(steps_per_frame):
                    mujoco.mj_step(robot.model, data)
                mujoco.mj_forward(robot.model, data)
                if last_only:
                    frames.clear()
                frames.append(scene.frame(data, tar))
            dist.append(float(np.linalg.norm(robot.ee_pos(data) - tar)))
    finally:
        scene.close()
    return frames, dist


def write_animation(frames: list[np.ndarray], path: str | Path, fps: int = 20) -> Path:
    """Frames as an animated GIF (.gif), or the last frame as a PNG (.png)."""
    from PIL import Image

    from star.files import atomic_output

    path = Path(path)
    kind = path.suffix.lower()
    if not frames:
        raise ValueError("no frames to write")
    if kind not in (".gif", ".png"):
        raise ValueError(f"{path}: write a .gif (animation) or a .png (last frame)")
    images = [Image.fromarray(f) for f in (frames if kind == ".gif" else frames[-1:])]
    with atomic_output(path, "-o") as tmp:  # no half a GIF, no temporary file left
        if kind == ".png":
            images[-1].save(tmp, format="PNG")
        else:
            images[0].save(
                tmp,
                format="GIF",
                save_all=True,
                append_images=images[1:],
                duration=round(1000 / fps),
                loop=0,
            )
    return path


__all__ = ["GLUnavailableError", "Scene", "reach_frames", "write_animation"]
