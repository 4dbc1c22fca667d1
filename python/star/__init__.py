"""STAR: memory-aware neural joint controllers on an emulated NN accelerator.

Main entry points (each imported on first use, so `import star` stays light):

- ``star.load_pool(name_or_dir)``: a shipped weight pool by name (``star pools``
  lists them) or a pool folder -> ``star.pool.WeightPool``.
- ``star.PoolPolicy(pool)`` / ``PoolPolicy.load(name)``: ``.predict(xyz) -> q``
  (target in metres -> joint angles in rad, one or a batch), ``.reach(xyz)`` (the
  closed loop of up to N inferences, kinematic).
- ``star.Controller.from_pool(robot, pool)``: the same actors with the PD servo in
  MuJoCo physics and the accelerator's time / energy accounting (star.deploy.runtime).
- ``star.load_robot(name_or_path, ee=, lock=, floor=)``: the shipped arms ("panda",
  "drv90l", "ur5e", "drv90l-5dof", "drv90l-4dof") or a user's MJCF / URDF file, with
  batched FK (star.kinematics.arm_import says what an imported file may hold).
- Gymnasium: ``gymnasium.make("star/PandaReach-v0")`` (and "star/DRV90LReach-v0")
  after ``import star``; see star.learning.envs.ReachEnv.
- Command line: ``star`` (pools, train, eval, export, render, ...), ``star-bench``.

Data flows one way: robots -> task_space -> training (envs, ppo, search, pool)
-> quantize -> accelerator (C++ core, star._core) -> runtime -> bench.
See docs/architecture.md.
"""

from __future__ import annotations

__version__ = "0.1.0"


#: Gymnasium ids of the MuJoCo reach environments (star.learning.envs.ReachEnv), registered
#: on import
GYM_IDS = {
    "panda": "star/PandaReach-v0",
    "drv90l": "star/DRV90LReach-v0",
    "ur5e": "star/UR5eReach-v0",
}


def _startup() -> None:
    import os
    import sys

    # Headless Linux: MuJoCo's offscreen renderer needs EGL, and MUJOCO_GL is read when
    # mujoco is first imported (star.kinematics.scene explains; MUJOCO_GL set by the user wins).
    if sys.platform.startswith("linux") and not (
        os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
    ):
        os.environ.setdefault("MUJOCO_GL", "egl")
    try:  # string entry points: registering imports neither torch nor mujoco
        import gymnasium
    except ImportError:  # pragma: no cover - gymnasium is a dependency
        return
    for robot, env_id in GYM_IDS.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(
                id=env_id, entry_point="star.learning.envs:ReachEnv", kwargs={"robot": robot}
            )


_startup()
__all__ = [
    "GYM_IDS",
    "ROBOT_NAMES",
    "Controller",
    "PoolPolicy",
    "Robot",
    "load_pool",
    "load_robot",
    "models_dir",
]

_LAZY = {
    "ROBOT_NAMES": "star.kinematics.robots",
    "Robot": "star.kinematics.robots",
    "load_robot": "star.kinematics.robots",
    "models_dir": "star.paths",
    "load_pool": "star.deploy.policy",
    "PoolPolicy": "star.deploy.policy",
    "Controller": "star.deploy.runtime",
}


def __getattr__(name: str):
    # Lazy, so `import star._core` or `star --help` does not pay for mujoco / torch.
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'star' has no attribute {name!r}")
