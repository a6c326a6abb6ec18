"""Memory modules on one protocol (:mod:`sb3_memory.memory.base`)."""

from sb3_memory.memory.base import Memory, State
from sb3_memory.memory.gru import GRUMemory
from sb3_memory.memory.gtrxl import GTrXLMemory
from sb3_memory.memory.lstm import LSTMMemory, LSTMState
from sb3_memory.memory.neural_map import EgoNeuralMapMemory, NeuralMapMemory

__all__ = ["EgoNeuralMapMemory", "GRUMemory", "GTrXLMemory", "LSTMMemory", "LSTMState", "Memory", "NeuralMapMemory", "State"]
