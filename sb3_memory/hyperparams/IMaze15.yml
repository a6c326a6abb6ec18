# IMaze 15x15 (thesis 7.5.1): the I-Maze with a longer corridor (horizon 350 steps), so the
# indicator must be remembered for longer.
policy: MlpGruPolicy
n_envs: 8
n_timesteps: 500000
n_steps: 256
batch_size: 512
seq_len: 128
n_epochs: 4
learning_rate: 3.0e-4
ent_coef: 0.01
gamma: 0.99
policy_kwargs:
  lstm_hidden_size: 128
env_kwargs: {}
