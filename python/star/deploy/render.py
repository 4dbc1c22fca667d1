"""Films of the arm reaching: `reach_frames` films a pool's actors reaching a few
targets (one inference each, then the PD servo moving the arm in MuJoCo physics),
drawn by star.kinematics.scene.Scene (MuJoCo's offscreen renderer; headless through
EGL, see there); `write_animation` stores frames as a GIF (Pillow) or one PNG.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import mujoco
import numpy as np
from PIL import Image

from star.deploy.deployed import DeployedPool
from star.files import atomic_output
from star.kinematics.scene import Scene
from star.learning.envs import check_start_q, check_targets
from star.learning.episode import Move, run_episode
from star.learning.physics import host_act
from star.pool import WeightPool

if TYPE_CHECKING:
    from star.kinematics.robots import Robot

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


def reach_frames(
    robot: Robot,
    pool: WeightPool,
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
    actor of the target's partition (one inference, fp32, then the servo moves the arm
    for seconds_per_target), and each task's final distance (m). With last_only, only
    the last frame is kept (any length then fits in memory); else a film over
    MAX_FILM_BYTES is refused."""
    deployed = DeployedPool(pool, "fp32", robot)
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
            film = _film(robot, data, scene, tar, per_target, steps_per_frame, frames, last_only)
            act = host_act(deployed.policy(deployed.key(tar)))
            # one inference, always run (tau and settle_seconds then play no part), its
            # motion filmed rather than settled
            ep = run_episode(
                robot, data, tar, act, 1, tau=0.005, settle_seconds=3.0, infer_first=True, move=film
            )
            dist.append(ep.final_distance)
    finally:
        scene.close()
    return frames, dist


def _film(
    robot: Robot,
    data: mujoco.MjData,
    scene: Scene,
    tar: np.ndarray,
    n_frames: int,
    steps_per_frame: int,
    frames: list[np.ndarray],
    last_only: bool,
) -> Move:
    """A move for run_episode: the servo commanded, n_frames frames of steps_per_frame
    physics steps each drawn into `frames` (only the last kept with last_only); returns
    the simulated seconds filmed."""

    def move(q_cmd: np.ndarray) -> float:
        robot.command(data, q_cmd)
        for _ in range(n_frames):
            for _ in range(steps_per_frame):
                mujoco.mj_step(robot.model, data)
            mujoco.mj_forward(robot.model, data)
            if last_only:
                frames.clear()
            frames.append(scene.frame(data, tar))
        return n_frames * steps_per_frame * float(robot.model.opt.timestep)

    return move


def write_animation(frames: list[np.ndarray], path: str | Path, fps: int = 20) -> Path:
    """Frames as an animated GIF (.gif), or the last frame as a PNG (.png)."""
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


__all__ = ["check_film_size", "reach_frames", "write_animation"]
