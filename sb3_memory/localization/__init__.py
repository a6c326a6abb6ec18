"""Active Neural Localization and its baselines (thesis §3.4) on :class:`~sb3_memory.envs.localization_maze.LocalizationMaze`.

- :mod:`~sb3_memory.localization.belief`: the exact Bayes filter over poses as a memory
  (:class:`~sb3_memory.localization.belief.BeliefFilterMemory`);
- :mod:`~sb3_memory.localization.baselines`: Markov Localization (random actions), vectorised over envs;
- :mod:`~sb3_memory.localization.policy`: the Active Neural Localizer's policy over [belief, map]
  (:class:`~sb3_memory.localization.policy.ActiveNeuralLocalizationPolicy`) for MemoryPPO.
"""
