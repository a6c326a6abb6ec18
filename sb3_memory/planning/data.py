"""Maze planning datasets (thesis §3.2-3.3): layouts, goals, optimal distances and actions, splits.

Generate one from the command line (``python -m sb3_memory.planning.data --help``)::

    python -m sb3_memory.planning.data --out mazes15_news.npz --size 15 --kernel news --train 10000

or in Python: ``generate_dataset(15, "news", n_train=10_000).save("mazes15_news.npz")`` and
``MazeDataset.load("mazes15_news.npz")``.

Every maze of a dataset has a distinct layout (deduplicated by a hash of its map design, like the
GPPN authors' generator), so no test or validation layout is ever a training layout. Layouts are
drawn from one seeded stream and assigned test first, then validation, then train: datasets that
share the seed, size, kernel, generator and test and validation sizes share their test and
validation mazes, and the smaller training set is a prefix of the larger (Table 3.4's sizes).

The ``.npz`` schema (version 1; ``numpy.load`` reads it without pickle)
--------------------------------------------------------------------------
Metadata, 0-d arrays: ``schema_version`` (int, 1), ``size`` (int m), ``kernel`` (str: ``news``,
``moore``, ``diffdrive``), ``generator`` (str: ``dfs``, ``kruskal``), ``seed`` (int).
For each split ``s`` in ``train``, ``validation``, ``test`` (N mazes, O orientations, A actions of
the kernel, see :mod:`~sb3_memory.planning.kernels`):

- ``s_maps``: ``[N, m, m]`` uint8, the map design, 1 free and 0 wall.
- ``s_goals``: ``[N, 3]`` int64, the goal state ``(orientation, row, col)`` (orientation 0 for
  NEWS and Moore); the goal map is its one-hot ``[O, m, m]`` (:func:`~sb3_memory.planning.solver.goal_maps`).
- ``s_distances``: ``[N, O, m, m]`` int16, fewest actions from each state to the goal; -1 on walls
  and on free states that cannot reach it (a wall pixel between four walls that wall deletion
  freed, under NEWS and Differential Drive).
- ``s_optimal_actions``: ``[N, A, O, m, m]`` bool, every action that brings the state one step
  closer to the goal (none at the goal, on walls, or where the goal cannot be reached).
- ``s_wall_deletion``: ``[N]`` float32, the maze's wall-deletion probability d ~ U[0, 1].
- ``s_layout_keys``: ``[N]`` bytes (``S16``), the layout hash
  (:func:`~sb3_memory.envs.maze.maze_key` of the walls).
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm.auto import tqdm

from sb3_memory.envs.maze import maze_key
from sb3_memory.planning.kernels import KERNELS, TransitionKernel, get_kernel
from sb3_memory.planning.mazes import GENERATORS, generate_layouts
from sb3_memory.planning.solver import goal_maps, optimal_actions, shortest_distances

SCHEMA_VERSION = 1
#: The splits of a dataset, in the order their layouts are drawn.
SPLITS = ("test", "validation", "train")
#: Mazes drawn per batch; fixed, so that a seed gives the same stream of layouts whatever the sizes.
CHUNK = 1024
_ARRAYS = ("maps", "goals", "distances", "optimal_actions", "wall_deletion", "layout_keys")


@dataclass
class MazeSplit:
    """The mazes of one split (arrays as in the module's schema, N mazes)."""

    maps: np.ndarray
    goals: np.ndarray
    distances: np.ndarray
    optimal_actions: np.ndarray
    wall_deletion: np.ndarray
    layout_keys: np.ndarray

    def __len__(self) -> int:
        return len(self.maps)

    def goal_maps(self) -> np.ndarray:
        """``[N, O, m, m]`` float32 one-hot goal maps."""
        return goal_maps(self.goals, self.distances.shape[1], *self.maps.shape[1:])

    def subset(self, index: np.ndarray | slice) -> MazeSplit:
        """The mazes at ``index`` (a slice or index array)."""
        return MazeSplit(*(getattr(self, name)[index] for name in _ARRAYS))


@dataclass
class MazeDataset:
    """A maze dataset: its metadata and its ``train``, ``validation`` and ``test`` splits."""

    size: int
    kernel: str
    generator: str
    seed: int
    splits: dict[str, MazeSplit]

    @property
    def transition_kernel(self) -> TransitionKernel:
        """The :class:`~sb3_memory.planning.kernels.TransitionKernel` of the mazes."""
        return get_kernel(self.kernel)

    def save(self, path: str | Path) -> None:
        """Write the dataset as a compressed ``.npz`` in the module's schema."""
        arrays: dict[str, np.ndarray] = {
            "schema_version": np.array(SCHEMA_VERSION),
            "size": np.array(self.size),
            "kernel": np.array(self.kernel),
            "generator": np.array(self.generator),
            "seed": np.array(self.seed),
        }
        for split, mazes in self.splits.items():
            arrays.update({f"{split}_{name}": getattr(mazes, name) for name in _ARRAYS})
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(path, **arrays)  # type: ignore[arg-type]

    @classmethod
    def load(cls, path: str | Path) -> MazeDataset:
        """Read a dataset that :meth:`save` wrote; a ValueError says what is missing or wrong."""
        if not Path(path).is_file():
            raise FileNotFoundError(
                f"maze dataset {str(path)!r} not found; generate one with python -m sb3_memory.planning.data --out {path}"
            )
        with np.load(path, allow_pickle=False) as data:
            version = int(data["schema_version"]) if "schema_version" in data else None
            if version != SCHEMA_VERSION:
                raise ValueError(f"{path} has maze-dataset schema version {version}; this code reads {SCHEMA_VERSION}")
            missing = [f"{s}_{name}" for s in SPLITS for name in _ARRAYS if f"{s}_{name}" not in data]
            if missing:
                raise ValueError(f"{path} lacks the arrays {missing}; regenerate it with python -m sb3_memory.planning.data")
            splits = {s: MazeSplit(*(data[f"{s}_{name}"] for name in _ARRAYS)) for s in SPLITS}
            return cls(int(data["size"]), str(data["kernel"]), str(data["generator"]), int(data["seed"]), splits)


def sample_goals(maps: np.ndarray, num_orientations: int, rng: np.random.Generator) -> np.ndarray:
    """A uniform goal per maze on a free cell with a free 4-neighbour, and a uniform orientation.

    The neighbour rule keeps goals off a lone freed wall pixel, which nothing could reach under NEWS.

    :param maps: ``[B, H, W]`` map designs.
    :return: ``[B, 3]`` int64 ``(orientation, row, col)``.
    """
    free = np.pad(np.asarray(maps) != 0, ((0, 0), (1, 1), (1, 1)))
    joined = free[:, 1:-1, 1:-1] & (free[:, :-2, 1:-1] | free[:, 2:, 1:-1] | free[:, 1:-1, :-2] | free[:, 1:-1, 2:])
    n_mazes, height, width = joined.shape
    cells = np.where(joined.reshape(n_mazes, -1), rng.random((n_mazes, height * width)), -1.0).argmax(axis=1)
    orientation = rng.integers(num_orientations, size=n_mazes)
    return np.stack([orientation, cells // width, cells % width], axis=1).astype(np.int64)


def _unique_mazes(
    total: int, size: int, kernel: TransitionKernel, generator: str, rng: np.random.Generator, progress_bar: bool
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``total`` mazes with distinct layouts: maps, goals, wall deletion, layout keys."""
    kept: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []
    seen: set[bytes] = set()
    n_kept, barren = 0, 0
    with tqdm(total=total, desc="layouts", unit="maze", disable=not progress_bar) as bar:
        while n_kept < total:
            maps, deletion = generate_layouts(CHUNK, size, generator, rng)
            goals = sample_goals(maps, kernel.num_orientations, rng)
            keys = [maze_key(walls) for walls in maps == 0]
            new: list[int] = []
            for index, key in enumerate(keys):
                if key not in seen and n_kept + len(new) < total:
                    seen.add(key)
                    new.append(index)
            barren = 0 if new else barren + 1
            if barren == 10:
                raise ValueError(f"cannot find {total} distinct {size}x{size} layouts; ask for fewer mazes or a larger size")
            kept.append((maps[new], goals[new], deletion[new], np.array(keys, dtype="S16")[new]))
            n_kept += len(new)
            bar.update(len(new))
    maps, goals, deletion, layout_keys = (np.concatenate(parts) for parts in zip(*kept, strict=True))
    return maps, goals, deletion, layout_keys


def generate_dataset(
    size: int,
    kernel: str,
    n_train: int,
    n_validation: int = 1000,
    n_test: int = 1000,
    generator: str = "dfs",
    seed: int = 0,
    progress_bar: bool = False,
) -> MazeDataset:
    """Generate a maze dataset (see the module docstring).

    :param size: the map side m (15 and 28 in the thesis).
    :param kernel: ``news``, ``moore`` or ``diffdrive``.
    :param n_train: training mazes; :param n_validation: validation mazes; :param n_test: test mazes.
    :param generator: ``dfs`` (recursive backtracker) or ``kruskal``.
    :param seed: seed of the layout stream.
    :param progress_bar: show tqdm bars while drawing and solving.
    """
    transition = get_kernel(kernel)
    sizes = {"test": n_test, "validation": n_validation, "train": n_train}
    if min(sizes.values()) < 0 or sum(sizes.values()) == 0:
        raise ValueError(f"split sizes must be >= 0 and not all 0, got {sizes}")
    rng = np.random.default_rng(seed)
    maps, goals, deletion, keys = _unique_mazes(sum(sizes.values()), size, transition, generator, rng, progress_bar)
    distances, actions = [], []
    with tqdm(total=len(maps), desc="shortest paths", unit="maze", disable=not progress_bar) as bar:
        for start in range(0, len(maps), CHUNK):
            chunk = slice(start, start + CHUNK)
            distances.append(shortest_distances(maps[chunk], goals[chunk], transition))
            actions.append(optimal_actions(maps[chunk], distances[-1], transition))
            bar.update(len(distances[-1]))
    everything = MazeSplit(maps, goals, np.concatenate(distances), np.concatenate(actions), deletion, keys)
    splits, start = {}, 0
    for split in SPLITS:
        splits[split] = everything.subset(slice(start, start + sizes[split]))
        start += sizes[split]
    return MazeDataset(size, kernel, generator, seed, splits)


def main(argv: Sequence[str] | None = None, prog: str = "python -m sb3_memory.planning.data") -> None:
    """The command line: generate a dataset, write it, print its sizes and the generation time.

    :param argv: the arguments (default ``sys.argv[1:]``).
    :param prog: the command's name in its help and errors (``sb3-memory planning-data`` runs this too).
    """
    parser = argparse.ArgumentParser(
        prog=prog,
        description="Generate a maze planning dataset (thesis §3.2) as an .npz file; the schema is in this module's docstring.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    parser.add_argument("--out", required=True, help="the .npz file to write")
    parser.add_argument("--size", type=int, default=15, help="map side m (the thesis uses 15 and 28)")
    parser.add_argument("--kernel", choices=sorted(KERNELS), default="news", help="transition kernel")
    parser.add_argument("--generator", choices=GENERATORS, default="dfs", help="maze generator")
    parser.add_argument("--train", type=int, default=10_000, help="training mazes")
    parser.add_argument("--validation", type=int, default=1000, help="validation mazes")
    parser.add_argument("--test", type=int, default=1000, help="test mazes")
    parser.add_argument("--seed", type=int, default=0, help="seed of the layout stream")
    parser.add_argument("--no-progress", action="store_true", help="hide the progress bars")
    args = parser.parse_args(argv)
    start = time.perf_counter()
    try:
        dataset = generate_dataset(
            args.size, args.kernel, args.train, args.validation, args.test, args.generator, args.seed, not args.no_progress
        )
    except ValueError as error:  # split sizes, too many mazes for the size: say what to change, no traceback
        parser.exit(2, f"{parser.prog}: error: {error}\n")
    generated = time.perf_counter() - start
    dataset.save(args.out)
    sizes = ", ".join(f"{split} {len(mazes)}" for split, mazes in dataset.splits.items())
    print(f"{args.out}: {args.size}x{args.size} {args.kernel} {args.generator} mazes ({sizes})")
    print(f"generated in {generated:.1f} s, written in {time.perf_counter() - start - generated:.1f} s")


if __name__ == "__main__":
    main()
