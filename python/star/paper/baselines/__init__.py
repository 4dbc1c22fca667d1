"""The paper's two baselines (IV-B) and the relative-mapping networks they run.

*Memory-rich*: one network for the whole task space, trained the way the
DRL reaching works the paper cites do it: a *relative* mapping (the network
outputs a joint change from the current state, applied for many steps per
task). The paper's is up to 1 MB. It does not fit the SRAM, so the emulator
streams it through the SRAM on every inference.

*Heuristic*: P small networks with a relative mapping. The network used at
each step is the one of the partition the end effector is currently in
(Fig. 2b): a task whose start and target lie in different partitions moves
through the partitions in between and loads each one's network on entering it.

What is trained here, and what is charged (say it wherever a number is shown):

* ``memrich-ppo`` (what star-bench uses): the memory-rich network trained as
  the DRL reaching works do it, by PPO (``star.learning.ppo.train_ppo`` on a
  ``TorchReachEnv`` with the relative mapping): episodes of up to
  RELATIVE_STEPS joint changes of at most RELATIVE_MAX_STEP rad per joint, from
  a start anywhere to a target anywhere, reward Eq. (4) per step, a critic
  and GAE (``relative_ppo_config``). The shipped ones have the full 1 MiB
  shape (``memory_rich_shape``, K = 291), started from a K = 128 network
  widened without changing its function (``--init-from``); a network given a
  smaller --hidden is still charged for the 1 MiB shape and is then an
  *accuracy stand-in*.
* ``memrich``: an older relative network of width 128 trained by gradient
  descent through the differentiable FK, unrolled over ``unroll`` small steps
  (``train_relative``). Kept for comparison; star-bench falls back to it only
  when there is no ``memrich-ppo``.
* The heuristic's networks (``heuristic-ppo``): for each P, partition 0's relative
  network, of the heuristic's size at P (``heuristic_width``), trained by PPO as
  above with starts in partition 0 of P and targets anywhere (where the task may
  take the arm); partition i's network is that one turned into sector i by
  star.learning.transfer (a joint change needs no output shift), so all P are the
  heuristic's own networks and one file per width is stored. Where several P share
  a width (P >= 32 Panda, P >= 128 DRV90L) the network trained at the smallest of
  them serves all (its turned start region covers their partitions); the wider
  ones start from the next narrower network, widened (``--init-from``). The
  heuristic's motion and its loads both come from these networks.
* For Fig. 8, a relative network is trained with starts and targets both in
  partition 0 of 32 (the conventional set-up): ``rel-p0of32-ppo`` by PPO as
  above (star-bench's choice), ``rel-p0of32`` through the FK. Beside it, an
  absolute (STAR) actor for the same partition trained with
  ``star.learning.fk_trainer`` (starts anywhere, as STAR trains).

Modules: ``controllers`` (running them, their sizes), ``storage`` (their files),
``training`` (making them, and the command line). Weights live in
models/baselines/<name>.npz, a star.hardware.network_file (W0, b0,
..., float32, no pickle) whose JSON meta holds the kind, mapping, K,
max_step, the training config, the command that produced it, the training
time and the measured kinematic success. Produce them with::

    python -m star.paper.baselines --robot panda --kind memrich-ppo --out models/baselines

(the exact commands of the shipped files are in models/baselines/README.md).
"""

from star.paper.baselines.controllers import (
    MEMORY_RICH_BYTES,
    RELATIVE_MAX_STEP,
    RELATIVE_STEPS,
    heuristic_bytes,
    heuristic_controller,
    heuristic_width,
    kinematic_rollout,
    memory_rich_controller,
    memory_rich_shape,
    partition_network,
    relative_controller,
)
from star.paper.baselines.storage import (
    baselines_dir,
    find_baseline,
    find_heuristic_networks,
    load_network,
    pick_heuristic_network,
    save_network,
)
from star.paper.baselines.training import (
    KINDS,
    RelativeConfig,
    heuristic_check,
    main,
    relative_ppo_config,
    train_relative,
    whole_space_check,
)

__all__ = [
    "KINDS",
    "MEMORY_RICH_BYTES",
    "RELATIVE_MAX_STEP",
    "RELATIVE_STEPS",
    "RelativeConfig",
    "baselines_dir",
    "find_baseline",
    "find_heuristic_networks",
    "heuristic_bytes",
    "heuristic_check",
    "heuristic_controller",
    "heuristic_width",
    "kinematic_rollout",
    "load_network",
    "main",
    "memory_rich_controller",
    "memory_rich_shape",
    "partition_network",
    "pick_heuristic_network",
    "relative_controller",
    "relative_ppo_config",
    "save_network",
    "train_relative",
    "whole_space_check",
]
