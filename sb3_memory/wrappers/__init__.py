"""Gymnasium wrappers: :class:`MetaEpisode` turns any task env into an RL² / ERL² meta-episode;
:class:`OdometryNoise` corrupts the position a Neural Map writes at."""

from sb3_memory.wrappers.meta_episode import MetaEpisode
from sb3_memory.wrappers.odometry_noise import OdometryNoise

__all__ = ["MetaEpisode", "OdometryNoise"]
