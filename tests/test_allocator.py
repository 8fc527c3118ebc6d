"""swarmdeck.allocator: glibc's thresholds set once per process, and training sets them."""

import ctypes.util
import subprocess
import sys

import pytest

GLIBC = sys.platform.startswith("linux") and "libc.so" in (ctypes.util.find_library("c") or "")


@pytest.mark.skipif(not GLIBC, reason="mallopt is glibc's")
def test_the_thresholds_are_set_once_and_training_sets_them() -> None:
    # A fresh interpreter: the setting is process-wide and stays for the process's life.
    code = (
        "from swarmdeck import allocator, train\n"
        "assert not allocator._kept\n"
        "train.build(train.TrainSpec(algo='maddpg', scenario='3a2o',"
        " overrides={'n_envs': 2, 'buffer_size': 1000, 'batch_size': 8}))\n"
        "assert allocator._kept\n"
        "assert allocator.keep_freed_memory() and allocator.keep_freed_memory()\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
