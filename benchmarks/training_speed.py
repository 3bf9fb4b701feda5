"""Env steps/s during SAC training (with gradient updates), to plan training budgets.

    .venv/bin/python benchmarks/training_speed.py --domain kinova3 --steps 2000

Measures, in one run: 1 and 2 torch threads for a single training run, one run
stepping 2 envs in subprocesses (``SubprocVecEnv``, two gradient steps per
vector step, so still one update per env step), and 2 training runs in parallel
(separate processes, 1 thread each), on the option's own-origin env with the
domain's YAML hyperparameters (learning starts after 200 steps). Run it on a quiet
machine (``scripts/quiet_benchmark.sh`` pauses training jobs meanwhile): it is the
numbers, not the machine, that should vary.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import time

from retread.planning.predict import DEFAULT_DOMAIN


def _run(domain_name: str, option: str, steps: int, threads: int, n_envs: int, queue) -> None:
    import torch
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    torch.set_num_threads(threads)
    from retread.domains import get_domain
    from retread.domains.training import option_config
    from retread.skills.checkpoint import algorithm

    domain = get_domain(domain_name)
    config = option_config(domain, option)
    kwargs = {**config.algo_kwargs, "learning_starts": 200}
    kwargs["gradient_steps"] = kwargs.get("gradient_steps", 1) * n_envs  # same updates per env step
    make = [lambda: domain.make_env(option)] * n_envs
    env = SubprocVecEnv(make, start_method="spawn") if n_envs > 1 else DummyVecEnv(make)
    model = algorithm(config.algo)("MlpPolicy", env, device="cpu", verbose=0,
                                   policy_kwargs=config.policy_kwargs or None, **kwargs)
    model.learn(200)  # random warm-up, excluded from the timing
    start = time.perf_counter()
    model.learn(steps, reset_num_timesteps=False)
    queue.put(steps / (time.perf_counter() - start))
    env.close()


def measure(domain: str, option: str, steps: int, threads: int, parallel: int, n_envs: int) -> list[float]:
    queue = mp.get_context("spawn").Queue()
    procs = [mp.get_context("spawn").Process(target=_run, args=(domain, option, steps, threads, n_envs, queue))
             for _ in range(parallel)]
    for p in procs:
        p.start()
    rates = [queue.get() for _ in procs]
    for p in procs:
        p.join()
    return rates


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--domain", default=DEFAULT_DOMAIN)
    parser.add_argument("--option", default="reach")
    parser.add_argument("--steps", type=int, default=2000)
    args = parser.parse_args()
    print(f"SAC training speed, {args.domain}/{args.option}, {args.steps} timed steps per run")
    print(f"{'setting':<34}{'steps/s per run':>16}{'total steps/s':>15}")
    settings = (("1 run, 1 thread", 1, 1, 1), ("1 run, 2 threads", 2, 1, 1), ("1 run, 2 envs (subprocesses)", 1, 1, 2),
                ("2 runs in parallel, 1 thread each", 1, 2, 1))
    for label, threads, parallel, n_envs in settings:
        rates = measure(args.domain, args.option, args.steps, threads, parallel, n_envs)
        print(f"{label:<34}{sum(rates) / len(rates):>16.1f}{sum(rates):>15.1f}")


if __name__ == "__main__":
    main()
