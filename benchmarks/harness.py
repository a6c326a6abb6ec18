"""Grids of learning runs: each table declares its cells, the harness runs what is not done yet.

A table that trains agents declares a grid of :class:`Cell` s (env x policy x seed x budget) and a
module-level function that trains one cell and returns its metrics. :func:`run_grid`

* skips every cell whose record (same cell, same config) is already in the table's raw folder, so
  a killed run loses only the cells in flight and a rerun finishes the rest;
* runs the other cells in ``workers`` processes (one torch thread each: two workers use both
  cores of the reference machine), or as Ray tasks (``ray=True``: on this machine, or on the
  cluster at ``ray_address``, so that a table's seeds run across machines);
* appends one JSON line per finished cell, in the order cells finish, stamped with versions,
  machine and commit (:mod:`common`).
"""

from __future__ import annotations

import dataclasses
import json
import multiprocessing
import os
import time
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import Future, ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any

from common import append_record, machine, new_results_file, source, utc_now, versions


@dataclasses.dataclass(frozen=True)
class Cell:
    """One run of a grid.

    :param env_id: the gymnasium id of the env.
    :param policy: the table's name of the policy (a key of the table's policy list).
    :param seed: the seed of the env, the model and torch.
    :param budget: env steps of training.
    """

    env_id: str
    policy: str
    seed: int
    budget: int


def grid(env_ids: Iterable[str], policies: Iterable[str], seeds: Iterable[int], budget: int | dict[str, int]) -> list[Cell]:
    """Every cell of ``env_ids x policies x seeds``, in that nesting order.

    :param budget: env steps per run, or per env id.
    """
    policies, seeds = list(policies), list(seeds)
    cells = []
    for env_id in env_ids:
        steps = budget[env_id] if isinstance(budget, dict) else budget
        cells += [Cell(env_id, policy, seed, steps) for policy in policies for seed in seeds]
    return cells


#: The PPO settings a table's config dataclass holds and MemoryPPO takes under the same names.
PPO_SETTINGS = ("n_steps", "batch_size", "seq_len", "n_epochs", "learning_rate", "ent_coef", "gamma", "device")


def memory_ppo(policy: str, env: Any, settings: Any, policy_kwargs: dict[str, Any], seed: int) -> Any:
    """``MemoryPPO(policy, env)`` with the :data:`PPO_SETTINGS` that the dataclass ``settings`` has."""
    from sb3_memory import MemoryPPO

    kwargs = {name: getattr(settings, name) for name in PPO_SETTINGS if hasattr(settings, name)}
    return MemoryPPO(policy, env, policy_kwargs=policy_kwargs, seed=seed, **kwargs)


def _window_curve(window: int, name: str, value: Callable[[dict[str, Any]], float]) -> Any:
    """A callback that records, per window of ``window`` env steps, the mean of ``value(info)`` over the
    training episodes ending in it (``info`` of their last step), as the list attribute ``name`` (None for a
    window where none ended), with ``window_end`` (env steps at each window's end) and ``episodes`` (counts)."""
    import numpy as np
    from stable_baselines3.common.callbacks import BaseCallback

    class WindowCurve(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.window_end: list[int] = []
            self.episodes: list[int] = []
            self._means: list[float | None] = []
            setattr(self, name, self._means)
            self._current: list[float] = []

        def _on_step(self) -> bool:
            for done, info in zip(self.locals["dones"], self.locals["infos"], strict=True):
                if done:
                    self._current.append(value(info))
            if self.num_timesteps >= (len(self.window_end) + 1) * window:
                self.window_end.append(self.num_timesteps)
                self._means.append(float(np.mean(self._current)) if self._current else None)
                self.episodes.append(len(self._current))
                self._current = []
            return True

    return WindowCurve()


def success_curve(window: int) -> Any:
    """A callback that records the success rate of the training episodes ending in each window of env steps.

    After ``learn`` it holds ``window_end`` (env steps at each window's end), ``success`` (the rate of
    the episodes that ended in the window, from ``info["success"]``; None if none did) and
    ``episodes`` (their count).

    :param window: env steps per window.
    """
    return _window_curve(window, "success", lambda info: float(info["success"]))


def _episode_return(info: dict[str, Any]) -> float:
    if "episode" not in info:
        raise ValueError("return_curve needs Monitor-wrapped envs (make_vec_env wraps each in one)")
    return float(info["episode"]["r"])


def return_curve(window: int) -> Any:
    """A callback that records the mean return of the training episodes ending in each window of env steps.

    After ``learn`` it holds ``window_end`` (env steps at each window's end), ``mean_return`` (the mean
    return of the episodes that ended in the window, from the ``Monitor``'s ``info["episode"]["r"]``,
    the undiscounted return of the raw rewards; None if none ended) and ``episodes`` (their count).

    :param window: env steps per window.
    """
    return _window_curve(window, "mean_return", _episode_return)


def evaluate_episodes(model: Any, env: Any, episodes: int, seed: int, info_keys: Sequence[str]) -> dict[str, list[float]]:
    """Play ``episodes`` episodes of the VecEnv ``env`` with sampled actions, recording each as it ends.

    :param model: a trained model (``model.predict`` with a memory state), or None for uniform random actions.
    :param env: a VecEnv; it is seeded with ``seed`` and reset first, and left open.
    :param info_keys: the ``info`` entries to record at each episode's last step.
    :return: ``{"return": [...], key: [...] for key in info_keys}``, ``episodes`` floats each, in the
        order episodes ended.
    """
    import numpy as np

    env.seed(seed)
    obs = env.reset()
    state, starts = None, np.ones(env.num_envs, dtype=bool)
    returns = np.zeros(env.num_envs)
    result: dict[str, list[float]] = {"return": [], **{key: [] for key in info_keys}}
    while len(result["return"]) < episodes:
        if model is None:
            actions = np.array([env.action_space.sample() for _ in range(env.num_envs)])
        else:
            actions, state = model.predict(obs, state, starts, deterministic=False)
        obs, rewards, dones, infos = env.step(actions)
        returns += rewards
        starts = dones
        for i in np.flatnonzero(dones):
            result["return"].append(float(returns[i]))
            for key in info_keys:
                result[key].append(float(infos[i][key]))
            returns[i] = 0.0
    return {key: values[:episodes] for key, values in result.items()}


def _key(cell: dict[str, Any], config: dict[str, Any]) -> str:
    return json.dumps({"cell": cell, "config": config}, sort_keys=True)


def done_cells(folder: Path, kind: str, config: dict[str, Any]) -> set[Cell]:
    """The cells that already have a record of ``kind`` with this ``config`` in ``folder``."""
    done = set()
    for path in folder.glob("*.jsonl"):
        for line in path.read_text(encoding="utf-8").splitlines():
            try:
                record = json.loads(line) if line.strip() else {}
            except json.JSONDecodeError:
                continue  # the last line of a run killed while writing it: that cell is not done
            if record.get("kind") == kind and record.get("config") == config and "cell" in record:
                done.add(Cell(**record["cell"]))
    return done


def _timed(train: Callable[[Cell, dict[str, Any]], dict[str, Any]], cell: Cell, config: dict[str, Any]) -> dict[str, Any]:
    """Run ``train`` in a worker: one torch thread, wall time measured there."""
    import torch as th

    th.set_num_threads(1)
    start = time.perf_counter()
    metrics = train(cell, config)
    return {"metrics": metrics, "wall_seconds": time.perf_counter() - start}


def add_ray_arguments(parser: Any) -> None:
    """The ``--ray`` and ``--ray-address`` flags of a table script (pass them on to :func:`run_grid`)."""
    parser.add_argument(
        "--ray", action="store_true", help="run the cells as Ray tasks (Ray on this machine unless --ray-address)"
    )
    parser.add_argument("--ray-address", default=None, help="the Ray cluster to run the cells on (implies --ray)")


def _run_on_ray(
    pending: Sequence[Cell], train: Callable[..., dict[str, Any]], config: dict[str, Any], workers: int, address: str | None
) -> Any:
    """Yield ``(cell, result)`` as the Ray tasks of the cells finish (one CPU each)."""
    import sys

    import ray

    if not ray.is_initialized():
        ray.init(address=address, include_dashboard=False, **({} if address else {"num_cpus": workers}))
    # The table scripts are not a package: their folder (and the train function's) goes on the workers' path.
    folders = {str(Path(__file__).resolve().parent), str(Path(sys.modules[train.__module__].__file__ or ".").resolve().parent)}
    remote = ray.remote(num_cpus=1, max_retries=0)(_timed).options(
        runtime_env={"env_vars": {"PYTHONPATH": os.pathsep.join(sorted(folders))}}
    )
    futures = {remote.remote(train, cell, config): cell for cell in pending}
    while futures:
        ready, _ = ray.wait(list(futures), num_returns=1)
        yield futures.pop(ready[0]), ray.get(ready[0])


def run_grid(
    cells: Sequence[Cell],
    train: Callable[[Cell, dict[str, Any]], dict[str, Any]],
    *,
    table: str,
    kind: str,
    config: dict[str, Any],
    out: Path,
    workers: int = 2,
    log: Callable[[str], None] = print,
    ray: bool = False,
    ray_address: str | None = None,
) -> Path | None:
    """Train every cell of ``cells`` that has no record yet; append one record per cell as it ends.

    :param cells: the grid.
    :param train: ``train(cell, config) -> metrics`` (JSON-serialisable); a module-level function,
        because it runs in another process.
    :param table: the table name written in each record.
    :param kind: the record kind (tells a table's kinds of records apart).
    :param config: the settings every cell shares; part of the identity of a done cell.
    :param out: the table's raw folder; a new ``<UTC time>.jsonl`` is created when something is run.
    :param workers: processes; 1 runs the cells in this process, one after the other.
    :param log: receives one line per finished cell.
    :param ray: run the cells as Ray tasks instead of processes (the same records); ``workers`` is
        the CPUs of a Ray started here.
    :param ray_address: the Ray cluster to run them on (implies ``ray``).
    :return: the new raw file, or None when every cell was done already.
    """
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    done = done_cells(out, kind, config) if out.exists() else set()
    pending = [cell for cell in cells if cell not in done]
    log(f"{table}: {len(cells) - len(pending)} of {len(cells)} cells done already, {len(pending)} to run")
    if not pending:
        return None
    path = new_results_file(out)
    stamp = {"versions": versions(), "machine": machine(), "source": source(), "workers": workers}

    def record(cell: Cell, result: dict[str, Any]) -> dict[str, Any]:
        cell_fields = dataclasses.asdict(cell)
        return {"table": table, "kind": kind, "cell": cell_fields, "config": config, **result, **stamp, "time": utc_now()}

    with path.open("a", encoding="utf-8") as file:
        if ray or ray_address:
            for cell, result in _run_on_ray(pending, train, config, workers, ray_address):
                append_record(file, record(cell, result))
                log(f"done {cell}")
        elif workers == 1:
            for cell in pending:
                append_record(file, record(cell, _timed(train, cell, config)))
                log(f"done {cell}")
        else:
            # spawn, not fork: a forked child would inherit this process's torch thread pools.
            context = multiprocessing.get_context("spawn")
            with ProcessPoolExecutor(max_workers=workers, mp_context=context) as pool:
                futures: dict[Future[dict[str, Any]], Cell] = {pool.submit(_timed, train, cell, config): cell for cell in pending}
                for future in as_completed(futures):
                    append_record(file, record(futures[future], future.result()))
                    log(f"done {futures[future]}")
    log(f"wrote {path}")
    return path
