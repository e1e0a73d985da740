"""A process pool whose results do not depend on the number of workers: ``map_ordered``.

``map_ordered(fn, items, workers)`` is ``[fn(x) for x in items]`` computed by up
to ``workers`` processes (None: every core; 1, or one item: in this process);
``fn`` must be a module-level function of one picklable argument whose result
depends on that argument only, so the list is identical for 1 or N workers.
Start method: ``fork`` when this process runs a single thread (workers start in
milliseconds and share the compiled kernels already loaded here), ``spawn``
otherwise (safe whatever threads, Zenoh's or a test's, the parent has; each
worker then loads the kernels from the disk cache). ``initializer`` runs once
in each worker (e.g. loading the kernels). Ctrl-C or a failed item terminates
the workers at once and re-raises in the parent. Shared by ``sbw sweep`` and
the thesis commands.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import threading
from collections.abc import Callable, Sequence
from typing import Any, TypeVar

T = TypeVar("T")
R = TypeVar("R")


def default_workers() -> int:
    """Every core this process may use (its CPU affinity where the OS tells it)."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def validate_workers(workers: int) -> int:
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
    return workers


def start_method() -> str:
    return "fork" if threading.active_count() == 1 and "fork" in multiprocessing.get_all_start_methods() else "spawn"


def map_ordered(
    fn: Callable[[T], R],
    items: Sequence[T],
    workers: int | None = None,
    progress: Callable[[float], None] | None = None,
    initializer: Callable[[], None] | None = None,
) -> list[R]:
    """``[fn(item) for item in items]`` over ``workers`` processes; ``progress`` gets the completed fraction."""
    workers = default_workers() if workers is None else validate_workers(workers)
    results: list[Any] = [None] * len(items)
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
        return results
    context = multiprocessing.get_context(start_method())
    pool = context.Pool(min(workers, len(items)), initializer=_worker_init, initargs=(initializer,))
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
    return results


def _run_indexed(job: tuple[Callable[[Any], Any], int, Any]) -> tuple[int, Any]:
    fn, i, item = job
    return i, fn(item)


def _worker_init(initializer: Callable[[], None] | None) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # workers leave Ctrl-C to the parent, which terminates them
    if initializer is not None:
        initializer()
