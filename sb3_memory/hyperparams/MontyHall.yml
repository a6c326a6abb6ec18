# MontyHall (thesis 5.3) as RL² meta-episodes of 4 one-step trials. Each episode is a single
# step with a blank observation, so only meta-episodes (meta_trials) can be learned: the agent sees
# its previous action and reward. This few-minute setting is a 3-door bandit (the good door pays 1,
# the others 0): the optimal meta-policy opens unexplored doors until it finds the good one
# (success 1/3, 2/3, 1, 1 per trial). The thesis's N-Monty-Hall is n_doors 10, good_reward 0.1,
# bad_reward -1, trained with ERL² (n_exploit: 1).
policy: MultiInputGruPolicy
n_envs: 8
n_timesteps: 30000
n_steps: 32
batch_size: 128
seq_len: 32
n_epochs: 4
learning_rate: 1.0e-3
ent_coef: 0.01
gamma: 0.99
policy_kwargs:
  lstm_hidden_size: 64
env_kwargs:
  n_doors: 3
  good_reward: 1.0
  bad_reward: 0.0
meta_trials: 4
n_exploit: null
