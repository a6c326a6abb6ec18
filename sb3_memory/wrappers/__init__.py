"""Gymnasium wrappers: :class:`MetaEpisode` turns any task env into an RL² / ERL² meta-episode;
:class:`OdometryNoise` corrupts the position a Neural Map writes at;
:class:`EstimatedPosition` replaces it by a visual-odometry estimate."""

from sb3_memory.wrappers.estimated_position import EstimatedPosition
from sb3_memory.wrappers.meta_episode import MetaEpisode
from sb3_memory.wrappers.odometry_noise import OdometryNoise

__all__ = ["EstimatedPosition", "MetaEpisode", "OdometryNoise"]
