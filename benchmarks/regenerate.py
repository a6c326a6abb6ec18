"""Rebuild every results table from the raw results only.

Each table has one builder in :data:`TABLES` that reads ``<raw>/<table>/*.jsonl`` and writes
``<out>/<table>.md`` and ``<out>/<table>.csv``. Nothing is typed by hand and nothing depends on the
time of regeneration: bootstrap intervals use a fixed seed, so regenerating the same raw files gives
byte-identical tables.

Run (from the repository root)::

    python benchmarks/regenerate.py                              # raw: benchmarks/results/raw
    python benchmarks/regenerate.py --raw DIR --out DIR          # e.g. on a test fixture

Intervals come from rliable, plots from matplotlib (both in the ``dev`` extra).
"""

from __future__ import annotations

import argparse
import re
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path

from result_tables import README_EXCERPT, README_EXCERPT_END, write_text
from result_tables.cemrl import build_cemrl
from result_tables.distill import build_distill
from result_tables.env_speed import build_env_speed
from result_tables.exploration_study import build_exploration_study
from result_tables.gtrxl import build_gtrxl
from result_tables.gtrxl_sample_efficiency import build_gtrxl_sample_efficiency
from result_tables.localization import build_localization
from result_tables.neural_map_doom import build_neural_map_doom
from result_tables.neural_map_goal_search import build_neural_map_goal_search
from result_tables.neural_map_speed import build_neural_map_speed
from result_tables.numpad import build_numpad
from result_tables.planning import build_planning
from result_tables.planning_agent import build_planning_agent
from result_tables.planning_first_person import build_planning_first_person
from result_tables.planning_sweep import build_planning_sweep
from result_tables.ppo_throughput import build_ppo_throughput
from result_tables.rl2_metaworld import build_rl2_metaworld
from result_tables.slam import build_slam
from result_tables.slam_agent import build_slam_agent
from result_tables.training_profile import build_training_profile

RESULTS = Path(__file__).resolve().parent / "results"

# One builder per table: reads ``<raw>/<table>/`` and writes ``<out>/<table>.*``.
TABLES: dict[str, Callable[[Path, Path], list[Path]]] = {
    "ppo_throughput": build_ppo_throughput,
    "env_speed": build_env_speed,
    "rl2_metaworld": build_rl2_metaworld,
    "gtrxl": build_gtrxl,
    "gtrxl_sample_efficiency": build_gtrxl_sample_efficiency,
    "neural_map_goal_search": build_neural_map_goal_search,
    "neural_map_speed": build_neural_map_speed,
    "neural_map_doom": build_neural_map_doom,
    "planning": build_planning,
    "distill": build_distill,
    "planning_sweep": build_planning_sweep,
    "planning_first_person": build_planning_first_person,
    "planning_agent": build_planning_agent,
    "slam": build_slam,
    "slam_agent": build_slam_agent,
    "cemrl": build_cemrl,
    "localization": build_localization,
    "training_profile": build_training_profile,
    "exploration_study": build_exploration_study,
    "numpad": build_numpad,
}


def regenerate(raw: Path, out: Path, tables: Iterable[str] | None = None) -> list[Path]:
    """Rebuild the tables that have raw results; return the files written.

    :param raw: folder holding ``<table>/*.jsonl``.
    :param out: folder of the tables.
    :param tables: names from :data:`TABLES` (default: all).
    """
    written = []
    for name in tables or TABLES:
        if not any((raw / name).glob("*.jsonl")):
            print(f"{name}: no raw results in {raw / name}, skipped")
            continue
        for path in TABLES[name](raw, out):
            print(f"{name}: wrote {path}")
            written.append(path)
    return written


README = Path(__file__).resolve().parent.parent / "README.md"


def update_readme(readme: Path, out: Path) -> bool:
    """Copy the ratio section of each regenerated table into the README.

    The README marks the place of a table with ``<!-- table:NAME -->`` and ``<!-- /table:NAME -->``;
    what stands between them is replaced by the part of ``<out>/NAME.md`` after its
    :data:`README_EXCERPT` line (up to a :data:`README_EXCERPT_END` line, if there is one), and a
    link to the whole table.

    :return: whether the README changed.
    """
    text = original = readme.read_text(encoding="utf-8")
    for name in TABLES:
        table = out / f"{name}.md"
        begin, end = f"<!-- table:{name} -->", f"<!-- /table:{name} -->"
        if not table.exists() or begin not in text or end not in text:
            continue
        body = table.read_text(encoding="utf-8")
        if README_EXCERPT not in body:
            continue
        section = body.split(README_EXCERPT, 1)[1].split(README_EXCERPT_END, 1)[0].strip()
        relative = table.resolve().relative_to(readme.resolve().parent)
        # A table's plots are linked next to the table; from the README they lie in the table's folder.
        section = re.sub(r"\]\(([\w.-]+\.png)\)", rf"]({relative.parent.as_posix()}/\1)", section)
        snippet = (
            f"{section}\n\nThe whole table, with its setting and machine: [`{relative}`]({relative}), regenerated from raw runs."
        )
        head, rest = text.split(begin, 1)
        text = f"{head}{begin}\n{snippet}\n{end}{rest.split(end, 1)[1]}"
    if text != original:
        write_text(readme, text)
    return text != original


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--raw", type=Path, default=RESULTS / "raw", help="raw results folder (default benchmarks/results/raw)")
    parser.add_argument("--out", type=Path, default=RESULTS, help="tables folder (default benchmarks/results)")
    parser.add_argument("--tables", nargs="+", choices=sorted(TABLES), help="tables to rebuild (default all)")
    parser.add_argument(
        "--readme",
        default=None,
        help="README to copy the excerpts into ('' for none; default: the repository's README when --out is "
        "benchmarks/results, none otherwise, so that tables built elsewhere never overwrite its excerpts)",
    )
    args = parser.parse_args(argv)
    regenerate(args.raw, args.out, args.tables)
    readme = args.readme if args.readme is not None else str(README) if args.out.resolve() == RESULTS.resolve() else ""
    if readme and Path(readme).is_file() and update_readme(Path(readme), args.out):
        print(f"updated {readme}")


if __name__ == "__main__":
    main()
