"""Learned global pose estimation, the Neural Graph Optimizer (thesis ch. 4).

- :mod:`~sb3_memory.slam.poses`: relative <-> global pose transforms (r2g, g2r) and meta-poses;
- :mod:`~sb3_memory.slam.mazes`, :mod:`~sb3_memory.slam.sim`: Prim's mazes, the accelerating agent,
  the 241-ray sensor and the first-person view, tours of the corners;
- :mod:`~sb3_memory.slam.data`: fixed test sets in a documented ``.npz`` schema, training data
  streamed from worker processes (``python -m sb3_memory.slam.data --help``);
- :mod:`~sb3_memory.slam.local`: :class:`~sb3_memory.slam.local.LocalPoseEstimator`;
- :mod:`~sb3_memory.slam.graph_optimizer`: :class:`~sb3_memory.slam.graph_optimizer.PoseAggregation`
  and :class:`~sb3_memory.slam.graph_optimizer.NeuralGraphOptimizer`;
- :mod:`~sb3_memory.slam.deepvo`: the DeepVO-style baseline;
- :mod:`~sb3_memory.slam.metrics`: global RMSE, % drift, error by step;
- :mod:`~sb3_memory.slam.train`: the staged, resumable trainer (``python -m sb3_memory.slam.train --help``).
"""
