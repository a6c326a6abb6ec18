# IMaze 9x9 (thesis 7.5.1): read the indicator at the top, walk down the corridor, enter the
# matching bottom corner. Horizon 150 steps.
policy: MlpGruPolicy
n_envs: 8
n_timesteps: 300000
n_steps: 128
batch_size: 512
seq_len: 64
n_epochs: 4
learning_rate: 3.0e-4
ent_coef: 0.01
gamma: 0.99
policy_kwargs:
  lstm_hidden_size: 128
env_kwargs: {}
