"""What every benchmark script shares: where raw results go, what each record says about its run, and
the runner of the timing tables.

Each benchmark appends one JSON line per measurement to a new ``results/raw/<table>/<UTC time>.jsonl``
(flushed at once, so a killed run loses only the measurement in flight) and stamps every record with
the library versions, the machine and the measured commit.

The timing tables (``ppo_throughput.py``, ``gtrxl_training.py``, ``neural_map_speed.py``) share one
runner, :func:`run_alternating`, and one command line, :func:`timing_parser`: every algorithm is
measured on every env, the algorithms taking turns within a repetition.
"""

from __future__ import annotations

import argparse
import datetime as dt
import importlib.metadata
import json
import os
import platform
import subprocess
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, TextIO

RAW = Path(__file__).resolve().parent / "results" / "raw"
#: Torch threads of every timing: one thread is the fastest for these small networks on CPU.
TORCH_THREADS = 1


def versions() -> dict[str, str]:
    """Versions of Python and of the libraries that set the speed."""
    found = {"python": platform.python_version()}
    for name in ("torch", "stable_baselines3", "sb3_contrib", "gymnasium", "sb3_memory", "numpy"):
        try:
            found[name] = importlib.metadata.version(name.replace("_", "-"))
        except importlib.metadata.PackageNotFoundError:
            module = __import__(name)
            found[name] = str(getattr(module, "__version__", "unknown"))
    return found


def machine() -> dict[str, Any]:
    """What the timings ran on."""
    processor = platform.processor()
    if not processor and Path("/proc/cpuinfo").exists():
        # platform.processor() is empty on most Linux systems; the model name says more.
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                processor = line.split(":", 1)[1].strip()
                break
    return {"platform": platform.platform(), "processor": processor, "cpu_count": os.cpu_count()}


def source() -> dict[str, Any]:
    """The code that was measured: the git commit and whether the package or benchmarks had edits."""
    root = Path(__file__).resolve().parent.parent

    def git(*args: str) -> str:
        try:
            return subprocess.run(["git", *args], cwd=root, capture_output=True, text=True, check=True).stdout.strip()
        except (OSError, subprocess.CalledProcessError):
            return ""

    return {
        "git_commit": git("rev-parse", "HEAD") or None,
        "dirty": bool(git("status", "--porcelain", "sb3_memory", "benchmarks")),
    }


def utc_now() -> str:
    """The current UTC time, to the second (ISO 8601)."""
    return dt.datetime.now(dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")


def new_results_file(out: Path) -> Path:
    """A file name no other run has: the UTC time, with a suffix if two runs start in one second."""
    out.mkdir(parents=True, exist_ok=True)
    stem = dt.datetime.now(dt.timezone.utc).strftime("%Y%m%dT%H%M%SZ")
    path = out / f"{stem}.jsonl"
    suffix = 1
    while path.exists():
        path = out / f"{stem}-{suffix}.jsonl"
        suffix += 1
    return path


def append_record(file: TextIO, record: dict[str, Any]) -> None:
    """Write ``record`` as one JSON line and make it durable at once."""
    file.write(json.dumps(record, sort_keys=True) + "\n")
    # Flushed at once so that a killed run keeps every finished measurement.
    file.flush()
    os.fsync(file.fileno())


def stamp() -> dict[str, Any]:
    """What every record of a run says about it: versions, machine, measured commit and torch threads."""
    import torch as th

    return {"versions": versions(), "machine": machine(), "source": source(), "torch_threads": th.get_num_threads()}


#: ``measure(algo, env_id, timesteps, seed) -> metrics``: one timed measurement; the metrics (JSON
#: values, ``seconds`` among them) become fields of its record.
Measure = Callable[[str, str, int, int], dict[str, Any]]


def run_alternating(
    measure: Measure,
    *,
    table: str,
    algos: Sequence[str],
    envs: Sequence[str],
    reps: int,
    timesteps: int,
    out: Path,
    config: Callable[[str], dict[str, Any]],
    seed: int = 0,
    kind: str | None = None,
    log: Callable[[str], None] = print,
) -> Path:
    """Measure every algorithm on every env ``reps`` times; append each record as it is measured.

    Within a repetition the algorithms take turns (env by env), so that a change of machine load hits
    all of them alike; the tables pair measurements within a repetition. Repetition ``r`` uses seed
    ``seed + r`` for every algorithm. Torch runs on :data:`TORCH_THREADS` threads.

    :param measure: times one measurement (:data:`Measure`).
    :param table: the table name written in each record.
    :param algos: the names ``measure`` takes.
    :param envs: env ids.
    :param reps: repetitions.
    :param timesteps: the budget of each measurement, passed to ``measure``.
    :param out: folder of the raw results; a new ``<UTC time>.jsonl`` is created in it.
    :param config: ``config(algo)``: the settings of an algorithm's measurement, written in its record.
    :param seed: seed of the first repetition.
    :param kind: the record kind, where a table has several (None writes none).
    :param log: receives one line per measurement, then the file written.
    :return: the path of the raw results file. Each record holds ``table``, ``kind`` (if given),
        ``env_id``, ``algo``, ``rep``, ``seed``, ``timesteps``, the metrics, ``config``, the
        :func:`stamp` and ``started_at`` (the run's start).
    """
    import torch as th

    th.set_num_threads(TORCH_THREADS)
    path = new_results_file(out)
    started_at, run_stamp = utc_now(), stamp()
    head = {"table": table} if kind is None else {"table": table, "kind": kind}
    total, done, wall_start = reps * len(envs) * len(algos), 0, time.perf_counter()
    with path.open("a", encoding="utf-8") as file:
        for rep in range(reps):
            for env_id in envs:
                for algo in algos:
                    metrics = measure(algo, env_id, timesteps, seed + rep)
                    point = {"env_id": env_id, "algo": algo, "rep": rep, "seed": seed + rep, "timesteps": timesteps}
                    record = {**head, **point, **metrics, "config": config(algo), **run_stamp, "started_at": started_at}
                    append_record(file, record)
                    done += 1
                    summary = ", ".join(f"{key} {value:,.4g}" for key, value in metrics.items() if isinstance(value, float))
                    log(f"[{done}/{total}] rep {rep} {env_id:<28} {algo:<30} {summary}")
    log(f"wrote {path} ({done} measurements, {time.perf_counter() - wall_start:.0f} s)")
    return path


def timing_parser(
    doc: str,
    *,
    table: str,
    algos: Sequence[str],
    timesteps: int,
    quick: tuple[int, int],
    envs: Sequence[str] | None = None,
    reps: int = 3,
    default_algos: Sequence[str] | None = None,
) -> argparse.ArgumentParser:
    """The command line of a timing table: ``--reps --timesteps --quick --seed --envs --algos --out``.

    :param doc: the script's docstring (its first paragraph describes the script).
    :param table: the table (the default ``--out`` is its raw folder).
    :param algos: the choices and default of ``--algos``.
    :param timesteps: the default ``--timesteps``.
    :param quick: ``(reps, timesteps)`` of ``--quick``; :func:`timing_budget` applies it.
    :param envs: the default ``--envs``; None for a table of one env (no ``--envs`` option).
    :param reps: the default ``--reps``.
    :param default_algos: the default ``--algos`` (default: all of ``algos``).
    """
    parser = argparse.ArgumentParser(description=doc.split("\n\n")[0])
    parser.add_argument("--reps", type=int, default=reps, help=f"repetitions of every measurement (default {reps})")
    parser.add_argument("--timesteps", type=int, default=timesteps, help=f"env steps per measurement (default {timesteps})")
    parser.add_argument("--quick", action="store_true", help=f"smoke test: {quick[0]} repetition(s) of {quick[1]} steps")
    parser.add_argument("--seed", type=int, default=0, help="seed of the first repetition (default 0)")
    if envs is not None:
        parser.add_argument("--envs", nargs="+", default=list(envs), help=f"env ids (default {' '.join(envs)})")
    chosen = list(algos if default_algos is None else default_algos)
    shown = "all" if default_algos is None else ", ".join(chosen)
    parser.add_argument("--algos", nargs="+", default=chosen, choices=list(algos), help=f"what to measure (default {shown})")
    parser.add_argument("--out", type=Path, default=RAW / table, help=f"raw results folder (default results/raw/{table})")
    parser.set_defaults(quick_budget=quick)
    return parser


def timing_budget(args: argparse.Namespace) -> tuple[int, int]:
    """``(reps, timesteps)`` of a :func:`timing_parser` command line: ``--quick``'s, or ``--reps`` and ``--timesteps``."""
    if args.quick:
        return args.quick_budget
    if args.reps < 1 or args.timesteps < 1:
        raise SystemExit(f"--reps and --timesteps must be at least 1, got {args.reps} and {args.timesteps}")
    return args.reps, args.timesteps
