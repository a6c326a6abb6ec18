# CueRecall: report, 8 steps later, the cue shown at the first step. Optimal return 1.0; a policy
# without memory stays at chance, 0.5. Solved in about 10 s of training on 2 CPU cores.
policy: MlpGruPolicy
n_envs: 8
n_timesteps: 40000
n_steps: 64
batch_size: 256
seq_len: 64
n_epochs: 4
learning_rate: 1.0e-3
ent_coef: 0.01
gamma: 0.99
policy_kwargs:
  lstm_hidden_size: 64
env_kwargs:
  n_cues: 2
  delay: 8
