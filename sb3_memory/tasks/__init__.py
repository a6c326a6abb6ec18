"""Task distributions: the hidden tasks a meta-episode samples and holds fixed across its trials.

* :class:`TaskDistribution` — the protocol (``sample(rng)``, ``set(env, task)``, train/test splits);
* :class:`TaskEnvTasks` — the families of the built-in envs (any :class:`~sb3_memory.envs.base.TaskEnv`);
* :class:`SeedTasks` — any other env: the task is the seed of its reset;
* :class:`MetaWorldTasks` — Meta-World ML1 / ML10 / ML45 (extra ``metaworld``);
* :class:`HighwayTasks` — highway-env with hidden driver behaviour, density and lanes (extra ``highway``).

:mod:`sb3_memory.tasks.success` computes the success of an episode (``info["is_success"]``) from
per-step signals. The optional libraries are imported only when a Meta-World or highway-env
distribution is built.
"""

from sb3_memory.tasks.base import TaskDistribution
from sb3_memory.tasks.builtin import TaskEnvTasks
from sb3_memory.tasks.highway import HighwayTask, HighwayTasks, driver_class
from sb3_memory.tasks.metaworld import MetaWorldEnv, MetaWorldTasks
from sb3_memory.tasks.seed import SeedTasks
from sb3_memory.tasks.success import EpisodeSuccess, SuccessInfo

__all__ = [
    "EpisodeSuccess",
    "HighwayTask",
    "HighwayTasks",
    "MetaWorldEnv",
    "MetaWorldTasks",
    "SeedTasks",
    "SuccessInfo",
    "TaskDistribution",
    "TaskEnvTasks",
    "driver_class",
]
