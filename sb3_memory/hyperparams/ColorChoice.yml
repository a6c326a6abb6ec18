# ColorChoice (thesis 5.3): coloured absorbing goals in a room, one of them rewarding. Every episode
# ends at the first goal entered, so only meta-episodes can be learned (RL², 3 trials on one task).
# This few-minute setting is 2 goals in a 5x5 room with no penalty for the wrong one: in its budget
# the agent learns to walk into a goal in about half of the trials (chance between the 2); using
# the first trial's reward to pick the good goal later takes a larger n_timesteps. The thesis's
# setting is n_goals 3, room_size 7, bad_reward -1, trained with ERL² (n_exploit: 1).
policy: MultiInputGruPolicy
n_envs: 8
n_timesteps: 300000
n_steps: 300
batch_size: 1200
seq_len: 150
n_epochs: 4
learning_rate: 1.0e-3
ent_coef: 0.01
gamma: 0.99
policy_kwargs:
  lstm_hidden_size: 128
env_kwargs:
  n_goals: 2
  room_size: 5
  bad_reward: 0.0
meta_trials: 3
n_exploit: null
