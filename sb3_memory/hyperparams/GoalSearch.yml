# GoalSearch (thesis 2.5.1): find the goal whose colour the indicator at the start names.
# The smallest mazes only (the thesis trains on maze_sizes [7, 9, 11, 13, 15]) and the LSTM
# baseline's setting of benchmarks/neural_map_goal_search.py, which learns here: at 1.5M steps
# its 5 seeds solve 44-82% of held-out size-7 mazes at horizon 500 (random actions: 45.5%); see
# benchmarks/results/neural_map_goal_search.md. seq_len 128 covers a whole 100-step episode, so
# the gradient reaches the steps that saw the indicator. At 300,000 steps nothing is learned yet,
# and on all sizes one seed had learned nothing by 1.5M steps.
policy: MultiInputLstmPolicy
n_envs: 16
n_timesteps: 1500000
n_steps: 128
batch_size: 512
seq_len: 128
n_epochs: 4
learning_rate: 5.0e-4
ent_coef: 0.01
gamma: 0.99
policy_kwargs:
  lstm_hidden_size: 128
  enable_critic_lstm: false
  shared_lstm: true
env_kwargs:
  maze_sizes: [7]
  position_signals: true
