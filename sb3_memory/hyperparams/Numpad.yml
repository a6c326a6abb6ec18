# Numpad (thesis 6.3.1): find and repeat a hidden sequence of pads on a 3x3 pad by pushing a
# sphere (continuous actions). Horizon 500 steps. Expect little at this budget: the training return
# stayed flat at 300,000 steps; raise n_timesteps.
policy: MlpGruPolicy
n_envs: 8
n_timesteps: 300000
n_steps: 256
batch_size: 512
seq_len: 64
n_epochs: 4
learning_rate: 3.0e-4
ent_coef: 0.0
gamma: 0.99
policy_kwargs:
  lstm_hidden_size: 128
env_kwargs: {}
