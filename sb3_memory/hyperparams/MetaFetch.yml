# MetaFetch (thesis 7.5.2): discover a hidden fetch order of identical objects, then repeat it.
# Horizon 300 steps.
policy: MlpGruPolicy
n_envs: 8
n_timesteps: 300000
n_steps: 256
batch_size: 512
seq_len: 64
n_epochs: 4
learning_rate: 3.0e-4
ent_coef: 0.01
gamma: 0.99
policy_kwargs:
  lstm_hidden_size: 128
env_kwargs: {}
