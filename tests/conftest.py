"""Shared fixtures: one FMU cache per test session, and case-file helpers."""
from __future__ import annotations

import os
import textwrap
from pathlib import Path

import pytest


@pytest.fixture(scope="session")
def fmu_cache(tmp_path_factory) -> Path:
    """FMU cache shared by the whole session (each distinct FMU is built once)."""
    return tmp_path_factory.mktemp("fmu_cache")


@pytest.fixture(scope="session", autouse=True)
def _private_unpack_cache(tmp_path_factory):
    """FMUs are unpacked into $UNDEX_CACHE/unpacked: keep the tests' out of the user's cache."""
    old = os.environ.get("UNDEX_CACHE")
    os.environ["UNDEX_CACHE"] = str(tmp_path_factory.mktemp("undex_cache"))
    yield
    if old is None:
        os.environ.pop("UNDEX_CACHE", None)
    else:
        os.environ["UNDEX_CACHE"] = old


@pytest.fixture
def write_case(tmp_path):
    """write_case(text, name="case.toml") -> path of a case file in the test's tmp folder."""
    def _write(text: str, name: str = "case.toml") -> Path:
        p = tmp_path / name
        p.write_text(textwrap.dedent(text))
        return p
    return _write
