"""One PPO run on partition 0 outside `star train`: the driver of docs/training.md's table.

    python experiments/scripts/ppo_experiment.py --robot panda --P 128 --K 48 --secs 300 --ep 1 \
        --aa 3 --logstd -2 --batch 7680 --kl 0.03 --st 2 --run runs/L     # run L

Writes RUN/log.csv (the per-iteration PPO log) and RUN/checkpoint.pt. Flags map to
PPOConfig record keys (star.learning.ppo) / ReachConfig fields: --ep episode_steps,
--aa alpha_adapt, --astat alpha_stat, --st std_feedback, --zn zero_init_nuisance, --lss
log_std_lr_scale, --anti antithetic, --group group_size, --clip clip_coef, --tau tau (m,
the reward's and the logged success's threshold), --inputs actor_inputs, --kl desired_kl,
--cw critic_width, --ema ema_decay, --best keep_best, --jr std_joint_ratio, --hard
hard_task_share, --hpow hard_task_power, --bound bound_coef.
Seed 0, one torch thread.
"""

from __future__ import annotations

import argparse

import torch

from star.kinematics.robots import load_robot
from star.learning.envs import ReachConfig, TorchReachEnv
from star.learning.ppo import PPOConfig, train_ppo


def main() -> None:
    ap = argparse.ArgumentParser()
    add = ap.add_argument
    add("--robot", default="panda")
    add("--P", type=int, default=128)
    add("--K", type=int, default=48)
    add("--ep", type=int, default=15)
    add("--alpha", type=float, default=10.0)
    add("--c", type=float, default=1.0)
    add("--secs", type=float, default=300)
    add("--iters", type=int, default=100_000)
    add("--lr_schedule", default="adaptive")
    add("--kl", type=float, default=0.01)
    add("--epochs", type=int, default=5)
    add("--mb", type=int, default=4)
    add("--logstd", type=float, default=-1.0)
    add("--batch", type=int, default=30720)
    add("--cw", type=int, default=64)
    add("--aa", type=float, default=0.0)
    add("--astat", default="median")
    add("--st", type=float, default=0.0)
    add("--zn", type=int, default=1)
    add("--lss", type=float, default=10.0)
    add("--anti", type=int, default=0)
    add("--group", type=int, default=1)
    add("--clip", type=float, default=0.1)
    add("--tau", type=float, default=0.005)
    add("--ema", type=float, default=0.0)
    add("--best", type=int, default=0)
    add("--jr", type=float, default=0.0)
    add("--hard", type=float, default=0.0)
    add("--hpow", type=float, default=1.0)
    add("--bound", type=float, default=0.0)
    add("--inputs", default="all")
    add("--run", default=None)
    a = ap.parse_args()
    torch.set_num_threads(1)
    cfg = PPOConfig.from_dict(
        dict(
            batch_size=a.batch,
            max_seconds=a.secs,
            max_iterations=a.iters,
            stop_success=0.995,
            lr_schedule=a.lr_schedule,
            desired_kl=a.kl,
            update_epochs=a.epochs,
            num_minibatches=a.mb,
            init_log_std=a.logstd,
            critic_width=a.cw,
            alpha_adapt=a.aa,
            alpha_stat=a.astat,
            std_feedback=a.st,
            zero_init_nuisance=bool(a.zn),
            log_std_lr_scale=a.lss,
            antithetic=bool(a.anti),
            group_size=a.group,
            clip_coef=a.clip,
            ema_decay=a.ema,
            keep_best=bool(a.best),
            actor_inputs=a.inputs,
            std_joint_ratio=a.jr,
            hard_task_share=a.hard,
            hard_task_power=a.hpow,
            bound_coef=a.bound,
        )
    )
    reach = ReachConfig(tau=a.tau, alpha=a.alpha, c=a.c, episode_steps=a.ep)
    env = TorchReachEnv(load_robot(a.robot), a.P, 0, cfg.num_envs, reach, seed=0, group=a.group)
    res = train_ppo(env, a.K, cfg, seed=0, run_dir=a.run)
    print(
        f"iterations {res.iterations}, {res.seconds:.0f}s, held-out one-shot success "
        f"{res.success:.4f}, median {1000 * res.median_distance:.2f} mm"
    )


if __name__ == "__main__":
    main()
