"""Helpers every table builder shares: reading raw runs, bootstrap intervals, markdown and CSV.

Nothing here depends on the time of regeneration: bootstrap intervals (rliable's stratified bootstrap)
start from a fixed seed in every call, so the same raw files always give byte-identical tables.
"""

from __future__ import annotations

import csv
import functools
import io
import json
import warnings
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

#: Bootstrap resamples per interval (rliable's ``reps``) and the seed each interval starts from.
BOOTSTRAP_RESAMPLES = 10_000
BOOTSTRAP_SEED = 0
#: Coverage of every interval.
BOOTSTRAP_CONFIDENCE = 0.95
#: The line of a table's markdown after which the part the README shows begins.
README_EXCERPT = "<!-- readme excerpt -->"
#: Where a table's README excerpt ends, when it does not run to the end of the table.
README_EXCERPT_END = "<!-- /readme excerpt -->"


def load_records(folder: Path) -> list[tuple[str, dict[str, Any]]]:
    """Every record of every ``*.jsonl`` file in ``folder``, as ``(file stem, record)``, in file order.

    The file stem identifies the run, so that repetitions are only paired within one run. A last line
    that is not valid JSON is a record still being written (a run in flight, or one killed while
    writing) and is left out, as :func:`harness.done_cells` leaves it out; a broken line before the
    last one is a damaged file and raises a ``ValueError`` naming it.
    """
    records = []
    for path in sorted(folder.glob("*.jsonl")):
        lines = enumerate(path.read_text(encoding="utf-8").splitlines(), start=1)
        numbered = [(number, line) for number, line in lines if line.strip()]
        for number, line in numbered:
            try:
                records.append((path.stem, json.loads(line)))
            except json.JSONDecodeError as error:
                if number == numbered[-1][0]:
                    break
                raise ValueError(f"{path}: line {number} is not valid JSON ({error}); remove or repair it") from error
    return records


def _rliable() -> tuple[ModuleType, ModuleType]:
    """``rliable.library`` and ``rliable.metrics``, imported at the first interval (they pull in arch and statsmodels)."""
    try:
        from rliable import library, metrics
    except ImportError as error:  # pragma: no cover - depends on the environment
        raise ImportError(
            "the results tables need rliable for their bootstrap intervals: pip install rliable (the dev extra)"
        ) from error
    return library, metrics


def _stratified_bootstrap(values: Sequence[float], statistic: str) -> tuple[float, float, float]:
    """rliable's ``metrics.<statistic>`` of ``values`` and its 95% percentile interval from rliable's stratified bootstrap.

    The values are the runs (seeds) of one task: rliable's ``(num_runs, num_tasks)`` score matrix with one
    column, so the stratified bootstrap resamples the runs, :data:`BOOTSTRAP_RESAMPLES` times.

    rliable 1.2 draws the resampled run indices from NumPy's global random state (``np.random.choice``),
    not from the ``random_state`` it hands to arch; so each call seeds the global state with
    :data:`BOOTSTRAP_SEED` (and passes a fresh ``RandomState(BOOTSTRAP_SEED)`` for whatever arch draws)
    and restores the caller's global state afterwards. Every interval thus depends on its own values
    only: adding a row to a table changes no other row, and a regeneration is byte-identical.

    :return: ``(estimate, low, high)``; a single value is its own interval.
    """
    array = np.asarray(values, dtype=np.float64)
    if array.ndim != 1 or array.size == 0:
        raise ValueError(f"need a non-empty 1-D sequence of values, got shape {array.shape}")
    if array.size == 1:
        value = float(array[0])
        return value, value, value
    return _stratified_bootstrap_of(tuple(array.tolist()), statistic)


@functools.lru_cache(maxsize=4096)
def _stratified_bootstrap_of(values: tuple[float, ...], statistic: str) -> tuple[float, float, float]:
    """The body of :func:`_stratified_bootstrap` for two values or more, memoised.

    The result depends on the values only, and arch resamples in a Python loop (a fraction of a second
    per interval), so a table regenerated twice in one process pays once.
    """
    array = np.asarray(values, dtype=np.float64)
    library, metrics = _rliable()
    aggregate: Callable[[np.ndarray], float] = getattr(metrics, statistic)
    saved = np.random.get_state()
    try:
        np.random.seed(BOOTSTRAP_SEED)
        with warnings.catch_warnings():
            # arch deprecates the RandomState keyword rliable passes on; the values are the same.
            warnings.filterwarnings("ignore", message="random_state is deprecated", category=FutureWarning)
            points, intervals = library.get_interval_estimates(
                {"values": array.reshape(-1, 1)},
                lambda scores: np.array([aggregate(scores)]),
                method="percentile",
                reps=BOOTSTRAP_RESAMPLES,
                confidence_interval_size=BOOTSTRAP_CONFIDENCE,
                random_state=np.random.RandomState(BOOTSTRAP_SEED),
            )
    finally:
        np.random.set_state(saved)
    low, high = intervals["values"][:, 0]
    return float(points["values"][0]), float(low), float(high)


def bootstrap_mean(values: Sequence[float]) -> tuple[float, float, float]:
    """Mean and 95% interval of the mean: rliable's stratified percentile bootstrap over the runs.

    Deterministic: a fresh fixed seed per call (see :func:`_stratified_bootstrap`).

    :return: ``(mean, low, high)``; for a single value, ``(value, value, value)``.
    """
    return _stratified_bootstrap(values, "aggregate_mean")


def bootstrap_iqm(values: Sequence[float]) -> tuple[float, float, float]:
    """Interquartile mean (the mean of the middle 50%, rliable's ``aggregate_iqm``) and its 95% interval.

    Deterministic like :func:`bootstrap_mean`. With fewer than four values nothing is trimmed, so the
    IQM is the mean.

    :return: ``(iqm, low, high)``; for a single value, ``(value, value, value)``.
    """
    return _stratified_bootstrap(values, "aggregate_iqm")


def bootstrap_probability_of_improvement(x: Sequence[float], y: Sequence[float]) -> tuple[float, float, float]:
    """``P(X > Y)`` of a run of X against a run of Y (ties count half; rliable's ``probability_of_improvement``,
    the Mann-Whitney U over ``n_x * n_y``) and its 95% interval, resampling the runs of X and of Y.

    Deterministic like :func:`bootstrap_mean`. :return: ``(probability, low, high)``.
    """
    first, second = (np.asarray(v, dtype=np.float64).reshape(-1, 1) for v in (x, y))
    if first.size == 0 or second.size == 0:
        raise ValueError("need at least one run on each side")
    library, metrics = _rliable()
    saved = np.random.get_state()
    try:
        np.random.seed(BOOTSTRAP_SEED)
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message="random_state is deprecated", category=FutureWarning)
            points, intervals = library.get_interval_estimates(
                {"pair": (first, second)},
                metrics.probability_of_improvement,
                method="percentile",
                reps=BOOTSTRAP_RESAMPLES,
                confidence_interval_size=BOOTSTRAP_CONFIDENCE,
                random_state=np.random.RandomState(BOOTSTRAP_SEED),
            )
    finally:
        np.random.set_state(saved)
    low, high = np.asarray(intervals["pair"]).reshape(-1)[:2]
    return float(np.asarray(points["pair"]).reshape(-1)[0]), float(low), float(high)


def distinct(values: Iterable[Any]) -> str:
    """The distinct values, in first-seen order, joined for a table header."""
    seen: dict[str, None] = {}
    for value in values:
        seen.setdefault(json.dumps(value, sort_keys=True) if isinstance(value, (dict, list)) else str(value), None)
    return ", ".join(seen)


def markdown_table(header: Sequence[str], rows: Iterable[Sequence[str]], align: str) -> list[str]:
    """A GitHub markdown table; ``align`` has one ``l`` or ``r`` per column."""
    rule = ["---:" if a == "r" else ":---" for a in align]
    lines = ["| " + " | ".join(header) + " |", "| " + " | ".join(rule) + " |"]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    return lines


def write_text(path: Path, text: str) -> None:
    """Write with ``\\n`` line ends whatever the platform (byte-identical tables)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", encoding="utf-8", newline="\n") as file:
        file.write(text)


def csv_text(header: Sequence[str], rows: Iterable[Sequence[Any]]) -> str:
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(header)
    writer.writerows(rows)
    return buffer.getvalue()


def number(value: float) -> str:
    """Six significant digits in the CSV: far more than the timings' precision, and stable."""
    return f"{value:.6g}"


def ordered(found: Iterable[str], preferred: Sequence[str]) -> list[str]:
    """``preferred`` names first, in that order, then any other name sorted."""
    found_set = set(found)
    return [name for name in preferred if name in found_set] + sorted(found_set - set(preferred))


def paired_ratios(
    paired: dict[tuple[str, str, int], dict[str, float]],
    envs: Sequence[str],
    ratios: Sequence[tuple[str, str, float | None]],
    csv_quantity: str,
) -> tuple[list[list[str]], list[list[Any]]]:
    """Rows of a ratio table: per env and ``(numerator, denominator, target)``, the mean ratio.

    Each ratio is formed within one ``(run, env, repetition)`` of ``paired`` (both measured in the same
    process, back to back), then averaged with a bootstrap interval; ``met`` compares the mean with the
    target (``>=``).

    :param paired: ``(run, env, rep) -> {name: value}``.
    :param csv_quantity: the first CSV column of these rows.
    :return: markdown rows (env, ratio, n, mean, CI, target, met) and CSV rows.
    """
    rows: list[list[str]] = []
    csv_rows: list[list[Any]] = []
    for env_id in envs:
        for numerator, denominator, target in ratios:
            values = [
                by_name[numerator] / by_name[denominator]
                for (_, env, _), by_name in sorted(paired.items())
                if env == env_id and numerator in by_name and denominator in by_name
            ]
            if not values:
                continue
            mean, low, high = bootstrap_mean(values)
            target_text = "" if target is None else f">= {target:g}"
            met = "" if target is None else ("yes" if mean >= target else "no")
            name = f"{numerator} / {denominator}"
            rows.append([f"`{env_id}`", name, str(len(values)), f"{mean:.3f}", f"[{low:.3f}, {high:.3f}]", target_text, met])
            csv_rows.append([csv_quantity, env_id, name, len(values), number(mean), number(low), number(high), target_text, met])
    return rows, csv_rows


# --- what every table's header and files share ------------------------------------------------------


def load_table(raw: Path, table: str, kind: str | None = None) -> list[tuple[str, dict[str, Any]]]:
    """The ``(run, record)`` pairs of ``raw/<table>/`` (:func:`load_records`), only those of ``kind`` if given.

    :raises FileNotFoundError: there is no such record.
    """
    records = [(run, record) for run, record in load_records(raw / table) if kind is None or record.get("kind") == kind]
    if not records:
        raise FileNotFoundError(f"no raw results in {raw / table}")
    return records


def generated_line(table: str, counts: str, scripts: Sequence[str] | None = None) -> str:
    """The line that says where a table comes from: the raw folder, what it holds (``counts``) and how to rerun it.

    :param scripts: the scripts that write the raw runs (default ``<table>.py``).
    """
    rerun = " and ".join(f"`python benchmarks/{script}`" for script in scripts or [f"{table}.py"])
    return (
        f"Generated by `python benchmarks/regenerate.py` from the raw runs in `raw/{table}/` ({counts}). "
        f"Do not edit by hand; rerun {rerun}, then regenerate."
    )


def budgets_line(table: str) -> str:
    """What a learning table's budgets are: each budget run is a section of its own, and ``--full`` is the thesis's scale."""
    return (
        f"- Budgets: `--quick` (minutes), the default (the scale written in `python benchmarks/{table}.py --help`) and "
        "`--full` (the thesis's scale, where it states one; days on 2 cores): each run budget is a section of its own."
    )


def bootstrap_text() -> str:
    """How every interval is drawn: the resamples and the seed."""
    return f"{BOOTSTRAP_RESAMPLES:,} resamples, seed {BOOTSTRAP_SEED}"


def machine_text(records: Sequence[dict[str, Any]]) -> str:
    """The processors and CPU counts the records ran on."""
    processors = distinct(r["machine"].get("processor", "") for r in records)
    return f"{processors}; {distinct(r['machine'].get('cpu_count') for r in records)} CPU(s)"


def versions_text(records: Sequence[dict[str, Any]]) -> str:
    """Every distinct set of library versions of the records (one per environment the runs were made in)."""
    sets = {json.dumps(r["versions"], sort_keys=True): r["versions"] for r in records}
    return "; ".join(", ".join(f"{name} {version}" for name, version in sorted(found.items())) for found in sets.values())


def write_table(
    out: Path, table: str, lines: Sequence[str], csv_header: Sequence[str], csv_rows: Iterable[Sequence[Any]]
) -> list[Path]:
    """Write ``<out>/<table>.md`` (the lines) and ``<out>/<table>.csv``; return both paths."""
    md_path, csv_path = out / f"{table}.md", out / f"{table}.csv"
    write_text(md_path, "\n".join(lines))
    write_text(csv_path, csv_text(csv_header, csv_rows))
    return [md_path, csv_path]


def interval_cells(values: Sequence[float]) -> tuple[tuple[float, float, float], list[str]]:
    """:func:`bootstrap_mean` of the values, and its three CSV cells."""
    mean, low, high = bootstrap_mean(values)
    return (mean, low, high), [number(mean), number(low), number(high)]


def fps_rows(
    fps: dict[tuple[str, str], list[float]], envs: Sequence[str], algos: Sequence[str]
) -> tuple[list[list[str]], list[list[Any]]]:
    """Rows of an fps table: per env and algorithm measured, the mean fps and its interval.

    :param fps: ``(env, algo) -> fps of every measurement``.
    :return: markdown rows (env, algorithm, n, fps, CI) and CSV rows (``fps``, env, algo, n, mean, low, high, "", "").
    """
    rows: list[list[str]] = []
    csv_rows: list[list[Any]] = []
    for env_id in envs:
        for algo in algos:
            values = fps.get((env_id, algo))
            if not values:
                continue
            (mean, low, high), cells = interval_cells(values)
            rows.append([f"`{env_id}`", algo, str(len(values)), f"{mean:,.0f}", f"[{low:,.0f}, {high:,.0f}]"])
            csv_rows.append(["fps", env_id, algo, len(values), *cells, "", ""])
    return rows, csv_rows
