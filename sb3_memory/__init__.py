"""sb3-memory: memory-based meta-reinforcement learning for Stable-Baselines3.

Importing the package registers its envs with gymnasium (``gym.make("sb3_memory/<Name>-v0")``) by
entry-point strings, and its public names load on first use (PEP 562): ``import sb3_memory.memory``
reads no env, task or wrapper module, and ``from sb3_memory import MemoryPPO`` imports what
MemoryPPO needs.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from sb3_memory._lazy import lazy_exports
from sb3_memory.registration import register_envs

if TYPE_CHECKING:
    from sb3_memory import envs
    from sb3_memory.cemrl import CEMRL
    from sb3_memory.distill import ActorLearnerDistillation
    from sb3_memory.evaluation import evaluate_meta
    from sb3_memory.localization.active_markov import ActiveMarkovSettings
    from sb3_memory.localization.baselines import active_markov_localization, markov_localization
    from sb3_memory.localization.belief import BeliefFilterMemory
    from sb3_memory.localization.perception import CosineLikelihood
    from sb3_memory.localization.policy import ActiveNeuralLocalizationPolicy
    from sb3_memory.memory import EgoNeuralMapMemory, GRUMemory, GTrXLMemory, LSTMMemory, Memory, NeuralMapMemory
    from sb3_memory.planning.agent import PlanningNeuralMapPolicy
    from sb3_memory.planning.data import MazeDataset
    from sb3_memory.planning.models import GPPN, VIN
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
    from sb3_memory.slam.data import TrajectorySet
    from sb3_memory.slam.deepvo import DeepVO
    from sb3_memory.slam.graph_optimizer import NeuralGraphOptimizer
    from sb3_memory.slam.local import LocalPoseEstimator
    from sb3_memory.tasks import HighwayTasks, MetaWorldTasks, SeedTasks, TaskDistribution, TaskEnvTasks
    from sb3_memory.wrappers import MetaEpisode, OdometryNoise

__version__ = "0.1.0"

register_envs()

# Module -> the public names imported from it on first use.
_NAMES_BY_MODULE = {
    "sb3_memory.cemrl": ("CEMRL",),
    "sb3_memory.distill": ("ActorLearnerDistillation",),
    "sb3_memory.evaluation": ("evaluate_meta",),
    "sb3_memory.memory": ("EgoNeuralMapMemory", "GRUMemory", "GTrXLMemory", "LSTMMemory", "Memory", "NeuralMapMemory"),
    "sb3_memory.policies": (
        "CnnGTrXLPolicy",
        "CnnGruPolicy",
        "CnnLstmPolicy",
        "EgoNeuralMapPolicy",
        "MemoryActorCriticPolicy",
        "MemoryStates",
        "MlpGTrXLPolicy",
        "MlpGruPolicy",
        "MlpLstmPolicy",
        "MultiInputGTrXLPolicy",
        "MultiInputGruPolicy",
        "MultiInputLstmPolicy",
        "NeuralMapPolicy",
    ),
    "sb3_memory.localization.active_markov": ("ActiveMarkovSettings",),
    "sb3_memory.localization.baselines": ("active_markov_localization", "markov_localization"),
    "sb3_memory.localization.belief": ("BeliefFilterMemory",),
    "sb3_memory.localization.perception": ("CosineLikelihood",),
    "sb3_memory.localization.policy": ("ActiveNeuralLocalizationPolicy",),
    "sb3_memory.planning.agent": ("PlanningNeuralMapPolicy",),
    "sb3_memory.planning.data": ("MazeDataset",),
    "sb3_memory.planning.models": ("GPPN", "VIN"),
    "sb3_memory.slam.data": ("TrajectorySet",),
    "sb3_memory.slam.deepvo": ("DeepVO",),
    "sb3_memory.slam.graph_optimizer": ("NeuralGraphOptimizer",),
    "sb3_memory.slam.local": ("LocalPoseEstimator",),
    "sb3_memory.ppo": ("MemoryPPO",),
    "sb3_memory.tasks": ("HighwayTasks", "MetaWorldTasks", "SeedTasks", "TaskDistribution", "TaskEnvTasks"),
    "sb3_memory.wrappers": ("MetaEpisode", "OdometryNoise"),
}
_EXPORTS = {"envs": "sb3_memory.envs"} | {name: module for module, names in _NAMES_BY_MODULE.items() for name in names}
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)

__all__ = [
    "CEMRL",
    "GPPN",
    "VIN",
    "ActiveMarkovSettings",
    "ActiveNeuralLocalizationPolicy",
    "ActorLearnerDistillation",
    "BeliefFilterMemory",
    "CnnGTrXLPolicy",
    "CnnGruPolicy",
    "CnnLstmPolicy",
    "CosineLikelihood",
    "DeepVO",
    "EgoNeuralMapMemory",
    "EgoNeuralMapPolicy",
    "GRUMemory",
    "GTrXLMemory",
    "HighwayTasks",
    "LSTMMemory",
    "LocalPoseEstimator",
    "MazeDataset",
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
    "NeuralGraphOptimizer",
    "NeuralMapMemory",
    "NeuralMapPolicy",
    "OdometryNoise",
    "PlanningNeuralMapPolicy",
    "SeedTasks",
    "TaskDistribution",
    "TaskEnvTasks",
    "TrajectorySet",
    "__version__",
    "active_markov_localization",
    "envs",
    "evaluate_meta",
    "markov_localization",
]
