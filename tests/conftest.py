"""Shared fixtures: a results directory per test session, and one thread for torch."""

from __future__ import annotations

import os

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")


@pytest.fixture(scope="session", autouse=True)
def _one_torch_thread():
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:  # pragma: no cover - torch is a dependency
        pass


@pytest.fixture(scope="session")
def session_results(tmp_path_factory):
    """A results tree shared by the tests of one session, so datasets and models are made once."""
    return tmp_path_factory.mktemp("results")
