"""CEMRL: Concurrent Episodic Meta-RL (thesis ch. 5).

:class:`CEMRL` (the algorithm, A2C), :class:`ConcurrentMetaEpisodes` (the lockstep runner),
the communication memories :class:`MetaLSTM` and :class:`CentralLSTM`, reward sharing and
divergence losses.
"""

from sb3_memory.cemrl.cemrl import CEMRL, GeometricSchedule
from sb3_memory.cemrl.central_lstm import CentralLSTM
from sb3_memory.cemrl.divergence import derangement, jensen_shannon, symmetric_kl
from sb3_memory.cemrl.meta_lstm import MetaLSTM
from sb3_memory.cemrl.policy import CEMRLPolicy
from sb3_memory.cemrl.reward_sharing import REWARD_SCHEMES, shared_return
from sb3_memory.cemrl.runner import ConcurrentMetaEpisodes, Rollout

__all__ = [
    "CEMRL",
    "REWARD_SCHEMES",
    "CEMRLPolicy",
    "CentralLSTM",
    "ConcurrentMetaEpisodes",
    "GeometricSchedule",
    "MetaLSTM",
    "Rollout",
    "derangement",
    "jensen_shannon",
    "shared_return",
    "symmetric_kl",
]
