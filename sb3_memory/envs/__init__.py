"""Gymnasium environments of the thesis, registered as ``sb3_memory/<Name>-v0`` on ``import sb3_memory``.

Every env is seeded from ``reset(seed=...)``, exposes its hidden task (:mod:`sb3_memory.envs.base`),
has a held-out ``split="test"`` where the thesis has one, and puts the metrics of the thesis's
tables into ``info``, with ``info["is_success"]`` (SB3's key: the episode has succeeded at some
step so far) beside each env's own ``info["success"]``. ``MultiReacher`` needs the ``mujoco`` extra
(imported when one is built).

The registration (:mod:`sb3_memory.registration`) names entry points as strings, and the classes
below load on first use, so importing this package (or :mod:`sb3_memory.envs.base`) reads no env module.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from sb3_memory._lazy import lazy_exports
from sb3_memory.registration import ENV_IDS

if TYPE_CHECKING:
    from sb3_memory.envs.color_choice import ColorChoice, ColorChoiceTask
    from sb3_memory.envs.cue_recall import CueRecall
    from sb3_memory.envs.doom_mazes import DoomMazeTask, IndicatorMaze, MinotaurMaze, RepeatingMaze
    from sb3_memory.envs.goal_search import GoalSearch, GoalSearchTask
    from sb3_memory.envs.imaze import IMaze
    from sb3_memory.envs.localization_maze import LocalizationMaze
    from sb3_memory.envs.meta_fetch import MetaFetch, MetaFetchTask
    from sb3_memory.envs.monty_hall import MontyHall
    from sb3_memory.envs.multi_reacher import MultiReacher, MultiReacherTask
    from sb3_memory.envs.numpad import Numpad

# Public name -> the module it is imported from on first use.
_EXPORTS = {
    "ColorChoice": "sb3_memory.envs.color_choice",
    "ColorChoiceTask": "sb3_memory.envs.color_choice",
    "CueRecall": "sb3_memory.envs.cue_recall",
    "DoomMazeTask": "sb3_memory.envs.doom_mazes",
    "IndicatorMaze": "sb3_memory.envs.doom_mazes",
    "MinotaurMaze": "sb3_memory.envs.doom_mazes",
    "RepeatingMaze": "sb3_memory.envs.doom_mazes",
    "GoalSearch": "sb3_memory.envs.goal_search",
    "GoalSearchTask": "sb3_memory.envs.goal_search",
    "IMaze": "sb3_memory.envs.imaze",
    "LocalizationMaze": "sb3_memory.envs.localization_maze",
    "MetaFetch": "sb3_memory.envs.meta_fetch",
    "MetaFetchTask": "sb3_memory.envs.meta_fetch",
    "MontyHall": "sb3_memory.envs.monty_hall",
    "MultiReacher": "sb3_memory.envs.multi_reacher",
    "MultiReacherTask": "sb3_memory.envs.multi_reacher",
    "Numpad": "sb3_memory.envs.numpad",
}
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)

__all__ = [
    "ENV_IDS",
    "ColorChoice",
    "ColorChoiceTask",
    "CueRecall",
    "DoomMazeTask",
    "GoalSearch",
    "GoalSearchTask",
    "IMaze",
    "IndicatorMaze",
    "LocalizationMaze",
    "MetaFetch",
    "MetaFetchTask",
    "MinotaurMaze",
    "MontyHall",
    "MultiReacher",
    "MultiReacherTask",
    "Numpad",
    "RepeatingMaze",
]
