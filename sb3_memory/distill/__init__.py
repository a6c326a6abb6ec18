"""Actor-Learner Distillation (thesis ch. 7): on one machine, and on Ray (the ``ray`` extra)."""

from sb3_memory.distill.ald import ActorLearnerDistillation

__all__ = ["ActorLearnerDistillation"]
