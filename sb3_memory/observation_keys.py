"""Observation keys and conventions shared by the envs, the memories and the policies.

This module sits below all three layers (it imports nothing of the package), so that a memory that
reads the agent's position knows the key without importing any env.
"""

from __future__ import annotations

import numpy as np

#: The env's own observation inside a Dict observation that also carries position signals.
OBSERVATION_KEY = "observation"
#: The agent's ``(row, col)`` cell, read by the allocentric Neural Map as its write address.
POSITION_KEY = "position"
#: The agent's heading (0 north, 1 east, 2 south, 3 west), one-hot.
HEADING_KEY = "heading"
#: The agent's motion since the last step, read by the ego-centric Neural Map.
EGO_MOTION_KEY = "ego_motion"
#: Every position signal; the features extractor of a map policy leaves them out.
POSITION_SIGNAL_KEYS = (POSITION_KEY, HEADING_KEY, EGO_MOTION_KEY)

#: Row and column steps of the four headings (north, east, south, west).
HEADING_STEPS = np.array([[-1, 0], [0, 1], [1, 0], [0, -1]], dtype=np.int64)
