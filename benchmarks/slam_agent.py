"""A Neural Map agent fed visual-odometry positions, against oracle and drifting positions (issue 19, item 4).

Table ``slam_agent`` (raw results in ``results/raw/slam_agent/``). One suite maze task where the
Neural Map's write address is its only position input: the small I-Maze of
``tests/test_learning.py`` (``IMaze(size=5, horizon=20, start_heading=1)``, a memoryless policy at
most 0.5, a Neural Map learns it in 48,000 steps at some seeds). Every cell trains ``MemoryPPO``
with ``NeuralMapPolicy`` on one *position input*:

* ``oracle``: the env's own ``(row, col)``;
* ``OdometryNoise sigma = 0.01`` (the thesis's §2.5.4) and ``sigma = 0.1``: a Gaussian random-walk drift;
* ``estimated``: :class:`~sb3_memory.wrappers.EstimatedPosition`, the position integrated from a Local
  Pose Estimation model's frame-to-frame motion of the 241-ray sensor (thesis §4.2.1), trained first
  on the same maze (:func:`~sb3_memory.wrappers.estimated_position.fit_local_estimator`, random-action
  frame pairs, fresh block colours per episode) and saved beside the raw runs;

then plays ``eval_episodes`` episodes with sampled actions (the wrapper on, as in training) and records
each episode's success and, per step, the distance between the observed and the true position and
whether their floors differ (``cell_off_rate``: the cells the Neural Map wrote before commit 91f95fa; it
now maps a position to the cell whose centre it names, ``floor(p + 1/2)``, so this share overstates the
wrong writes of the runs since then). A ``drift``
record measures the same two errors by step, over ``drift_steps`` steps of random, mostly forward
actions, for the estimate and both sigmas (the agents' own episodes are short: about 7 steps).

Run (from the repository root)::

    python benchmarks/slam_agent.py            # default: 6 seeds x 4 inputs, ~40 minutes on one shared core
    python benchmarks/slam_agent.py --quick    # a few minutes
    python benchmarks/regenerate.py --tables slam_agent

A rerun skips what is recorded with the same config (see :mod:`harness`); the estimator is trained
once per config and reused from its file.
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from common import RAW, append_record, machine, new_results_file, source, utc_now, versions
from harness import Cell, grid, memory_ppo, run_grid

TABLE = "slam_agent"
ROOT = Path(__file__).resolve().parent.parent
ENV_ID = "sb3_memory/IMaze-v0"
#: Position input -> OdometryNoise sigma (None: no noise; "estimated": the EstimatedPosition wrapper).
INPUTS: dict[str, float | str | None] = {
    "oracle": None,
    "OdometryNoise sigma = 0.01": 0.01,
    "OdometryNoise sigma = 0.1": 0.1,
    "estimated": "estimated",
}
POLICY = "NeuralMapPolicy"
POLICY_KWARGS = dict(memory_kwargs=dict(channels=16, state_dim=32, read_channels=8), net_arch=[64])


@dataclasses.dataclass(frozen=True)
class Config:
    """The settings every cell shares (the table header prints them)."""

    size: int = 5
    horizon: int = 20
    start_heading: int = 1
    n_envs: int = 8
    n_steps: int = 64
    batch_size: int = 256
    seq_len: int = 32
    n_epochs: int = 4
    learning_rate: float = 1e-3
    ent_coef: float = 0.01
    eval_episodes: int = 200
    # The estimator and the sensor.
    jitter: float = 0.05
    heading_jitter: float = 0.05
    estimator_pairs: int = 20_000
    estimator_epochs: int = 30
    estimator_seed: int = 0
    drift_episodes: int = 200
    drift_steps: int = 20
    device: str = "cpu"
    # How the Neural Map maps a position to a cell: "centre" (a position names its cell's centre, since
    # commit 91f95fa); the first runs, with psi flooring the position itself, put most noisy writes in a
    # neighbouring cell. A new value is a new config, so the grid runs again under it.
    position_cells: str = "centre"


def env_kwargs(settings: Config) -> dict[str, Any]:
    return dict(size=settings.size, horizon=settings.horizon, start_heading=settings.start_heading, position_signals=True)


def estimator_path(out: Path, config: dict[str, Any]) -> Path:
    """Where the estimator of this config lives (its settings hashed into the name)."""
    keys = (
        "size",
        "horizon",
        "start_heading",
        "jitter",
        "heading_jitter",
        "estimator_pairs",
        "estimator_epochs",
        "estimator_seed",
    )
    digest = hashlib.blake2b(json.dumps({k: config[k] for k in keys}, sort_keys=True).encode(), digest_size=6).hexdigest()
    return out / f"estimator_{digest}.pt"


def _motion_errors(model: Any, pairs: dict[str, Any]) -> dict[str, Any]:
    """Mean |error| of ``(dx, dy, dtheta)`` on held-out pairs, overall and per kind of grid motion."""
    import numpy as np
    import torch

    with torch.no_grad():
        delta, _ = model(torch.as_tensor(pairs["previous"]), torch.as_tensor(pairs["current"]))
    error = np.abs(delta.numpy() - pairs["relative"])
    moved, turned = np.round(pairs["relative"][:, 0]), np.round(pairs["relative"][:, 2] / (np.pi / 2))
    kinds = {"still": (moved == 0) & (turned == 0), "forward": moved == 1, "turn": turned != 0}
    result = {"all": error.mean(axis=0).tolist(), "pairs": len(error)}
    result.update({name: error[mask].mean(axis=0).tolist() for name, mask in kinds.items() if mask.any()})
    return result


def train_estimator(settings: Config, path: Path) -> dict[str, Any]:
    """Fit the local pose estimator on random-action frame pairs of the task's maze; save it to ``path``."""
    import torch

    from sb3_memory.envs import IMaze
    from sb3_memory.wrappers.estimated_position import fit_local_estimator, sensor_pairs

    start = time.perf_counter()
    sensor = dict(jitter=settings.jitter, heading_jitter=settings.heading_jitter)
    pairs = sensor_pairs(IMaze(**env_kwargs(settings)), settings.estimator_pairs, seed=settings.estimator_seed, **sensor)
    model, losses = fit_local_estimator(pairs, epochs=settings.estimator_epochs, seed=settings.estimator_seed)
    held_out = sensor_pairs(IMaze(**env_kwargs(settings)), 4_000, seed=10_000 + settings.estimator_seed, **sensor)
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.save(model.state_dict(), path)
    return {"losses": losses, "held_out_abs_error": _motion_errors(model, held_out), "seconds": time.perf_counter() - start}


def load_estimator(path: Path) -> Any:
    import torch

    from sb3_memory.slam.local import LocalPoseEstimator

    model = LocalPoseEstimator((241, 4), use_actions=False)
    model.load_state_dict(torch.load(path, weights_only=True))
    return model.eval()


def make_env(settings: Config, position_input: str, estimator_file: str) -> Any:
    """The task env with the position input of ``position_input`` (a key of :data:`INPUTS`)."""
    from sb3_memory.envs import IMaze
    from sb3_memory.wrappers import EstimatedPosition, OdometryNoise

    env = IMaze(**env_kwargs(settings))
    kind = INPUTS[position_input]
    if kind is None:
        return env
    if kind == "estimated":
        sensor = dict(jitter=settings.jitter, heading_jitter=settings.heading_jitter)
        return EstimatedPosition(env, load_estimator(ROOT / estimator_file), **sensor)
    return OdometryNoise(env, float(kind))


def _errors(observed: Any, true: Any) -> tuple[float, float]:
    """Distance (cells) and whether the floors of the positions differ (see the module docstring)."""
    import numpy as np

    observed, true = np.asarray(observed, dtype=np.float64), np.asarray(true, dtype=np.float64)
    return float(np.linalg.norm(observed - true)), float((np.floor(observed) != np.floor(true)).any())


def evaluate(model: Any, settings: Config, position_input: str, estimator_file: str, seed: int) -> dict[str, Any]:
    """Success of ``eval_episodes`` episodes (sampled actions) and the position errors at every step of them."""
    import numpy as np
    from stable_baselines3.common.vec_env import DummyVecEnv

    env = DummyVecEnv([lambda: make_env(settings, position_input, estimator_file)] * settings.n_envs)
    env.seed(seed)
    obs = env.reset()
    state, starts = None, np.ones(env.num_envs, dtype=bool)
    success: list[float] = []
    distance: list[float] = []
    cell_off: list[float] = []
    while len(success) < settings.eval_episodes:
        actions, state = model.predict(obs, state, starts, deterministic=False)
        obs, _, dones, infos = env.step(actions)
        starts = dones
        for i, info in enumerate(infos):
            if dones[i]:
                success.append(float(info["success"]))
            elif "true_position" in info:  # after a done, obs is the next episode's reset
                d, c = _errors(obs["position"][i], info["true_position"])
                distance.append(d)
                cell_off.append(c)
    env.close()
    result: dict[str, Any] = {"success": success[: settings.eval_episodes]}
    if distance:
        result["mean_distance"] = float(np.mean(distance))
        result["cell_off_rate"] = float(np.mean(cell_off))
    return result


def train_cell(cell: Cell, config: dict[str, Any]) -> dict[str, Any]:
    """Train one cell and evaluate it (module level: it may run in a worker process)."""
    from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor

    settings = Config(**{k: v for k, v in config.items() if k != "estimator_file"})
    estimator_file = config["estimator_file"]
    env = VecMonitor(DummyVecEnv([lambda: make_env(settings, cell.policy, estimator_file)] * settings.n_envs))
    env.seed(cell.seed)
    model = memory_ppo(POLICY, env, settings, POLICY_KWARGS, cell.seed)
    start = time.perf_counter()
    model.learn(cell.budget)
    fps = model.num_timesteps / (time.perf_counter() - start)
    env.close()
    metrics = {"policy_name": POLICY, "policy_kwargs": POLICY_KWARGS, "position_input": cell.policy, "fps": fps}
    metrics["eval"] = evaluate(model, settings, cell.policy, estimator_file, seed=10_000 + cell.seed)
    return metrics


def measure_drift(settings: Config, estimator_file: str) -> dict[str, Any]:
    """Per step, the mean distance and map-cell mismatch of each noisy input over random, mostly forward actions."""
    import numpy as np

    horizon_settings = dataclasses.replace(settings, horizon=max(settings.horizon, settings.drift_steps))
    rng = np.random.default_rng(settings.estimator_seed + 7)
    forward = [0.55, 0.15, 0.15, 0.15]  # forward, left, right, no-op
    result: dict[str, Any] = {}
    for name, kind in INPUTS.items():
        if kind is None:
            continue
        env = make_env(horizon_settings, name, estimator_file)
        distance = np.full((settings.drift_episodes, settings.drift_steps + 1), np.nan)
        cell_off = np.full_like(distance, np.nan)
        for episode in range(settings.drift_episodes):
            obs, info = env.reset(seed=20_000 + episode)
            distance[episode, 0], cell_off[episode, 0] = _errors(obs["position"], info["true_position"])
            for t in range(1, settings.drift_steps + 1):
                obs, _, terminated, truncated, info = env.step(int(rng.choice(4, p=forward)))
                distance[episode, t], cell_off[episode, t] = _errors(obs["position"], info["true_position"])
                if terminated or truncated:
                    break
        result[name] = {
            "mean_distance": np.nanmean(distance, axis=0).round(5).tolist(),
            "cell_off_rate": np.nanmean(cell_off, axis=0).round(5).tolist(),
            "episodes_at_step": np.isfinite(distance).sum(axis=0).tolist(),
        }
    return result


def _record_once(out: Path, kind: str, config: dict[str, Any], make: Any) -> None:
    """Append a ``kind`` record for ``config`` unless one exists (resumable, as the grid's cells)."""
    for path in out.glob("*.jsonl") if out.exists() else []:
        for line in path.read_text(encoding="utf-8").splitlines():
            try:
                record = json.loads(line) if line.strip() else {}
            except json.JSONDecodeError:
                continue
            if record.get("kind") == kind and record.get("config") == config:
                return
    start = time.perf_counter()
    metrics = make()
    record = {"table": TABLE, "kind": kind, "config": config, "metrics": metrics, "wall_seconds": time.perf_counter() - start}
    stamp = {"versions": versions(), "machine": machine(), "source": source(), "workers": 1, "time": utc_now()}
    with new_results_file(out).open("a", encoding="utf-8") as file:
        append_record(file, {**record, **stamp})


def main(argv: Sequence[str] | None = None) -> None:
    import torch

    torch.set_num_threads(1)
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--quick", action="store_true", help="4,096 steps per run, 1 seed, 32 evaluation episodes, a small estimator"
    )
    parser.add_argument("--timesteps", type=int, default=None, help="env steps per run (default 48,000; --quick 4,096)")
    parser.add_argument("--seeds", type=int, nargs="+", default=None, help="default 0-5 (--quick: 0)")
    parser.add_argument("--inputs", nargs="+", default=list(INPUTS), choices=list(INPUTS))
    parser.add_argument("--workers", type=int, default=1, help="parallel processes (default 1)")
    parser.add_argument("--out", type=Path, default=RAW / TABLE)
    # Smaller settings for tests; each changes the config (and so the records it belongs to).
    for name in ("eval_episodes", "estimator_pairs", "estimator_epochs", "drift_episodes", "drift_steps"):
        parser.add_argument("--" + name.replace("_", "-"), type=int, default=None, help=f"default {getattr(Config, name)}")
    args = parser.parse_args(argv)
    settings = Config()
    if args.quick:
        settings = dataclasses.replace(settings, eval_episodes=32, estimator_pairs=2_000, estimator_epochs=3, drift_episodes=20)
    changes = {
        name: getattr(args, name)
        for name in ("eval_episodes", "estimator_pairs", "estimator_epochs", "drift_episodes", "drift_steps")
    }
    settings = dataclasses.replace(settings, **{name: value for name, value in changes.items() if value is not None})
    config = dataclasses.asdict(settings)
    path = estimator_path(args.out, config)
    _record_once(args.out, "estimator", config, lambda: train_estimator(settings, path))
    if not path.exists():
        raise FileNotFoundError(f"{path} is missing though an estimator record exists: delete that record to retrain")
    # Relative to the repository root: the file is part of every cell's config, the same on every machine.
    estimator_file = str(path.resolve().relative_to(ROOT)) if path.resolve().is_relative_to(ROOT) else str(path.resolve())
    cell_config = {**config, "estimator_file": estimator_file}
    _record_once(args.out, "drift", config, lambda: measure_drift(settings, estimator_file))
    seeds = args.seeds or ([0] if args.quick else [0, 1, 2, 3, 4, 5])
    timesteps = args.timesteps or (4_096 if args.quick else 48_000)
    cells = grid([ENV_ID], args.inputs, seeds, timesteps)
    cells.sort(key=lambda c: (c.seed, list(INPUTS).index(c.policy)))  # seed by seed: a partial grid has every input
    run_grid(cells, train_cell, table=TABLE, kind="agent", config=cell_config, out=args.out, workers=args.workers)


if __name__ == "__main__":
    main()
