"""Wall time of `retread predict TASK` as a user types it: a fresh process each time, cold (an empty fit cache) and warm.

    .venv/bin/python benchmarks/predict_latency.py [--task pick_place] [--domain kinova3] [--repeats 5] \
        [--json docs/figures/kinova3-predict-latency.json]

The first run fits every competence and value model into an empty ``RETREAD_CACHE_DIR``; the warm runs read them
back, which is what a second `retread predict` does (issue 17 asks for under 3 s warm, no simulator).
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from retread.skills.io import write_bytes_atomic


def timed_run(argv: list[str], env: dict) -> float:
    start = time.perf_counter()
    subprocess.run(argv, check=True, stdout=subprocess.DEVNULL, env=env)
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="pick_place")
    parser.add_argument("--domain", default="kinova3")
    parser.add_argument("--repeats", type=int, default=5, help="warm runs")
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()

    argv = [str(Path(sys.executable).with_name("retread")), "predict", args.task, "--domain", args.domain]  # the installed command
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "RETREAD_CACHE_DIR": cache}
        cold = timed_run(argv, env)
        warm = [timed_run(argv, env) for _ in range(args.repeats)]
    # the KD-tree queries run on every core, so another job on the machine slows them: say how busy it was
    result = {"task": args.task, "domain": args.domain, "cold_s": cold, "warm_s": warm,
              "warm_median_s": statistics.median(warm), "load_average": os.getloadavg()[0], "cores": os.cpu_count(),
              "command": shlex.join(["python", "benchmarks/predict_latency.py", *sys.argv[1:]])}
    print(f"retread predict {args.task} --domain {args.domain}: cold {cold:.2f} s, warm median "
          f"{result['warm_median_s']:.2f} s over {args.repeats} (each a fresh process; load average "
          f"{result['load_average']:.2f} on {result['cores']} cores)")
    if args.json:
        write_bytes_atomic(args.json, (json.dumps(result, indent=2) + "\n").encode())


if __name__ == "__main__":
    main()
