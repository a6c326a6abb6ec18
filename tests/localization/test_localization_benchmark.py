"""The localization benchmark's first-person views cells: AML and ANL run on the views, the ANL trained once per seed."""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from benchmark_scripts import load_benchmark  # tests/ holds the loader of the scripts

localization = load_benchmark("localization")
VIEWS = dict(size=7, landmarks=[5, 0], seeds=[0], train_steps=2, episodes=4, n_envs=4)


def test_views_cells_hold_every_method_and_the_anl_cells_go_seed_by_seed() -> None:
    views_config = localization.ViewsConfig(size=15, landmarks=(10, 0), seeds=(0, 1))
    groups = dict(localization.cells(localization.Config(sizes=(7,), anl_steps=(1,)), [], views_config))
    views = groups["views"]
    policies = {cell.policy for cell in views}
    assert {"AML (views, CNN) n_l=5 n_g=5 n_m=10", "AML (views, CNN) n_l=5 n_g=1 n_m=10", "ANL (views, CNN)"} <= policies
    anl = [(cell.seed, cell.env_id) for cell in views if cell.policy == "ANL (views, CNN)"]
    assert anl == [(0, "maze15-landmarks10"), (0, "maze15-landmarks0"), (1, "maze15-landmarks10"), (1, "maze15-landmarks0")]


def test_aml_and_anl_localize_from_views_and_the_anl_trains_once_per_seed() -> None:
    cell = localization.Cell("maze7-landmarks5", "AML (views, CNN) n_l=1 n_g=1 n_m=5", 0, 0)
    aml = localization.run_cell(cell, VIEWS)
    assert set(aml["by_colours"]) == {"seen", "unseen"}
    assert all(result["episodes"] == 4 for result in aml["by_colours"].values())
    localization._views_anl.cache_clear()
    first = localization.run_cell(localization.Cell("maze7-landmarks5", "ANL (views, CNN)", 0, 256), VIEWS)
    second = localization.run_cell(localization.Cell("maze7-landmarks0", "ANL (views, CNN)", 0, 256), VIEWS)
    assert localization._views_anl.cache_info().hits == 1  # the second landmark count reused the first's ANL
    assert first["anl_train_seconds"] == second["anl_train_seconds"] > 0
    assert all(0.0 <= r["accuracy"] <= 1.0 for r in [*first["by_colours"].values(), *second["by_colours"].values()])
