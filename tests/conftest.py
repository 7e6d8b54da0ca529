"""Fixtures shared by several test files (pytest loads this first; nothing heavy is imported here).

``one_torch_thread``: opt in per module with
``pytestmark = [pytest.mark.torch, pytest.mark.usefixtures("one_torch_thread")]``.
"""
from __future__ import annotations

import pytest


@pytest.fixture(scope="module")
def one_torch_thread():
    """Run a module's torch tests on one intra-op thread, restoring the count afterwards.

    Intra-op threads on a shared 2-core machine (or beside another xdist worker) make every
    small op wait for a descheduled thread; one thread is faster and stable.
    """
    torch = pytest.importorskip("torch")
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)
