# GoalSearch (thesis 2.5.1): find the goal whose colour the indicator at the start names.
# A few-minute setting on the smallest mazes; the thesis trains on maze_sizes [7, 9, 11, 13, 15].
# Expect little at this budget: at 300,000 (and 500,000) steps the agent still entered the right
# and the wrong goal about equally often; the thesis trains far longer, so raise n_timesteps.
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
env_kwargs:
  maze_sizes: [7]
