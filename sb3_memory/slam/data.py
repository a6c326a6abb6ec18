"""Trajectory datasets: a fixed test set in a documented ``.npz`` schema, and training data streamed
from worker processes while the model trains (thesis §4.3: each training datapoint is used once).

Two variants (:data:`VARIANTS`):

- ``2d``: the thesis's 2D environment — a new Prim's maze with random block colours per trajectory,
  the 241-ray 300° sensor, tours of the four corners. One test set, ``test``; its layouts never
  appear in training (training mazes are redrawn when their layout hash is a test layout's).
- ``first_person``: the stand-in for the Doom trajectories — a first-person ray-cast image, tours of
  random cells. Training draws its mazes from a fixed pool of ``seen_mazes`` layouts (with their
  colours); the ``seen`` test set has new trajectories in pool mazes, the ``unseen`` one in layouts
  outside the pool.

The ``.npz`` schema (version 1; ``numpy.load`` reads it without pickle)
--------------------------------------------------------------------------
Metadata, 0-d arrays: ``schema_version`` (int, 1), ``world`` (str: the
:class:`~sb3_memory.slam.sim.WorldConfig` as JSON), ``name`` (str: the split's name).
Per trajectory (N trajectories of T steps, blocks per maze side ``m = 2 cells + 1``):

- ``walls``: ``[N, m, m]`` bool, True at wall blocks (block ``(r, c)`` covers ``x in [c, c+1], y in [r, r+1]``).
- ``colours``: ``[N, m, m, 3]`` uint8, the colour of each block.
- ``layout_keys``: ``[N]`` ``S16``, the layout hash (:func:`~sb3_memory.slam.mazes.layout_key`).
- ``poses``: ``[N, T, 3]`` float32, ``(x, y, theta)`` in the world frame (theta unwrapped, rad).
- ``actions``: ``[N, T]`` int8, the action taken before each pose (0 forward, 1 left, 2 right; -1 before the first).
- ``observations``: ``[N, T, rays, 4]`` float16 (RGB in [0, 1], depth / max_depth) or
  ``[N, T, H, W, 3]`` uint8 (first-person images).
- ``goals_reached``: ``[N]`` int16, the tour goals reached within the T steps.

Generate one from the command line (``python -m sb3_memory.slam.data --help``).
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import multiprocessing
import queue
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sb3_memory.slam.mazes import layout_key, prim_maze, random_colours
from sb3_memory.slam.sim import WorldConfig, generate_trajectories

SCHEMA_VERSION = 1
_ARRAYS = ("walls", "colours", "layout_keys", "poses", "actions", "observations", "goals_reached")
#: Variant -> (the world's changes from :class:`WorldConfig`, its test splits).
VARIANTS: dict[str, tuple[dict[str, object], tuple[str, ...]]] = {
    "2d": ({"sensor": "rays", "goals": "corners"}, ("test",)),
    "first_person": ({"sensor": "first_person", "goals": "random"}, ("seen", "unseen")),
}
# Stream ids that keep the seeds of test sets, the seen pool and training batches apart.
_TEST, _POOL, _TRAIN = 1, 2, 3


def world_config(variant: str, **changes: object) -> WorldConfig:
    """The :class:`WorldConfig` of a variant, with ``changes``."""
    if variant not in VARIANTS:
        raise ValueError(f"variant must be one of {sorted(VARIANTS)}, got {variant!r}")
    return WorldConfig(**{**VARIANTS[variant][0], **changes})  # type: ignore[arg-type]


@dataclass
class TrajectorySet:
    """Trajectories in the ``.npz`` schema of this module (arrays as documented there)."""

    world: WorldConfig
    name: str
    walls: np.ndarray
    colours: np.ndarray
    layout_keys: np.ndarray
    poses: np.ndarray
    actions: np.ndarray
    observations: np.ndarray
    goals_reached: np.ndarray

    def __len__(self) -> int:
        return len(self.poses)

    @classmethod
    def from_arrays(cls, world: WorldConfig, name: str, arrays: dict[str, np.ndarray]) -> TrajectorySet:
        return cls(world, name, **{key: arrays[key] for key in _ARRAYS})

    def save(self, path: str | Path) -> None:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(
            path,
            schema_version=np.array(SCHEMA_VERSION),
            world=np.array(json.dumps(dataclasses.asdict(self.world), sort_keys=True)),
            name=np.array(self.name),
            **{key: getattr(self, key) for key in _ARRAYS},
        )

    @classmethod
    def load(cls, path: str | Path) -> TrajectorySet:
        with np.load(path, allow_pickle=False) as data:
            version = int(data["schema_version"])
            if version != SCHEMA_VERSION:
                raise ValueError(f"{path}: schema version {version}, this code reads {SCHEMA_VERSION}; regenerate it")
            world = WorldConfig(**json.loads(str(data["world"])))
            return cls(world, str(data["name"]), **{key: data[key] for key in _ARRAYS})


def seen_pool(world: WorldConfig, count: int, data_seed: int) -> tuple[np.ndarray, np.ndarray]:
    """The first-person variant's seen mazes: ``count`` distinct layouts and their colours from ``data_seed``."""
    rng = np.random.default_rng([data_seed, _POOL])
    walls: list[np.ndarray] = []
    colours: list[np.ndarray] = []
    keys: set[bytes] = set()
    while len(walls) < count:
        maze = prim_maze(world.cells, rng)
        if layout_key(maze) in keys:
            continue
        keys.add(layout_key(maze))
        walls.append(maze)
        colours.append(random_colours(maze.shape[0], rng))
    return np.stack(walls), np.stack(colours)


def make_test_sets(
    variant: str, world: WorldConfig, n: int, data_seed: int = 0, seen_mazes: int = 64
) -> dict[str, TrajectorySet]:
    """The fixed test sets of a variant (``test``; or ``seen`` and ``unseen``), ``n`` trajectories each."""
    if n < 1:
        raise ValueError(f"need n >= 1 test trajectories, got {n}")
    sets = {}
    pool = seen_pool(world, seen_mazes, data_seed) if variant == "first_person" else None
    pool_keys = frozenset() if pool is None else frozenset(layout_key(w) for w in pool[0])
    for index, name in enumerate(VARIANTS[variant][1]):
        rng = np.random.default_rng([data_seed, _TEST, index])
        layouts = pool if name == "seen" else None
        sets[name] = TrajectorySet.from_arrays(world, name, generate_trajectories(world, n, rng, layouts, exclude=pool_keys))
    return sets


@dataclass(frozen=True)
class StreamSpec:
    """What a training stream draws from: batch ``b`` of it is a function of these and ``b`` only.

    :param variant: ``2d`` or ``first_person``; :param world: the world.
    :param batch_size: trajectories per batch; :param seed: the stream's seed.
    :param data_seed: the seed of the test sets and the seen pool (training avoids their layouts).
    :param seen_mazes: the first-person pool's size.
    :param exclude: layout keys training must not use (the test layouts of the ``2d`` variant).
    """

    variant: str
    world: WorldConfig
    batch_size: int
    seed: int
    data_seed: int = 0
    seen_mazes: int = 64
    exclude: frozenset[bytes] = frozenset()


def make_batch(spec: StreamSpec, index: int) -> dict[str, np.ndarray]:
    """Batch ``index`` of the stream ``spec`` (a module-level function: it runs in the workers)."""
    rng = np.random.default_rng([spec.seed, _TRAIN, index])
    layouts = seen_pool(spec.world, spec.seen_mazes, spec.data_seed) if spec.variant == "first_person" else None
    return generate_trajectories(spec.world, spec.batch_size, rng, layouts, exclude=spec.exclude)


def _generate(spec: StreamSpec, first: int, every: int, batches: multiprocessing.Queue) -> None:
    """A worker's loop: batches ``first, first + every, ...`` of ``spec`` into ``batches`` (which blocks when full)."""
    for index in itertools.count(first, every):
        batches.put(make_batch(spec, index))


class TrajectoryStream:
    """Batches ``start, start + 1, ...`` of a stream, generated by ``workers`` processes ahead of the trainer.

    Every batch is new data (each datapoint is used once), and batch ``b`` is the same whoever makes
    it, so a resumed run that starts at the batch it stopped at sees what an unstopped run would.
    Worker ``w`` makes batches ``start + w + k * workers`` into a queue of its own, so they come back
    in order without a shared pool.

    A worker that dies, or a batch that takes longer than ``timeout`` seconds, raises a
    ``RuntimeError`` (a ``multiprocessing.Pool`` waits forever for a dead worker's batch), and
    :meth:`close` kills the workers instead of waiting for the batches they are making.

    :param workers: generating processes (0: generate in this process, when asked).
    :param prefetch: batches made ahead per worker.
    :param timeout: the longest wait for one batch, in seconds.
    """

    def __init__(self, spec: StreamSpec, start: int = 0, workers: int = 1, prefetch: int = 2, timeout: float = 600.0) -> None:
        if workers < 0:
            raise ValueError(f"workers must be >= 0, got {workers}")
        if timeout <= 0:
            raise ValueError(f"timeout must be > 0 seconds, got {timeout}")
        self.spec, self.next_index, self.workers, self.timeout = spec, start, workers, timeout
        self._start = start
        context = multiprocessing.get_context("spawn")
        self._queues = [context.Queue(max(1, prefetch)) for _ in range(workers)]
        self._processes = [
            context.Process(target=_generate, args=(spec, start + w, workers, batches), daemon=True, name=f"trajectories-{w}")
            for w, batches in enumerate(self._queues)
        ]
        for process in self._processes:
            process.start()
        self.wait_seconds = 0.0  # time the trainer waited for data

    def __iter__(self) -> Iterator[dict[str, np.ndarray]]:
        return self

    def __next__(self) -> dict[str, np.ndarray]:
        started = time.perf_counter()
        if not self._processes:
            batch = make_batch(self.spec, self.next_index)
        else:
            batch = self._receive((self.next_index - self._start) % self.workers, started)
        self.wait_seconds += time.perf_counter() - started
        self.next_index += 1
        return batch

    def _receive(self, worker: int, started: float) -> dict[str, np.ndarray]:
        """The next batch of ``worker``, checking once a second that it is still alive."""
        while True:
            try:
                return self._queues[worker].get(timeout=1.0)
            except queue.Empty:
                pass
            if not self._processes[worker].is_alive():
                code = self._processes[worker].exitcode
                self.close()
                raise RuntimeError(
                    f"data worker {worker} of the trajectory stream died (exit code {code}) before batch "
                    f"{self.next_index} was made (out of memory, or killed); resume the run to go on from its last checkpoint"
                )
            if time.perf_counter() - started > self.timeout:
                self.close()
                raise RuntimeError(
                    f"batch {self.next_index} of the trajectory stream took over {self.timeout:g} s; "
                    "give the stream a longer timeout, fewer trajectories per batch, or more workers"
                )

    def close(self) -> None:
        """Kill the workers (the batches they are making would be thrown away) and drop their queues."""
        for process in self._processes:
            process.kill()
        for process in self._processes:
            process.join(timeout=5)
        for batches in self._queues:
            batches.cancel_join_thread()  # the main process only reads: nothing of ours is left to flush
            batches.close()
        self._processes, self._queues = [], []

    def __enter__(self) -> TrajectoryStream:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def generation_rate(spec: StreamSpec, batches: int = 2) -> float:
    """Trajectory steps generated per second in this process (one core), over ``batches`` batches."""
    start = time.perf_counter()
    for index in range(batches):
        make_batch(spec, index)
    return batches * spec.batch_size * spec.world.steps / (time.perf_counter() - start)


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description="Generate the fixed test sets of a variant (the .npz schema of this module).")
    parser.add_argument("--variant", choices=sorted(VARIANTS), default="2d")
    parser.add_argument("--out", type=Path, required=True, help="folder; one <split>.npz per test split")
    parser.add_argument("--n", type=int, default=64, help="trajectories per split")
    parser.add_argument("--steps", type=int, default=512)
    parser.add_argument("--cells", type=int, default=5)
    parser.add_argument("--data-seed", type=int, default=0)
    args = parser.parse_args(argv)
    world = world_config(args.variant, steps=args.steps, cells=args.cells)
    for name, split in make_test_sets(args.variant, world, args.n, args.data_seed).items():
        split.save(args.out / f"{name}.npz")
        print(f"wrote {args.out / f'{name}.npz'}: {len(split)} trajectories of {world.steps} steps")


if __name__ == "__main__":
    main()
