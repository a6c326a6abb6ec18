# highway-env ids (highway-fast-v0, ...; needs pip install "sb3-memory[highway]"): RL² meta-episodes
# of 3 trials whose hidden task is the other drivers' behaviour, the traffic density and the lanes
# (HighwayTasks). highway-env steps slowly (tens to hundreds of steps/s), hence the small budget.
# env_kwargs go to gym.make (e.g. config: {duration: 20}).
policy: MultiInputGruPolicy
n_envs: 4
n_timesteps: 10000
n_steps: 128
batch_size: 256
seq_len: 64
n_epochs: 4
learning_rate: 3.0e-4
ent_coef: 0.01
gamma: 0.9
policy_kwargs:
  lstm_hidden_size: 64
env_kwargs: {}
meta_trials: 3
n_exploit: null
