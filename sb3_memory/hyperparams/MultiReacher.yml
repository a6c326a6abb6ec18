# MultiReacher (thesis 5.3, N-Reacher; needs pip install "sb3-memory[mujoco]"): reach the one good
# target among visible ones with a two-joint arm. Every episode ends at the first target reached, so
# only meta-episodes can be learned (RL², 3 trials on one task). This few-minute setting is 2
# targets with no penalty for the wrong one: in its budget the arm learns to reach a target in
# about half of the trials (feed-forward PPO: under a tenth); choosing the good one from the first
# trial's reward takes a larger n_timesteps. The thesis's setting is n_targets 3, bad_reward -1,
# trained with ERL² (n_exploit: 1).
policy: MultiInputGruPolicy
n_envs: 8
n_timesteps: 300000
n_steps: 200
batch_size: 800
seq_len: 100
n_epochs: 4
learning_rate: 3.0e-4
ent_coef: 0.01
gamma: 0.99
policy_kwargs:
  lstm_hidden_size: 128
env_kwargs:
  n_targets: 2
  bad_reward: 0.0
meta_trials: 3
n_exploit: null
