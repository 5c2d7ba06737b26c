"""The time loop's BLAS threads: one while the units step, unless the environment chose."""
from __future__ import annotations

import numpy as np
import pytest
from threadpoolctl import threadpool_info, threadpool_limits

from orchestrator.run.runner import LOOP_BLAS_THREADS, THREAD_VARS, loop_threads


def _blas_threads():
    return {lib["filepath"]: lib["num_threads"] for lib in threadpool_info() if lib["user_api"] == "blas"}


@pytest.fixture
def no_thread_vars(monkeypatch):
    for k in THREAD_VARS:
        monkeypatch.delenv(k, raising=False)


def test_blas_runs_on_one_thread_inside_the_loop_and_as_before_after_it(no_thread_vars):
    np.ones((2, 2)) @ np.ones((2, 2))       # BLAS loaded
    with threadpool_limits(LOOP_BLAS_THREADS + 1, user_api="blas"):    # more than the loop's
        before = _blas_threads()
        assert before and set(before.values()) == {LOOP_BLAS_THREADS + 1}
        with loop_threads():
            assert set(_blas_threads().values()) == {LOOP_BLAS_THREADS}
        assert _blas_threads() == before


def test_a_thread_count_set_in_the_environment_is_kept(no_thread_vars, monkeypatch):
    monkeypatch.setenv("OPENBLAS_NUM_THREADS", "2")
    with threadpool_limits(LOOP_BLAS_THREADS + 1, user_api="blas"):
        before = _blas_threads()
        with loop_threads():
            assert _blas_threads() == before
