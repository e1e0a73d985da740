"""A process pool whose results do not depend on the number of workers: ``map_ordered``.

Each item is handed to ``fn`` in a fresh interpreter (``spawn``: safe whatever threads the parent
has, Zenoh's or a test's), the results come back in the order of the items, and a pure ``fn``
gives the same list for 1 or N workers. Ctrl-C or a failed item terminates the workers at once
and re-raises in the parent. ``default_workers()`` is every core this process may run on.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
from collections.abc import Callable, Sequence
from typing import TypeVar

T = TypeVar("T")
R = TypeVar("R")


def default_workers() -> int:
    """Every core this process may use (its CPU affinity where the OS tells it)."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def map_ordered(
    fn: Callable[[T], R],
    items: Sequence[T],
    workers: int | None = None,
    progress: Callable[[float], None] | None = None,
) -> list[R]:
    """``[fn(item) for item in items]`` over ``workers`` processes (None: every core; 1: in this process).

    ``fn`` must be picklable (a module-level function); ``progress`` gets the completed fraction.
    """
    workers = default_workers() if workers is None else workers
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    results: list[R | None] = [None] * len(items)
    done = 0

    def report() -> None:
        if progress is not None:
            progress(done / max(len(items), 1))

    report()
    if workers == 1 or len(items) <= 1:
        for i, item in enumerate(items):
            results[i] = fn(item)
            done += 1
            report()
        return results  # type: ignore[return-value]
    pool = multiprocessing.get_context("spawn").Pool(min(workers, len(items)), initializer=_ignore_sigint)
    try:
        jobs = [(fn, i, item) for i, item in enumerate(items)]
        for i, result in pool.imap_unordered(_run_indexed, jobs):  # a worker's exception is raised here
            results[i] = result
            done += 1
            report()
        pool.close()
    except BaseException:
        pool.terminate()  # Ctrl-C or a failed item: stop the workers now, lose nothing but this map
        raise
    finally:
        pool.join()
    return results  # type: ignore[return-value]


def _run_indexed(job: tuple[Callable[[T], R], int, T]) -> tuple[int, R]:
    fn, i, item = job
    return i, fn(item)


def _ignore_sigint() -> None:
    """Workers leave Ctrl-C to the parent, which then terminates them."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
