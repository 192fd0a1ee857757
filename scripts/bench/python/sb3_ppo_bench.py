"""Training speed of Stable-Baselines3's PPO on gymnasium's Hopper-v4, printed as one JSON line.

SB3's defaults (MlpPolicy: separate 64x64 tanh actor and critic; 2048 steps per rollout, minibatch 64, 10 epochs)
on one environment, on the CPU with a fixed number of torch threads. The time is the wall clock of `learn()`
alone (model construction excluded); a callback adds up the time spent collecting rollouts, so the collect
fraction is comparable with `coordigraph bench train`'s. Run from the venv that scripts/bench/setup-python.sh
builds; `coordigraph bench train --compare-sb3` runs it in the same run as ours.
"""

import argparse
import json
import sys
import time
import warnings


def parse_args():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=40960, help="environment steps to train (default 20 x 2048)")
    parser.add_argument("--threads", type=int, default=2, help="torch intra-op threads")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--env", default="Hopper-v4", help="gymnasium environment id")
    parser.add_argument("--actor-hidden", default="64,64", help="hidden widths of the actor (SB3's default 64,64)")
    parser.add_argument("--critic-hidden", default="64,64", help="hidden widths of the critic (SB3's default 64,64)")
    parser.add_argument("--activation", choices=("tanh", "relu", "elu"), default="tanh", help="SB3's default tanh")
    args = parser.parse_args()
    for name in ("actor_hidden", "critic_hidden"):
        text = getattr(args, name)
        try:
            widths = [int(w) for w in text.split(",") if w.strip()]
        except ValueError:
            parser.error(f"--{name.replace('_', '-')} must be comma-separated integers, got {text!r}")
        if any(w < 1 for w in widths):
            parser.error(f"--{name.replace('_', '-')} widths must be at least 1, got {widths}")
        setattr(args, name, widths)
    if args.steps < 1:
        parser.error(f"--steps must be at least 1, got {args.steps}")
    if args.threads < 1:
        parser.error(f"--threads must be at least 1, got {args.threads}")
    return args


def mapped_mujoco_libraries():
    """Paths of every libmujoco mapped into this process (which simulator build the env steps)."""
    with open("/proc/self/maps") as maps:
        paths = {line.split()[-1] for line in maps if "libmujoco" in line}
    return sorted(paths)


def main():
    args = parse_args()

    import torch
    import stable_baselines3
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.env_util import make_vec_env

    # After the imports (which install their own filters): gymnasium's "v4 is out of date" notice is expected.
    warnings.filterwarnings("ignore", message=".*is out of date.*")

    torch.set_num_threads(args.threads)

    class RolloutTimer(BaseCallback):
        """Adds up the wall-clock time between the start and the end of each rollout collection."""

        def __init__(self):
            super().__init__()
            self.collect_seconds = 0.0
            self._started = None

        def _on_rollout_start(self):
            self._started = time.perf_counter()

        def _on_rollout_end(self):
            self.collect_seconds += time.perf_counter() - self._started

        def _on_step(self):
            return True

    env = make_vec_env(args.env, n_envs=1, seed=args.seed)
    model = PPO(
        "MlpPolicy",
        env,
        policy_kwargs={
            "net_arch": {"pi": args.actor_hidden, "vf": args.critic_hidden},
            "activation_fn": {"tanh": torch.nn.Tanh, "relu": torch.nn.ReLU, "elu": torch.nn.ELU}[args.activation],
        },
        device="cpu",
        seed=args.seed,
        verbose=0,
    )
    timer = RolloutTimer()
    start = time.perf_counter()
    model.learn(total_timesteps=args.steps, callback=timer, progress_bar=False)
    seconds = time.perf_counter() - start
    # learn() finishes the rollout that crosses total_timesteps, so count what it actually stepped.
    steps = model.num_timesteps
    print(
        json.dumps(
            {
                "implementation": f"stable-baselines3 {stable_baselines3.__version__} PPO",
                "env": args.env,
                "steps": steps,
                "seconds": seconds,
                "steps_per_second": steps / seconds,
                "collect_fraction": timer.collect_seconds / seconds,
                "n_envs": 1,
                "n_steps": model.n_steps,
                "batch_size": model.batch_size,
                "n_epochs": model.n_epochs,
                "actor_hidden": args.actor_hidden,
                "critic_hidden": args.critic_hidden,
                "activation": args.activation,
                "threads": torch.get_num_threads(),
                "torch": torch.__version__,
                "python": sys.version.split()[0],
                "mujoco_libraries": mapped_mujoco_libraries(),
            }
        )
    )


if __name__ == "__main__":
    main()
