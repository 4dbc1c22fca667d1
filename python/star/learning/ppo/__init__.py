"""PPO for the reach task (paper Algorithm 2): a small core, the research options as
strategies.

Actor: observation (Eq. 2) -> 4 hidden tanh layers of K units -> n outputs, the mean of
a diagonal Gaussian over the absolute joint targets; the log standard deviation is a
learned, state-independent vector. Critic: same shape with its own width (only the actor
is deployed, so only the actor is sized). Both see the observation through a fixed
affine normalisation measured once from the environment's initial observations, and the
actor's output u maps to joint angles by q = centre + half_range * u; both maps are
folded into the first and last layers on export (`Actor.export_layers`), so a deployed
actor is exactly 5 (W, b) pairs taking raw radians/metres and giving radians.

One iteration: roll out num_steps steps in num_envs parallel environments, GAE
advantages (gamma, lambda) with returns = advantages + values, then update_epochs passes
over shuffled minibatches of the clipped surrogate, the squared value error and the
entropy bonus, one Adam optimiser, gradients clipped to max_grad_norm.

Modules, one concept each:
    config      PPOConfig (Table I, our fixed choices, the options), its one check and
                its flat record (pool.json's train_config.ppo, checkpoints)
    loop        train_ppo: the loop, top to bottom; set-up and the held-out check
    rollout     lines 3-10: the rollout and its advantages (critic GAE or task groups)
    update      lines 11-18: the clipped update, the KL-adaptive learning rate
    estimates   log-density, GAE, group advantages, explained variance
    strategies  the options in the loop: alpha and std steering, hard-task draws, the
                bound penalty, the weight average, the best actor
    state       a run's state (Run), a rollout (Batch), the Strategy interface
    checkpoint  checkpoint.pt: save, load safely, continue exactly
    log         log.csv and the progress line
`star train`'s presets (the paper's, STAR's tuned one) are in star.learning.presets.

The same loop trains the baselines' relative mapping (an env built with mapping
"relative": actions are joint changes, many steps per task, the held-out check runs the
policy mean for up to episode_steps steps). Same seed, same thread count, CPU: same
weights; a checkpoint continues a stopped run exactly where it was.
"""

from star.learning.ppo.checkpoint import CHECKPOINT_KEYS, load_checkpoint
from star.learning.ppo.config import (
    RECORD_KEYS,
    AlphaAdapt,
    BoundPenalty,
    HardTasks,
    PPOConfig,
    StdSteering,
    TaskGroups,
    WeightAverage,
    record_types,
)
from star.learning.ppo.estimates import (
    explained_variance,
    gae_advantages,
    gaussian_log_prob,
    group_advantages,
)
from star.learning.ppo.log import LOG_FIELDS
from star.learning.ppo.loop import PPOResult, train_ppo

__all__ = [
    "CHECKPOINT_KEYS",
    "LOG_FIELDS",
    "RECORD_KEYS",
    "AlphaAdapt",
    "BoundPenalty",
    "HardTasks",
    "PPOConfig",
    "PPOResult",
    "StdSteering",
    "TaskGroups",
    "WeightAverage",
    "explained_variance",
    "gae_advantages",
    "gaussian_log_prob",
    "group_advantages",
    "load_checkpoint",
    "record_types",
    "train_ppo",
]
