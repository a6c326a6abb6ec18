"""Time-major rollouts of LocalizationMaze envs for the filter's tests, with the env's own beliefs."""

from __future__ import annotations

import numpy as np
import torch as th

from sb3_memory.envs.localization_maze import LocalizationMaze


def rollout(
    n_envs: int, n_steps: int, *, maze_size: int = 7, episode_length: int = 6, seed: int = 0
) -> tuple[dict[str, th.Tensor], th.Tensor, np.ndarray, np.ndarray]:
    """Random actions in ``n_envs`` envs; an env that ends is reset, so episodes start inside the rollout.

    :return: the observations seen at each step ``{key: [T, B, ...]}``, the episode starts ``[T, B]``
        (1 where the observation is a reset's), the env's belief after each observation
        ``[T, B, 4, M, M]`` and the true poses ``[T, B, 3]``.
    """
    envs = [LocalizationMaze(maze_size, episode_length=episode_length) for _ in range(n_envs)]
    rng = np.random.default_rng(seed)
    current = [env.reset(seed=seed + i)[0] for i, env in enumerate(envs)]
    starts = np.ones(n_envs)
    obs: dict[str, list[np.ndarray]] = {key: [] for key in current[0]}
    episode_starts, beliefs, poses = [], [], []
    for _ in range(n_steps):
        for key in obs:
            obs[key].append(np.stack([o[key] for o in current]))
        episode_starts.append(starts.copy())
        beliefs.append(np.stack([env._belief for env in envs]))
        poses.append(np.stack([env._pose for env in envs]))
        for i, env in enumerate(envs):
            current[i], _, terminated, truncated, _ = env.step(int(rng.integers(3)))
            starts[i] = float(terminated or truncated)
            if starts[i]:
                current[i], _ = env.reset()
    tensors = {key: th.as_tensor(np.stack(values)) for key, values in obs.items()}
    return tensors, th.as_tensor(np.stack(episode_starts), dtype=th.float32), np.stack(beliefs), np.stack(poses)
