"""Gymnasium registration of the package's envs, by entry-point strings: no env module is imported here.

``import sb3_memory`` calls :func:`register_envs`, so ``gym.make("sb3_memory/<Name>-v0")`` and
``gym.make("sb3_memory:sb3_memory/<Name>-v0")`` work after it; gymnasium imports the env's module on
the first ``gym.make`` of its id. A memory, a policy or MemoryPPO never loads an env this way.
"""

from __future__ import annotations

from gymnasium.envs.registration import register, registry

# id -> (entry point, registration options). Horizons are applied inside the envs (no TimeLimit),
# except GoalSearch: gym.make consumes max_episode_steps itself, so its registered env leaves the
# horizon to gymnasium's limit (100, or gym.make(..., max_episode_steps=500) for evaluation).
_ENVS: dict[str, tuple[str, dict[str, object]]] = {
    "CueRecall": ("sb3_memory.envs.cue_recall:CueRecall", {}),
    "GoalSearch": (
        "sb3_memory.envs.goal_search:GoalSearch",
        {"max_episode_steps": 100, "kwargs": {"max_episode_steps": None}},
    ),
    "IndicatorMaze": ("sb3_memory.envs.doom_mazes:IndicatorMaze", {}),
    "RepeatingMaze": ("sb3_memory.envs.doom_mazes:RepeatingMaze", {}),
    "MinotaurMaze": ("sb3_memory.envs.doom_mazes:MinotaurMaze", {}),
    "IMaze": ("sb3_memory.envs.imaze:IMaze", {}),
    "IMaze15": ("sb3_memory.envs.imaze:IMaze", {"kwargs": {"size": 15}}),
    "MetaFetch": ("sb3_memory.envs.meta_fetch:MetaFetch", {}),
    "Numpad": ("sb3_memory.envs.numpad:Numpad", {}),
    "MontyHall": ("sb3_memory.envs.monty_hall:MontyHall", {}),
    "ColorChoice": ("sb3_memory.envs.color_choice:ColorChoice", {}),
    "MultiReacher": ("sb3_memory.envs.multi_reacher:MultiReacher", {}),
    "LocalizationMaze": ("sb3_memory.envs.localization_maze:LocalizationMaze", {}),
}

#: Every registered id, ``"sb3_memory/<Name>-v0"``.
ENV_IDS = tuple(f"sb3_memory/{name}-v0" for name in _ENVS)


def register_envs() -> None:
    """Register every id of :data:`ENV_IDS` with gymnasium (ids already registered are left as they are)."""
    for name, (entry_point, options) in _ENVS.items():
        env_id = f"sb3_memory/{name}-v0"
        if env_id not in registry:
            register(id=env_id, entry_point=entry_point, **options)  # type: ignore[arg-type]
