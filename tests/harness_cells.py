"""Train functions for ``tests/test_harness.py`` that learn nothing.

They live at module level in a module of their own, so that the worker processes the harness spawns
can import them (tests/ is on the parent's ``sys.path``, which spawned children inherit).
"""

from __future__ import annotations

import os
from typing import Any


def double_seed(cell: Any, config: dict[str, Any]) -> dict[str, Any]:
    """Metrics a test can check: twice the seed (plus the config's ``offset``) and the process that ran it."""
    return {"value": cell.seed * 2 + config.get("offset", 0), "pid": os.getpid()}
