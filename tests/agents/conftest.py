"""Shared set-up of the agents tests: one torch and one numba thread (the 2 CI cores run the tests)."""

from __future__ import annotations

import pytest

SCENARIOS = ("sphere", "stomach", "colon", "balloon")
"""Every shipped reach scenario; the smoke test covers each."""


@pytest.fixture(autouse=True)
def _one_thread() -> None:
    """Keep torch to one thread: the env, not the network, is the cost, and more threads fight it."""
    import torch

    torch.set_num_threads(1)
