"""Spawn-pool workers exit when their driver dies: nothing a kill -9 leaves behind keeps running."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

DRIVER = """
import time
from retread.experiments.pool import spawn_pool

pool = spawn_pool(2)
futures = [pool.submit(time.sleep, 300) for _ in range(2)]
while len(pool._processes) < 2:
    time.sleep(0.05)
print("up", flush=True)
time.sleep(300)
"""


def _alive(pid: int) -> bool:
    """Running (a zombie waiting to be reaped by init has exited)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except (FileNotFoundError, ProcessLookupError):
        return False


def _children(pid: int) -> list[int]:
    found = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except (FileNotFoundError, ProcessLookupError):
            continue
        if int(fields[1]) == pid:
            found.append(int(stat.parent.name))
    return found


def test_workers_and_resource_tracker_exit_when_the_driver_is_killed():
    driver = subprocess.Popen([sys.executable, "-c", DRIVER], stdout=subprocess.PIPE, text=True)
    try:
        assert driver.stdout.readline().strip() == "up"
        deadline = time.monotonic() + 60
        while len(_children(driver.pid)) < 3 and time.monotonic() < deadline:  # two workers and the resource tracker
            time.sleep(0.1)
        spawned = _children(driver.pid)
        assert len(spawned) >= 2, spawned
        time.sleep(1.0)  # the workers' initialisers (and their watchdogs) have run
    finally:
        os.kill(driver.pid, signal.SIGKILL)
        driver.wait()
    deadline = time.monotonic() + 10
    while any(_alive(pid) for pid in spawned) and time.monotonic() < deadline:
        time.sleep(0.1)
    survivors = [pid for pid in spawned if _alive(pid)]
    for pid in survivors:  # leave nothing running when the test fails
        os.kill(pid, signal.SIGKILL)
    assert not survivors, "processes outlived their driver"
