"""The ``sb3-memory`` command: train and evaluate memory policies, run the benchmark tables.

``sb3-memory train --env sb3_memory/CueRecall-v0 --baseline`` trains :class:`~sb3_memory.MemoryPPO`
with the env's shipped hyperparameters (:mod:`sb3_memory.hyperparams`), beside feed-forward PPO,
and writes a run folder:

* ``model.zip`` (and ``baseline_ppo.zip``) — the final models, each saved atomically;
* ``checkpoints/`` — periodic checkpoints; ``tensorboard/`` — SB3's logs and the memory scalars;
* ``learning_curve.csv`` / ``learning_curve.png`` — episode return and success against env steps;
* ``config.yml`` — the env, seed and hyperparameters, which ``evaluate`` reads back.

``sb3-memory evaluate RUN/model.zip --test-split``, ``sb3-memory bench --list``,
``sb3-memory regenerate`` and ``sb3-memory planning-data`` (maze datasets of
:mod:`sb3_memory.planning.data`) do the rest; ``sb3-memory COMMAND --help`` shows each one's options.

This module holds the argument parser and :func:`main`; each command lives in its own module:
:mod:`~sb3_memory.cli.train` (with :mod:`~sb3_memory.cli.curve`), :mod:`~sb3_memory.cli.evaluate`,
:mod:`~sb3_memory.cli.bench`, and :mod:`~sb3_memory.cli.common` for what they share.
"""

from __future__ import annotations

import argparse
import ast
import math
import sys
import textwrap
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import stable_baselines3
import torch as th
import yaml

from sb3_memory import __version__
from sb3_memory.cli.bench import bench_tables, cmd_bench, cmd_regenerate, find_benchmarks, run_table, supports_full
from sb3_memory.cli.cemrl import CEMRLScore, cmd_train_cemrl, evaluate_cemrl, evaluate_cemrl_run
from sb3_memory.cli.common import (
    EVAL_SEED_OFFSET,
    FOREIGN_ENVS_HINT,
    EnvSource,
    UsageError,
    check_device,
    import_gym_packages,
    input_kind,
    resolve_policy,
    task_env_ids,
)
from sb3_memory.cli.curve import LearningCurve, binned_means, plot_curves, write_curve_csv
from sb3_memory.cli.evaluate import Score, cmd_evaluate, evaluate_model, load_model, run_config
from sb3_memory.cli.train import TrainSetting, cmd_train, resolve_train_setting, save_atomically
from sb3_memory.envs import ENV_IDS
from sb3_memory.hyperparams import HyperparameterError

__all__ = [
    "EVAL_SEED_OFFSET",
    "CEMRLScore",
    "EnvSource",
    "LearningCurve",
    "Score",
    "TrainSetting",
    "UsageError",
    "bench_tables",
    "binned_means",
    "build_parser",
    "check_device",
    "cmd_bench",
    "cmd_evaluate",
    "cmd_regenerate",
    "cmd_train",
    "cmd_train_cemrl",
    "evaluate_cemrl",
    "evaluate_cemrl_run",
    "evaluate_model",
    "find_benchmarks",
    "import_gym_packages",
    "input_kind",
    "load_model",
    "main",
    "plot_curves",
    "resolve_policy",
    "resolve_train_setting",
    "run_table",
    "save_atomically",
    "supports_full",
    "task_env_ids",
    "write_curve_csv",
]


def _formatter(prog: str) -> argparse.HelpFormatter:
    return argparse.RawDescriptionHelpFormatter(prog, max_help_position=32)


def build_parser() -> argparse.ArgumentParser:
    """The ``sb3-memory`` argument parser, one subcommand each for train, evaluate, bench and regenerate."""
    parser = argparse.ArgumentParser(
        prog="sb3-memory",
        description="Train and evaluate memory-based (meta-)RL policies of sb3-memory, and run its benchmark tables.",
        epilog="Start with: sb3-memory train --env sb3_memory/CueRecall-v0 --baseline\n"
        "Each command has its own help: sb3-memory train --help",
        formatter_class=_formatter,
    )
    parser.add_argument(
        "--version",
        action="version",
        version=f"sb3-memory {__version__} (stable-baselines3 {stable_baselines3.__version__}, torch {th.__version__})",
    )
    commands = parser.add_subparsers(dest="command", metavar="COMMAND")

    train = commands.add_parser(
        "train",
        help="train MemoryPPO on an env, optionally beside feed-forward PPO",
        formatter_class=_formatter,
        description="Train MemoryPPO on an env with its shipped hyperparameters (sb3_memory/hyperparams/<Name>.yml),\n"
        "with a progress bar, TensorBoard logs, checkpoints and a learning curve, then print the score.\n\n"
        "example:\n"
        "  sb3-memory train --env sb3_memory/CueRecall-v0 --policy MlpGruPolicy --baseline\n"
        "  sb3-memory train --env sb3_memory/MontyHall-v0 --meta-trials 4 --timesteps 3e4 --out runs/monty\n"
        "  sb3-memory train --env sb3_memory/GoalSearch-v0 --policy NeuralMapPolicy --env-kwargs maze_sizes:[7]\n"
        "  sb3-memory train --env CartPole-v1 --policy MlpGTrXLPolicy --hparams my_gtrxl.yml\n"
        "  sb3-memory train --gym-packages my_package --env MyEnv-v0   (or --env my_package:MyEnv-v0)\n"
        "  sb3-memory train --algo cemrl --env sb3_memory/MontyHall-v0 --env-kwargs n_doors:3 \\\n"
        "      --algo-kwargs n_explore:3 ent_coef:0.05 exploit_ent_coef:geometric_1.0_0.01 --timesteps 25600\n"
        + "\n"
        + textwrap.fill(
            f"envs: {', '.join(ENV_IDS)}, metaworld/<env> (Meta-World ML1), metaworld/ML10, highway-env ids "
            f"(highway-fast-v0) or any gymnasium id (CartPole-v1). {FOREIGN_ENVS_HINT}.",
            width=100,
        )
        + "\n\n"
        + textwrap.fill(
            "--hparams: a YAML mapping of the keys of the shipped files (sb3_memory/hyperparams/). Its keys replace "
            "the shipped ones; env_kwargs is merged key by key, policy_kwargs is replaced as a whole (write every "
            "option the policy needs). Without policy_kwargs of its own, a policy whose memory differs from that of "
            "the env's file gets its memory kind's defaults (memory_kinds.yml).",
            width=100,
        ),
    )
    train.add_argument("--env", required=True, metavar="ID", help="env id, e.g. sb3_memory/CueRecall-v0 or module:EnvId")
    _add_env_options(train)
    train.add_argument(
        "--algo",
        choices=("memory_ppo", "cemrl"),
        default="memory_ppo",
        help="memory_ppo (default: MemoryPPO, RL² with --meta-trials) or cemrl (CEMRL, thesis ch. 5, on a task family)",
    )
    train.add_argument(
        "--policy",
        metavar="NAME",
        help="MemoryPPO policy (default: the hyperparameter file's, e.g. MlpGruPolicy); with --algo cemrl its "
        "communication memory, MetaLSTM (default) or CentralLSTM",
    )
    train.add_argument(
        "--algo-kwargs",
        type=_env_kwarg,
        nargs="+",
        default=[],
        metavar="KEY:VALUE",
        help="CEMRL's options with --algo cemrl: n_explore:9 reward_scheme:max divergence_coef:1.0 ent_coef:0.05 "
        "(see help(sb3_memory.CEMRL)); learning_rate and exploit_ent_coef also take schedules, lin_<start> or "
        "geometric_<start>_<end> (exploit_ent_coef:geometric_1.0_0.01)",
    )
    train.add_argument(
        "--meta-trials",
        type=_non_negative,
        metavar="K",
        help="RL² meta-episodes of K trials on one hidden task (MetaEpisode); 0 turns off the file's",
    )
    train.add_argument(
        "--timesteps", type=_positive, metavar="N", help="training budget in env steps, e.g. 50000 or 5e4 (default: the file's)"
    )
    train.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    train.add_argument("--n-envs", type=_positive, metavar="E", help="envs stepped side by side (default: the file's)")
    train.add_argument("--out", metavar="DIR", help="run folder (default runs/<env>__<policy>__<seed>__<time>)")
    train.add_argument("--hparams", metavar="FILE.yml", help="YAML mapping whose keys override the shipped hyperparameters")
    train.add_argument("--baseline", action="store_true", help="also train feed-forward PPO with the same budget and seed")
    train.add_argument("--eval-episodes", type=_positive, default=100, metavar="N", help="episodes of the final score (100)")
    train.add_argument("--checkpoint-freq", type=_positive, metavar="STEPS", help="env steps between checkpoints (budget / 4)")
    _add_device(train)
    train.add_argument("--threads", type=_positive, default=1, help="torch threads (default 1)")
    train.add_argument("--progress-bar", action=argparse.BooleanOptionalAction, default=True, help="show a progress bar")
    train.add_argument("--overwrite", action="store_true", help="write into an --out folder that already holds files")
    train.set_defaults(handler=_cmd_train)

    evaluate = commands.add_parser(
        "evaluate",
        help="score a trained model with deterministic actions",
        formatter_class=_formatter,
        description="Score a model that train saved: mean return and success rate with deterministic actions,\n"
        "per trial for meta-episodes (the thesis's adaptation tables). The env, its options and the\n"
        "meta-episode setting are read from the config.yml beside the model unless given.\n\n"
        "example:\n"
        "  sb3-memory evaluate runs/cue/model.zip --episodes 200\n"
        "  sb3-memory evaluate runs/monty/model.zip --test-split --meta-trials 4",
    )
    evaluate.add_argument("model", metavar="MODEL", help="a model.zip (or checkpoint) written by sb3-memory train")
    evaluate.add_argument("--env", metavar="ID", help="env id (default: the run's config.yml)")
    _add_env_options(evaluate, default="the run's")
    evaluate.add_argument("--episodes", type=_positive, default=100, metavar="N", help="episodes or meta-episodes (100)")
    evaluate.add_argument("--test-split", action="store_true", help="play the env's held-out tasks")
    evaluate.add_argument("--meta-trials", type=_non_negative, metavar="K", help="trials per meta-episode (default: the run's)")
    evaluate.add_argument("--seed", type=int, help="seed of the episodes and task draws (default: those of train's score)")
    _add_device(evaluate)
    evaluate.set_defaults(handler=_cmd_evaluate)

    bench = commands.add_parser(
        "bench",
        help="run the benchmark scripts of a results table",
        formatter_class=_formatter,
        description="Run the scripts of one results table (benchmarks/<script>.py, in a clone of the repository);\n"
        "they append raw results that regenerate turns into the table. Further options go to the scripts.\n\n"
        "example:\n"
        "  sb3-memory bench --list\n"
        "  sb3-memory bench env_speed --quick\n"
        "  sb3-memory bench ppo_throughput --reps 5",
    )
    bench.add_argument("table", nargs="?", metavar="TABLE", help="a table name (see --list)")
    budget = bench.add_mutually_exclusive_group()
    budget.add_argument("--quick", action="store_true", help="the budget that finishes in minutes on 2 CPU cores")
    budget.add_argument(
        "--full", action="store_true", help="the thesis's scale; refused up front unless every script of the table has one"
    )
    bench.add_argument("--list", action="store_true", help="list the tables and exit")
    bench.set_defaults(handler=cmd_bench)

    regenerate = commands.add_parser(
        "regenerate",
        help="rebuild every results table (and the README's excerpts) from the raw results",
        formatter_class=_formatter,
        description="Run benchmarks/regenerate.py: rebuild benchmarks/results/<table>.md/.csv/.png from the raw\n"
        "results only; further options go to it.\n\n"
        "example:\n"
        "  sb3-memory regenerate\n"
        "  sb3-memory regenerate --tables env_speed",
    )
    regenerate.set_defaults(handler=cmd_regenerate)

    # No help of its own: --help and every option go to the dataset generator, which owns them.
    planning_data = commands.add_parser(
        "planning-data", help="generate a maze planning dataset (.npz) for VIN / GPPN (thesis 3.2)", add_help=False
    )
    planning_data.set_defaults(handler=_cmd_planning_data)
    return parser


def _cmd_train(args: argparse.Namespace, extra: list[str]) -> int:
    """``sb3-memory train``: MemoryPPO (:func:`cmd_train`) or, with ``--algo cemrl``, CEMRL (:func:`cmd_train_cemrl`)."""
    if args.algo == "cemrl":
        return cmd_train_cemrl(args)
    if args.algo_kwargs:
        raise UsageError("--algo-kwargs are CEMRL's options: pass --algo cemrl, or MemoryPPO's settings with --hparams")
    return cmd_train(args, extra)


def _cmd_evaluate(args: argparse.Namespace, extra: list[str]) -> int:
    """``sb3-memory evaluate``: a CEMRL run (its ``config.yml`` says ``algo: cemrl``) or a MemoryPPO / PPO model."""
    config = run_config(Path(args.model))
    if config.get("algo") == "cemrl":
        return evaluate_cemrl_run(args, Path(args.model), config)
    return cmd_evaluate(args, extra)


def _cmd_planning_data(args: argparse.Namespace, extra: list[str]) -> int:
    """``sb3-memory planning-data``: :func:`sb3_memory.planning.data.main` with every option after the command."""
    from sb3_memory.planning.data import main as planning_data

    planning_data(extra, prog="sb3-memory planning-data")
    return 0


def _add_env_options(parser: argparse.ArgumentParser, default: str = "the hyperparameter file's") -> None:
    parser.add_argument(
        "--env-kwargs",
        type=_env_kwarg,
        nargs="+",
        default=[],
        metavar="KEY:VALUE",
        help=f"env options, as in the RL Zoo: delay:16 maze_sizes:[7,9] position_signals:True; values are Python "
        f"literals or YAML (default: {default} env_kwargs, which these update)",
    )
    parser.add_argument(
        "--gym-packages",
        nargs="+",
        default=[],
        metavar="MODULE",
        help="modules to import before the env is made, for envs that a package registers on import (as in the RL Zoo)",
    )


def _add_device(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--device", default="auto", help="torch device: auto (default, CUDA if there is one, as in SB3), cpu, cuda"
    )


def _env_kwarg(text: str) -> tuple[str, Any]:
    """``key:value`` -> ``(key, value)``; the value a Python literal (``True``, ``(7, 9)``) or else YAML (``[7, 9]``, ``on``)."""
    key, colon, value = text.partition(":")
    if not colon or not key.isidentifier():
        raise argparse.ArgumentTypeError(f"expected KEY:VALUE with an option name as KEY (e.g. delay:16), got {text!r}")
    try:
        parsed = ast.literal_eval(value)
    except (ValueError, SyntaxError):
        try:
            parsed = yaml.safe_load(value)
        except yaml.YAMLError as error:
            raise argparse.ArgumentTypeError(f"{text!r}: the value is neither a Python literal nor YAML ({error})") from error
    return key, _as_yaml_value(parsed)


def _as_yaml_value(value: Any) -> Any:
    # Tuples become lists, so that config.yml (YAML, safe_dump) can record the env options.
    if isinstance(value, (list, tuple)):
        return [_as_yaml_value(item) for item in value]
    if isinstance(value, dict):
        return {key: _as_yaml_value(item) for key, item in value.items()}
    return value


def _whole_number(text: str, minimum: int) -> int:
    """An integer >= ``minimum``, also written as an integral float (``1e3``, ``1000.0``); ``1.5`` is refused."""
    try:
        value = int(text)
    except ValueError:
        try:
            number = float(text)
        except ValueError:
            number = math.nan
        if not number.is_integer():
            raise argparse.ArgumentTypeError(f"must be a whole number >= {minimum} (e.g. 1000 or 1e3), got {text}") from None
        value = int(number)
    if value < minimum:
        raise argparse.ArgumentTypeError(f"must be a whole number >= {minimum}, got {text}")
    return value


def _positive(text: str) -> int:
    return _whole_number(text, 1)


def _non_negative(text: str) -> int:
    return _whole_number(text, 0)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``sb3-memory`` command; return its exit status (2 for a command line that cannot run).

    :param argv: the arguments (default ``sys.argv[1:]``).
    """
    parser = build_parser()
    args, extra = parser.parse_known_args(argv)
    if args.command is None:
        parser.print_help()
        return 2
    if extra and args.command not in ("bench", "regenerate", "planning-data"):
        parser.error(f"unrecognized arguments: {' '.join(extra)} (sb3-memory {args.command} --help lists the options)")
    try:
        return int(args.handler(args, extra))
    except (UsageError, HyperparameterError) as error:
        print(f"sb3-memory {args.command}: error: {error}", file=sys.stderr)
        return 2
