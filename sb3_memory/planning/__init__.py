"""Differentiable planning (thesis §3.2-3.3): maze datasets, VIN and GPPN, a supervised trainer.

- :mod:`~sb3_memory.planning.data`: maze datasets in a documented ``.npz`` schema
  (``python -m sb3_memory.planning.data --help``);
- :mod:`~sb3_memory.planning.kernels`, :mod:`~sb3_memory.planning.mazes`,
  :mod:`~sb3_memory.planning.solver`: the transition kernels, maze generators and shortest paths;
- :mod:`~sb3_memory.planning.models`: :class:`~sb3_memory.planning.models.VIN` and
  :class:`~sb3_memory.planning.models.GPPN` over any feature map and goal map;
- :mod:`~sb3_memory.planning.metrics`: %Opt and %Suc of a predicted policy;
- :mod:`~sb3_memory.planning.train`: the resumable trainer
  (``python -m sb3_memory.planning.train --help``);
- :mod:`~sb3_memory.planning.first_person`: planning from the ray-cast first-person views of every
  pose, the maze design predicted on the way (thesis Table 3.8);
- :mod:`~sb3_memory.planning.agent`: a GPPN head over a Neural Map inside a MemoryPPO policy
  (``PlanningNeuralMapPolicy``, registered when the module is imported).
"""
