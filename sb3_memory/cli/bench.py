"""``sb3-memory bench`` and ``sb3-memory regenerate``: run the scripts of ``benchmarks/`` in a clone.

A script that produces a results table declares it with a module-level ``TABLE = "name"``, which
:func:`bench_tables` reads without importing the script. Whether a script has a thesis-scale
``--full`` budget, :func:`supports_full` reads from the script's own ``--help``.
"""

from __future__ import annotations

import argparse
import ast
import re
import subprocess
import sys
from collections.abc import Sequence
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
    """Whether a benchmark script has a ``--full`` budget: its argument parser lists the option in ``--help``.

    :param script: a ``benchmarks/<script>.py``, run with ``--help`` in its folder (its imports take seconds).
    :raises UsageError: the script's ``--help`` fails.
    """
    command = [sys.executable, script.name, "--help"]
    result = subprocess.run(command, cwd=script.parent, capture_output=True, text=True, check=False)
    if result.returncode != 0:
        raise UsageError(f"{script.name} --help failed (exit status {result.returncode}): {result.stderr.strip()[-500:]}")
    # An option line of argparse's help: "  --full  ..." (or "  -f, --full ...").
    return re.search(r"^\s+(?:-\w+, )?--full\b", result.stdout, re.MULTILINE) is not None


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
    return run_table(folder, args.table, quick=args.quick, full=args.full, options=extra)


def run_table(folder: Path, table: str, *, quick: bool = False, full: bool = False, options: Sequence[str] = ()) -> int:
    """Run the scripts of one table in order; the exit status of the first that fails, else 0.

    :param folder: the benchmarks folder (:func:`find_benchmarks`).
    :param table: a table of :func:`bench_tables`.
    :param quick: pass ``--quick`` to every script.
    :param full: pass ``--full`` to every script; checked first, so that no script starts unless all have it.
    :param options: further options for every script.
    :raises UsageError: an unknown table, or ``full`` where a script has no ``--full`` budget.
    """
    tables = bench_tables(folder)
    if table not in tables:
        raise UsageError(f"unknown table {table!r}; the tables are {', '.join(tables)} (sb3-memory bench --list)")
    scripts, _ = tables[table]
    if full:
        lacking = [script for script in scripts if not supports_full(folder / script)]
        if lacking:
            have = "has" if len(lacking) == 1 else "have"
            raise UsageError(
                f"--full: {', '.join(lacking)} {have} no --full budget (no --full in --help), so {table} has no "
                f"thesis-scale run: sb3-memory bench {table} runs its default budget, --quick a few minutes"
            )
    arguments = (["--quick"] if quick else []) + (["--full"] if full else []) + list(options)
    for script in scripts:
        code = _run_script(folder, script, arguments)
        if code != 0:
            return code
    if "--out" in options or any(option.startswith("--out=") for option in options):
        # The scripts wrote where --out said; regenerate reads results/raw unless told otherwise.
        print(
            f"Raw results are in the --out folder; to build a table from them, put them in DIR/{table}/ and run: "
            f"sb3-memory regenerate --raw DIR --out DIR --tables {table}"
        )
    else:
        print(f"Raw results are in {folder / 'results' / 'raw'}; rebuild the table with: sb3-memory regenerate --tables {table}")
    return 0


def cmd_regenerate(args: argparse.Namespace, extra: list[str]) -> int:
    """``sb3-memory regenerate``: run ``benchmarks/regenerate.py`` with any of its options."""
    return _run_script(find_benchmarks(), "regenerate.py", extra)
