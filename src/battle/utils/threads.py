"""How many CPU threads torch uses in each battle process.

PyTorch's default (one intra-op thread per core) oversubscribes a machine as soon as two
processes run side by side: with two ``battle attack`` runs on 2 cores, each run took about
five times as long as alone (benchmarks/speed/threads.md). battle's networks are small, so
one thread per run loses little alone and wins a lot beside other jobs. Every ``battle``
command therefore sets one thread (``--threads N`` to change it), and a sweep or comparison
with W worker processes gives each worker ``max(1, cores // W)``.
"""

from __future__ import annotations

import os

from battle.errors import BattleError

DEFAULT_THREADS = 1
"""Torch threads of a ``battle`` process unless ``--threads`` says otherwise."""


def cpu_cores() -> int:
    """Cores this process may run on (its affinity mask where the OS has one)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # macOS, Windows
        return max(1, os.cpu_count() or 1)


def check_threads(threads: int) -> int:
    """Return ``threads`` or raise for a count below one."""
    if threads < 1:
        raise BattleError(f"--threads must be >= 1, got {threads}")
    return threads


def set_threads(threads: int = DEFAULT_THREADS) -> int:
    """Make torch use ``threads`` intra-op threads (and as many inter-op threads, where torch
    still allows it: only before its first parallel work). Returns ``threads``."""
    import torch  # here, not at the top: ``battle --help`` imports no torch

    check_threads(threads)
    torch.set_num_threads(threads)
    if torch.get_num_interop_threads() != threads:
        try:
            torch.set_num_interop_threads(threads)
        except RuntimeError:  # parallel work already started in this process: keep it
            pass
    return threads


def check_workers(workers: int, cores: int | None = None) -> int:
    """Return ``workers`` or raise for fewer than one or more than ``cores`` (default: this
    machine's): more processes than cores slow each run by far more than its share."""
    have = cpu_cores() if cores is None else cores
    if workers < 1:
        raise BattleError(f"workers must be >= 1, got {workers}")
    if workers > have:
        raise BattleError(
            f"--workers {workers} is more than the {have} cores here: the runs would wait for "
            f"one another (use at most {have})"
        )
    return workers


def worker_threads(workers: int, cores: int | None = None) -> int:
    """Threads of each of ``workers`` processes sharing ``cores`` (default: this machine's)."""
    have = cpu_cores() if cores is None else cores
    return max(1, have // check_workers(workers, have))


def set_worker_threads(workers: int) -> int:
    """In a worker process of a pool of ``workers``: set and return its share of the cores."""
    return set_threads(worker_threads(workers))
