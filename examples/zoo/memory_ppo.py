"""MemoryPPO hyperparameters for the RL Baselines3 Zoo (rl-zoo3), as a Python ``--conf-file``.

    python -m sb3_memory.zoo train --algo memory_ppo --env sb3_memory/CueRecall-v0 \
        --conf-file examples/zoo/memory_ppo.py

The zoo runs this file and reads ``hyperparams``: one entry per env id (``"default"`` for any other
env). The keys ``n_envs``, ``n_timesteps``, ``env_kwargs``, ``normalize``, ``env_wrapper`` and
``callback`` are the zoo's own; every other key is an argument of ``MemoryPPO``. A Python file
rather than YAML, because the zoo ``eval``'s a string ``policy_kwargs`` where this package's
classes are not defined; here ``policy_kwargs`` is a plain dict and may hold classes.
"""

import sb3_memory  # noqa: F401  (registers the sb3_memory/<Name>-v0 envs)

hyperparams = {
    # The settings of `make demo` (CueRecall: report a cue eight steps later).
    "sb3_memory/CueRecall-v0": dict(
        n_envs=8,
        n_timesteps=40_000,
        policy="MlpGruPolicy",
        n_steps=64,
        batch_size=256,
        n_epochs=4,
        learning_rate=1e-3,
        ent_coef=0.01,
        policy_kwargs=dict(lstm_hidden_size=64),
        # A Gated Transformer-XL instead of the GRU:
        # policy="MlpGTrXLPolicy",
        # policy_kwargs=dict(memory_kwargs=dict(d_model=64, n_layers=2, n_heads=2, mem_len=16)),
    ),
    # Any other env: an untuned starting point, MemoryPPO's defaults (those of RecurrentPPO) with a GRU.
    "default": dict(
        n_envs=8,
        n_timesteps=1_000_000,
        policy="MlpGruPolicy",
    ),
}
