"""sb3-memory: memory-based meta-reinforcement learning for Stable-Baselines3."""

from sb3_memory import envs  # registers the environments
from sb3_memory.evaluation import evaluate_meta
from sb3_memory.memory import EgoNeuralMapMemory, GRUMemory, GTrXLMemory, LSTMMemory, Memory, NeuralMapMemory
from sb3_memory.policies import (
    CnnGruPolicy,
    CnnGTrXLPolicy,
    CnnLstmPolicy,
    EgoNeuralMapPolicy,
    MemoryActorCriticPolicy,
    MemoryStates,
    MlpGruPolicy,
    MlpGTrXLPolicy,
    MlpLstmPolicy,
    MultiInputGruPolicy,
    MultiInputGTrXLPolicy,
    MultiInputLstmPolicy,
    NeuralMapPolicy,
)
from sb3_memory.ppo import MemoryPPO
from sb3_memory.tasks import HighwayTasks, MetaWorldTasks, TaskDistribution, TaskEnvTasks
from sb3_memory.wrappers import MetaEpisode, OdometryNoise

__version__ = "0.1.0"

__all__ = [
    "CnnGTrXLPolicy",
    "CnnGruPolicy",
    "CnnLstmPolicy",
    "EgoNeuralMapMemory",
    "EgoNeuralMapPolicy",
    "GRUMemory",
    "GTrXLMemory",
    "HighwayTasks",
    "LSTMMemory",
    "Memory",
    "MemoryActorCriticPolicy",
    "MemoryPPO",
    "MemoryStates",
    "MetaEpisode",
    "MetaWorldTasks",
    "MlpGTrXLPolicy",
    "MlpGruPolicy",
    "MlpLstmPolicy",
    "MultiInputGTrXLPolicy",
    "MultiInputGruPolicy",
    "MultiInputLstmPolicy",
    "NeuralMapMemory",
    "NeuralMapPolicy",
    "OdometryNoise",
    "TaskDistribution",
    "TaskEnvTasks",
    "__version__",
    "envs",
    "evaluate_meta",
]
