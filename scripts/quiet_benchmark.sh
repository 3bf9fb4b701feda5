#!/usr/bin/env bash
# Run a benchmark on quiet cores: pause (SIGSTOP) every running training job (`retread train`,
# `retread adapt`, `benchmarks/adaptation.py --run`) for its duration, then continue them (SIGCONT),
# even if the benchmark fails or is interrupted.
#   scripts/quiet_benchmark.sh .venv/bin/python benchmarks/evaluation_throughput.py --strict
set -uo pipefail
cd "$(dirname "$0")/.."
jobs=$(pgrep -f "retread (train|adapt)|benchmarks/adaptation.py" | tr '\n' ' ')
resume() { [ -n "$jobs" ] && kill -CONT $jobs 2>/dev/null; }
trap resume EXIT
[ -n "$jobs" ] && { echo "pausing training jobs: $jobs"; kill -STOP $jobs; }
sleep 2
"$@"
