"""Shared fixtures: one FMU cache per test session, and case-file helpers."""
from __future__ import annotations

import os
import textwrap
from pathlib import Path

import pytest


def _run_folder(tmp_path_factory, name: str) -> Path:
    """A folder of this test run: shared by its pytest-xdist workers (the FMU builds and the
    unpacked FMUs are written atomically, so the workers can fill one cache together), or the
    session's own without xdist."""
    if os.environ.get("PYTEST_XDIST_WORKER"):
        folder = tmp_path_factory.getbasetemp().parent / name
        folder.mkdir(exist_ok=True)
        return folder
    return tmp_path_factory.mktemp(name)


@pytest.fixture(scope="session")
def fmu_cache(tmp_path_factory) -> Path:
    """FMU cache shared by the whole test run (each distinct FMU is built once)."""
    return _run_folder(tmp_path_factory, "fmu_cache")


@pytest.fixture(scope="session", autouse=True)
def _private_unpack_cache(tmp_path_factory):
    """FMUs are unpacked into $UNDEX_CACHE/unpacked: keep the tests' out of the user's cache."""
    old = os.environ.get("UNDEX_CACHE")
    os.environ["UNDEX_CACHE"] = str(_run_folder(tmp_path_factory, "undex_cache"))
    yield
    if old is None:
        os.environ.pop("UNDEX_CACHE", None)
    else:
        os.environ["UNDEX_CACHE"] = old


@pytest.fixture(scope="session", autouse=True)
def _one_blas_thread_per_worker():
    """With several pytest-xdist workers, each runs BLAS on one thread, as a run's time loop does
    (``orchestrator.run.runner.loop_threads``, which keeps the environment's own choice): the
    workers already fill the cores, and OpenBLAS's threads would spin-wait for the others'."""
    if int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1")) < 2:
        yield
        return
    from orchestrator.run.runner import loop_threads
    with loop_threads():
        yield


@pytest.fixture
def write_case(tmp_path):
    """write_case(text, name="case.toml") -> path of a case file in the test's tmp folder."""
    def _write(text: str, name: str = "case.toml") -> Path:
        p = tmp_path / name
        p.write_text(textwrap.dedent(text))
        return p
    return _write
