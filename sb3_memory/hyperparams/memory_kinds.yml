# The policy_kwargs of each memory kind: what a run gets when no file sets policy_kwargs, or when
# its policy has another memory kind than the policy the shipped file's policy_kwargs were written
# for (sb3-memory train --env CartPole-v1 --policy MlpGTrXLPolicy, say). A policy's kind is the
# entry that lists its memory class (MemoryPPO.policy_aliases[name].memory_class), or else the
# nearest base class of it. The recurrent policies take sb3-contrib's options; the others take
# their memory's options in memory_kwargs.
recurrent:
  memories: [LSTMMemory, GRUMemory]
  policy_kwargs:
    lstm_hidden_size: 64
# The transformer of benchmarks/gtrxl_sample_efficiency.py: 2 blocks of 4 heads x 16, a 64-step memory.
gtrxl:
  memories: [GTrXLMemory]
  policy_kwargs:
    memory_kwargs: {d_model: 64, n_layers: 2, n_heads: 4, head_dim: 16, mlp_dim: 128, mem_len: 64}
# The maps of benchmarks/neural_map_goal_search.py, read by a critic that shares the actor's map;
# the map's size follows the env's position space. These policies need Dict observations with the
# position signals (env_kwargs: {position_signals: true}).
ego_neural_map:
  memories: [EgoNeuralMapMemory]
  policy_kwargs: &neural_map
    memory_kwargs: {channels: 16, state_dim: 64, read_channels: 16, write: gru}
    enable_critic_memory: false
    shared_memory: true
neural_map:
  memories: [NeuralMapMemory]
  policy_kwargs: *neural_map
