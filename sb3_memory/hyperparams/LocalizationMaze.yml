# LocalizationMaze 7x7 (thesis 3.4, Table 3.9): find the start pose in a known Kruskal maze from the
# depth in front, in 15 steps; the reward is the belief at the true pose. A GRU over the depth, the
# map and the last action (the Active Neural Localizer's belief filter is sb3_memory.localization).
policy: MultiInputGruPolicy
n_envs: 8
n_timesteps: 200000
n_steps: 60
batch_size: 240
seq_len: 30
n_epochs: 4
learning_rate: 3.0e-4
ent_coef: 0.01
gamma: 0.99
policy_kwargs:
  lstm_hidden_size: 128
env_kwargs:
  maze_size: 7
