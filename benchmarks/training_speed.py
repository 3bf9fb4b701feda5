"""Env steps/s during SAC training (with gradient updates), to plan training budgets.

    .venv/bin/python benchmarks/training_speed.py --domain kinova3 --steps 2000

Measures, in one run: 1 and 2 torch threads for a single training run, and 1 vs 2
training runs in parallel (separate processes, 1 thread each), on the option's
own-origin env with the domain's YAML hyperparameters (learning starts after 200 steps).
Run it on a quiet machine: it is the numbers, not the machine, that should vary.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import time


def _run(domain_name: str, option: str, steps: int, threads: int, queue) -> None:
    import torch

    torch.set_num_threads(threads)
    from retread.domains import get_domain
    from retread.domains.training import option_config
    from retread.skills.checkpoint import algorithm

    domain = get_domain(domain_name)
    config = option_config(domain, option)
    kwargs = {**config.algo_kwargs, "learning_starts": 200}
    model = algorithm(config.algo)("MlpPolicy", domain.make_env(option), device="cpu", verbose=0,
                                   policy_kwargs=config.policy_kwargs or None, **kwargs)
    model.learn(200)  # random warm-up, excluded from the timing
    start = time.perf_counter()
    model.learn(steps, reset_num_timesteps=False)
    queue.put(steps / (time.perf_counter() - start))


def measure(domain: str, option: str, steps: int, threads: int, parallel: int) -> list[float]:
    queue = mp.get_context("fork").Queue()
    procs = [mp.get_context("fork").Process(target=_run, args=(domain, option, steps, threads, queue)) for _ in range(parallel)]
    for p in procs:
        p.start()
    rates = [queue.get() for _ in procs]
    for p in procs:
        p.join()
    return rates


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--domain", default="kinova3")
    parser.add_argument("--option", default="reach")
    parser.add_argument("--steps", type=int, default=2000)
    args = parser.parse_args()
    print(f"SAC training speed, {args.domain}/{args.option}, {args.steps} timed steps per run")
    print(f"{'setting':<34}{'steps/s per run':>16}{'total steps/s':>15}")
    for label, threads, parallel in (("1 run, 1 thread", 1, 1), ("1 run, 2 threads", 2, 1), ("2 runs in parallel, 1 thread each", 1, 2)):
        rates = measure(args.domain, args.option, args.steps, threads, parallel)
        print(f"{label:<34}{sum(rates) / len(rates):>16.1f}{sum(rates):>15.1f}")


if __name__ == "__main__":
    main()
