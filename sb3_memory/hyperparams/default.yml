# Defaults under every env's own file, and the whole setting of ids without one (CartPole-v1, ...).
# Keys: MemoryPPO's arguments, plus policy, n_envs, n_timesteps, env_kwargs, meta_trials and
# n_exploit (sb3_memory/hyperparams/__init__.py says what each one does). No policy_kwargs: those
# of the policy's memory kind come from memory_kinds.yml.
policy: MlpGruPolicy
n_envs: 8
n_timesteps: 100000
n_steps: 128
batch_size: 256
seq_len: 64
n_epochs: 4
learning_rate: 3.0e-4
ent_coef: 0.0
gamma: 0.99
env_kwargs: {}
meta_trials: null
n_exploit: null
