"""Maze layouts, dataset splits and the .npz round trip."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sb3_memory.planning.data import MazeDataset, generate_dataset, main
from sb3_memory.planning.kernels import get_kernel
from sb3_memory.planning.mazes import GENERATORS, delete_walls, generate_layouts, spanning_tree_maps
from sb3_memory.planning.solver import UNREACHABLE, goal_maps, shortest_distances


@pytest.mark.parametrize("generator", GENERATORS)
@pytest.mark.parametrize("size", [15, 28])
def test_perfect_mazes_are_spanning_trees_of_the_cells(generator: str, size: int) -> None:
    maps = spanning_tree_maps(16, size, generator, np.random.default_rng(0))
    cells = size // 2
    assert (maps[:, 1::2, 1::2][:, :cells, :cells] == 1).all()
    assert (maps[:, 0, :] == 0).all() and (maps[:, :, 0] == 0).all()
    # A tree over C cells has C - 1 passages; one free pixel each, and all cells connected.
    np.testing.assert_array_equal(maps.reshape(16, -1).sum(axis=1), 2 * cells * cells - 1)
    goals = np.tile([0, 1, 1], (16, 1))
    distances = shortest_distances(maps, goals, get_kernel("news"))
    assert (distances[:, 0][maps != 0] != UNREACHABLE).all()


def test_dfs_and_kruskal_draw_different_trees() -> None:
    # The recursive backtracker makes long corridors: far fewer dead ends than Kruskal's trees.
    def dead_ends(maps: np.ndarray) -> float:
        cells = maps.shape[1] // 2
        padded = np.pad(maps != 0, ((0, 0), (1, 1), (1, 1)))  # cell (r, c) at padded pixel (2r + 2, 2c + 2)
        exits = np.stack(
            [
                padded[:, 2 + dr : 2 + dr + 2 * cells : 2, 2 + dc : 2 + dc + 2 * cells : 2]
                for dr, dc in [(-1, 0), (0, 1), (1, 0), (0, -1)]
            ]
        ).sum(axis=0)
        return float((exits == 1).mean())

    rng = np.random.default_rng(1)
    assert dead_ends(spanning_tree_maps(200, 15, "dfs", rng)) < 0.7 * dead_ends(spanning_tree_maps(200, 15, "kruskal", rng))


def test_wall_deletion_keeps_the_border_and_frees_more_walls_at_larger_d() -> None:
    rng = np.random.default_rng(2)
    trees = spanning_tree_maps(500, 15, "dfs", rng)
    maps, deletion = delete_walls(trees, rng)
    assert ((maps >= trees).all()) and (maps[:, [0, -1], :] == 0).all() and (maps[:, :, [0, -1]] == 0).all()
    freed = (maps != trees).reshape(500, -1).sum(axis=1) / (trees == 0)[:, 1:-1, 1:-1].reshape(500, -1).sum(axis=1)
    assert abs(np.corrcoef(freed, deletion)[0, 1]) > 0.95 and deletion.min() >= 0 and deletion.max() <= 1


def test_splits_share_no_layout_even_when_duplicates_are_frequent() -> None:
    # Size 5 has two by two cells: 10 layouts (3 or 4 of the 4 passages, the middle pixel free or
    # not), so the raw stream repeats each of them about a hundred times in its first 1024 draws.
    dataset = generate_dataset(5, "news", n_train=4, n_validation=3, n_test=3, seed=0)
    layouts = {split: {m.tobytes() for m in mazes.maps} for split, mazes in dataset.splits.items()}
    assert sum(len(v) for v in layouts.values()) == 10  # distinct within and across splits
    assert not layouts["train"] & (layouts["test"] | layouts["validation"])
    keys = np.concatenate([mazes.layout_keys for mazes in dataset.splits.values()])
    assert len(set(keys.tolist())) == 10
    with pytest.raises(ValueError, match="distinct"):
        generate_dataset(5, "news", n_train=9, n_validation=1, n_test=1)


def test_a_larger_training_set_keeps_the_test_set_and_extends_the_training_set() -> None:
    small = generate_dataset(9, "moore", n_train=30, n_validation=10, n_test=10, seed=4)
    large = generate_dataset(9, "moore", n_train=60, n_validation=10, n_test=10, seed=4)
    np.testing.assert_array_equal(small.splits["test"].maps, large.splits["test"].maps)
    np.testing.assert_array_equal(small.splits["train"].goals, large.splits["train"].goals[:30])


@pytest.mark.parametrize("kernel", ["news", "diffdrive"])
def test_npz_round_trip_keeps_every_array_and_the_metadata(tmp_path: Path, kernel: str) -> None:
    dataset = generate_dataset(8, kernel, n_train=6, n_validation=3, n_test=2, generator="kruskal", seed=7)
    dataset.save(tmp_path / "mazes.npz")
    loaded = MazeDataset.load(tmp_path / "mazes.npz")
    assert (loaded.size, loaded.kernel, loaded.generator, loaded.seed) == (8, kernel, "kruskal", 7)
    for split, mazes in dataset.splits.items():
        for name, array in vars(mazes).items():
            again = getattr(loaded.splits[split], name)
            assert again.dtype == array.dtype, name
            np.testing.assert_array_equal(again, array)
    kernel_ = get_kernel(kernel)
    train = loaded.splits["train"]
    assert train.optimal_actions.shape == (6, kernel_.num_actions, kernel_.num_orientations, 8, 8)
    np.testing.assert_array_equal(train.goal_maps(), goal_maps(train.goals, kernel_.num_orientations, 8, 8))
    assert (train.distances[np.arange(6), train.goals[:, 0], train.goals[:, 1], train.goals[:, 2]] == 0).all()


def test_loading_a_file_of_another_schema_says_so(tmp_path: Path) -> None:
    np.savez(tmp_path / "old.npz", arr_0=np.zeros(3))
    with pytest.raises(ValueError, match="schema version"):
        MazeDataset.load(tmp_path / "old.npz")


def test_bad_options_are_refused() -> None:
    with pytest.raises(ValueError, match="kernel"):
        generate_dataset(9, "hexagonal", n_train=2)
    with pytest.raises(ValueError, match="generator"):
        generate_layouts(2, 9, "prim", np.random.default_rng(0))
    with pytest.raises(ValueError, match="size"):
        generate_layouts(2, 2, "dfs", np.random.default_rng(0))


def test_command_line_writes_a_dataset_and_reports_the_time(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    main(["--out", str(tmp_path / "m.npz"), "--size", "9", "--train", "5", "--validation", "2", "--test", "2", "--no-progress"])
    assert "generated in" in capsys.readouterr().out
    assert len(MazeDataset.load(tmp_path / "m.npz").splits["train"]) == 5


def test_a_missing_dataset_says_how_to_make_one(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match=r"not found; generate one with python -m sb3_memory.planning.data"):
        MazeDataset.load(tmp_path / "none.npz")


def test_the_command_line_makes_the_folder_it_writes_into(tmp_path: Path) -> None:
    out = tmp_path / "new" / "folder" / "mazes.npz"
    main(["--out", str(out), "--train", "4", "--validation", "2", "--test", "2", "--no-progress"])
    assert len(MazeDataset.load(out).splits["train"]) == 4
