# Meta-World ids: metaworld/<env> is ML1 of that env (metaworld/reach-v3), metaworld/ML10 and
# metaworld/ML45 the multi-env benchmarks (needs pip install "sb3-memory[metaworld]"). RL²
# meta-episodes of 4 trials of 100 steps (Meta-World's horizon is 500), as the rl2_metaworld table
# runs them; that table's default budget is 1,500,000 steps, about 35 minutes a seed on 2 CPU cores.
# Meta-World's trials never end early, so a BPTT chunk of one trial's length would start at every
# trial boundary and no gradient would cross one (RL² could not learn to adapt): every rollout and
# every chunk is one whole meta-episode (n_steps = seq_len = meta_trials x max_episode_steps).
# env_kwargs go to MetaWorldTasks (seed, max_episode_steps).
policy: MultiInputGruPolicy
n_envs: 8
n_timesteps: 100000
n_steps: 400
batch_size: 800
seq_len: 400
n_epochs: 5
learning_rate: 3.0e-4
ent_coef: 0.0
gamma: 0.99
policy_kwargs:
  lstm_hidden_size: 128
env_kwargs:
  max_episode_steps: 100
meta_trials: 4
n_exploit: null
