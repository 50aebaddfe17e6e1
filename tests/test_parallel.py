"""The process pool every parallel command shares (agents.workbench.runner.as_finished and parallel_map)."""

import math
import operator
import threading

import pytest

from agents.workbench.runner import as_finished, parallel_map

# Held by this process while the workers run; a forked worker would inherit it held, with no thread to release it.
HELD = threading.Lock()


def acquires_held(_: int) -> bool:
    acquired = HELD.acquire(timeout=2.0)
    if acquired:  # a worker that takes both items must find it free again for the second
        HELD.release()
    return acquired


@pytest.mark.parametrize("workers", [1, 2])
def test_parallel_map_is_map_in_the_items_order(workers):
    assert parallel_map(operator.neg, range(7), workers) == [-i for i in range(7)]


def test_as_finished_yields_every_index_once():
    assert sorted(as_finished(operator.neg, [3, 1, 2], workers=2)) == [(0, -3), (1, -1), (2, -2)]


def test_a_workers_exception_is_raised_here():
    with pytest.raises(ValueError, match="math domain error"):
        parallel_map(math.sqrt, [1.0, -1.0, 4.0], workers=2)


def test_workers_do_not_inherit_the_locks_this_process_holds():
    with HELD:  # a forked worker would wait for it and give False
        assert parallel_map(acquires_held, range(2), workers=2) == [True, True]


@pytest.mark.parametrize("workers", [0, 1.5, True])
def test_a_bad_worker_count_names_itself(workers):
    with pytest.raises(ValueError, match=rf"workers = {workers!r} must be an integer >= 1"):
        parallel_map(operator.neg, range(3), workers)


def test_an_empty_map_starts_no_process():
    assert parallel_map(operator.neg, [], workers=2) == []


def threads_here(_: int) -> tuple[int, int]:
    import numba
    import torch

    return numba.get_num_threads(), torch.get_num_threads()


@pytest.mark.parametrize("workers", [2, 3])
def test_workers_share_the_cores_instead_of_each_taking_all(monkeypatch, workers):
    """Each worker's numba and torch threads are the cores divided among the workers (at least one): with the
    default, a thread per core in every worker, numba's parallel batch step waits for descheduled threads."""
    monkeypatch.setattr("os.cpu_count", lambda: 2)
    assert parallel_map(threads_here, range(workers), workers) == [(1, 1)] * workers
