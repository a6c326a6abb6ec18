"""Active Neural Localization and its baselines (thesis §3.4) on :class:`~sb3_memory.envs.localization_maze.LocalizationMaze`.

- :mod:`~sb3_memory.localization.belief`: the exact Bayes filter over poses as a memory
  (:class:`~sb3_memory.localization.belief.BeliefFilterMemory`);
- :mod:`~sb3_memory.localization.baselines`: the episode loop of every method
  (:func:`~sb3_memory.localization.baselines.localize`), Markov Localization (random actions) and
  Active Markov Localization, vectorised over envs;
- :mod:`~sb3_memory.localization.active_markov`: generalized AML's entropy utility over action sequences;
- :mod:`~sb3_memory.localization.policy`: the Active Neural Localizer's policy over [belief, map]
  (:class:`~sb3_memory.localization.policy.ActiveNeuralLocalizationPolicy`) for MemoryPPO;
- :mod:`~sb3_memory.localization.perception`: the perceptual model, cosine similarity of features
  (one-hot depths in 2D, a CNN on first-person views), and the views of every pose;
- :mod:`~sb3_memory.localization.views`: localization from noisy first-person views with landmark walls.
"""
