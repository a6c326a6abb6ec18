"""Fixtures of the ALD tests: one torch thread, and Ray started once for the session."""

from __future__ import annotations

import os
from collections.abc import Iterator

import pytest
import torch as th


@pytest.fixture(autouse=True)
def one_torch_thread() -> Iterator[None]:
    """On the shared 2-core machine two torch threads made a local ALD run 16x slower."""
    threads = th.get_num_threads()
    th.set_num_threads(1)
    yield
    th.set_num_threads(threads)


@pytest.fixture(scope="package")
def local_ray() -> Iterator[None]:
    """Ray on this machine with two CPUs, started once for these tests and shut down after them.

    Package scope, not session scope: a Ray cluster left running under the rest of the suite (its
    raylet and idle workers) was alive in the one run where a later test hung.

    Ray's workers run at niceness 15, which starves them for minutes on a busy shared machine; the
    tests ask for 0 (``RAY_worker_niceness``, what Ray's own job manager sets for its drivers).
    """
    ray = pytest.importorskip("ray")
    os.environ.setdefault("RAY_worker_niceness", "0")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield
    ray.shutdown()
