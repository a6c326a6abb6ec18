"""``sb3-memory bench`` and ``sb3-memory regenerate``: run the scripts of ``benchmarks/`` in a clone.

A script that produces a results table declares it with a module-level ``TABLE = "name"``, which
:func:`bench_tables` reads without importing the script.
"""

from __future__ import annotations

import argparse
import ast
import re
import subprocess
import sys
from pathlib import Path

from sb3_memory.cli.common import UsageError


def find_benchmarks(package_dir: Path | None = None) -> Path:
    """The repository's ``benchmarks`` folder, next to the package folder.

    :param package_dir: the ``sb3_memory`` folder (default: this package's).
    :raises UsageError: the folder is not there (an install from a wheel has no benchmarks).
    """
    package_dir = package_dir or Path(__file__).resolve().parent.parent  # this file is sb3_memory/cli/bench.py
    folder = package_dir.parent / "benchmarks"
    if not (folder / "regenerate.py").is_file():
        raise UsageError(
            f"the benchmarks are not next to the package ({folder} has no regenerate.py): bench and regenerate run "
            "from a clone of the sb3-memory repository installed in place (pip install -e . in the clone)"
        )
    return folder


def bench_tables(folder: Path) -> dict[str, tuple[list[str], str]]:
    """The tables the benchmark scripts produce: name -> (scripts, in run order; description).

    Every ``benchmarks/<script>.py`` that produces a table says so with a module-level ``TABLE = "name"``
    (``gtrxl`` has two scripts); the description is the first line of each script's docstring.

    :param folder: the benchmarks folder (:func:`find_benchmarks`).
    """
    tables: dict[str, tuple[list[str], str]] = {}
    for script in sorted(folder.glob("*.py")):
        tree = ast.parse(script.read_text(encoding="utf-8"))
        names = [
            node.value.value
            for node in tree.body
            if isinstance(node, ast.Assign)
            and any(isinstance(target, ast.Name) and target.id == "TABLE" for target in node.targets)
            and isinstance(node.value, ast.Constant)
            and isinstance(node.value.value, str)
        ]
        if not names:
            continue
        description = (ast.get_docstring(tree) or "").split("\n", 1)[0].rstrip(".")
        scripts, descriptions = tables.get(names[0], ([], ""))
        tables[names[0]] = ([*scripts, script.name], f"{descriptions}; {description}" if descriptions else description)
    return tables


def supports_full(script: Path) -> bool:
    """Whether a benchmark script has a ``--full`` budget (it declares the option)."""
    return re.search(r"""["']--full["']""", script.read_text(encoding="utf-8")) is not None


def _run_script(folder: Path, script: str, options: list[str]) -> int:
    command = [sys.executable, script, *options]
    print(f"$ cd {folder} && {' '.join(['python', script, *options])}", flush=True)
    return subprocess.run(command, cwd=folder, check=False).returncode


def cmd_bench(args: argparse.Namespace, extra: list[str]) -> int:
    """``sb3-memory bench``: see :func:`sb3_memory.cli.build_parser`."""
    folder = find_benchmarks()
    tables = bench_tables(folder)
    if args.list:
        width = max(map(len, tables))
        for name, (scripts, description) in tables.items():
            print(f"{name:<{width}}  {description} ({', '.join(scripts)})")
        return 0
    if args.table is None:
        raise UsageError("name a table to run: sb3-memory bench TABLE [--quick]; sb3-memory bench --list shows them")
    if args.table not in tables:
        raise UsageError(f"unknown table {args.table!r}; the tables are {', '.join(tables)} (sb3-memory bench --list)")
    scripts, _ = tables[args.table]
    if args.full:
        lacking = [script for script in scripts if not supports_full(folder / script)]
        if lacking:
            raise UsageError(
                f"{', '.join(lacking)} has no --full budget: its default budget is the largest it runs "
                f"(sb3-memory bench {args.table}), and --quick takes a few minutes"
            )
    options = (["--quick"] if args.quick else []) + (["--full"] if args.full else []) + extra
    for script in scripts:
        code = _run_script(folder, script, options)
        if code != 0:
            return code
    print(f"Raw results are in {folder / 'results' / 'raw'}; rebuild the table with: sb3-memory regenerate --tables {args.table}")
    return 0


def cmd_regenerate(args: argparse.Namespace, extra: list[str]) -> int:
    """``sb3-memory regenerate``: run ``benchmarks/regenerate.py`` with any of its options."""
    return _run_script(find_benchmarks(), "regenerate.py", extra)
