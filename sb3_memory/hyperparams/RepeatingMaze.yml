# RepeatingMaze (thesis 2.5.2): reach the torch's tower as often as possible, remembering the first answer.
# A few-minute setting on 4x4-cell mazes; the thesis's mazes have 4 to 8 cells a side
# (env_kwargs: {maze_sizes: [4, 5, 6, 7, 8]}). Expect little at this budget: IndicatorMaze showed
# no learning at 300,000 steps; the thesis trains far longer, so raise n_timesteps.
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
env_kwargs:
  maze_sizes: [4]
