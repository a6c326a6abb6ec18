"""Train and watch :class:`~sb3_memory.MemoryPPO` agents with the RL Baselines3 Zoo (``rl_zoo3``).

``python -m sb3_memory.zoo train --algo memory_ppo --env sb3_memory/CueRecall-v0 --conf-file examples/zoo/memory_ppo.py``

The zoo picks algorithms from its ``ALGOS`` dict (``rl_zoo3.utils``; its ``train``, ``enjoy`` and
``exp_manager`` modules import that same dict) and checks ``--algo`` against it when its script
starts, so a new algorithm has to be added before the zoo's script runs: this launcher calls
:func:`register_with_zoo` and then runs the zoo's own ``train`` or ``enjoy`` with the remaining
arguments, unchanged. Hyperparameters come from a Python ``--conf-file`` (a ``hyperparams`` dict
keyed by env id), because the zoo ``eval``'s string ``policy_kwargs`` in its own globals, where
classes of this package are not defined. The zoo checks ``--env`` before it reads that file;
importing this module has already imported :mod:`sb3_memory`, which registers the
``sb3_memory/<Name>-v0`` envs.

Importing ``rl_zoo3`` patches gymnasium's ``TimeLimit`` for the whole process (``rl_zoo3.gym_patches``),
so :func:`register_with_zoo` is meant for zoo runs, not for a process that trains otherwise.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from typing import Any

from sb3_memory.ppo import MemoryPPO

#: The algorithms this package adds to the zoo, by their ``--algo`` name.
ZOO_ALGOS: dict[str, type[MemoryPPO]] = {"memory_ppo": MemoryPPO}

#: The zoo's own algorithm whose Optuna sampler and converter serve ours (``-optimize``).
_SAMPLER_OF = {"memory_ppo": "ppo_lstm"}

#: The zoo scripts the launcher runs, by name: (module, function).
_SCRIPTS = {"train": ("rl_zoo3.train", "train"), "enjoy": ("rl_zoo3.enjoy", "enjoy")}


def register_with_zoo() -> None:
    """Add ``memory_ppo`` (:class:`~sb3_memory.MemoryPPO`) to rl_zoo3's algorithms; calling it again is a no-op.

    Registers the algorithm in ``rl_zoo3.utils.ALGOS`` (and in any already imported zoo module
    that holds its own copy of that dict) and gives it the Optuna sampler of ``ppo_lstm``
    (sb3-contrib's ``RecurrentPPO``), whose hyperparameters MemoryPPO shares.

    :raises ImportError: when ``rl_zoo3`` is not installed.
    :raises ValueError: when the zoo already knows ``memory_ppo`` as another class.
    """
    try:
        from rl_zoo3 import hyperparams_opt
        from rl_zoo3 import utils as zoo_utils
    except ImportError as error:
        raise ImportError(
            f"training with the RL Zoo needs rl_zoo3, which is not installed ({error}): pip install rl_zoo3"
        ) from error
    registries: list[dict[str, Any]] = [zoo_utils.ALGOS]
    for name, module in list(sys.modules.items()):
        algos = getattr(module, "ALGOS", None) if name.startswith("rl_zoo3") else None
        if isinstance(algos, dict) and all(algos is not known for known in registries):
            registries.append(algos)
    for name, algo in ZOO_ALGOS.items():
        known = [algos[name] for algos in registries if algos.get(name, algo) is not algo]
        if known:
            raise ValueError(f"rl_zoo3 already has an algorithm {name!r} ({known[0]!r}); not replacing it with {algo!r}")
    tables: tuple[dict[str, Any], ...] = (hyperparams_opt.HYPERPARAMS_SAMPLER, hyperparams_opt.HYPERPARAMS_CONVERTER)
    for name, algo in ZOO_ALGOS.items():
        for algos in registries:
            algos[name] = algo
        for table in tables:
            table.setdefault(name, table[_SAMPLER_OF[name]])


def main(argv: list[str] | None = None) -> None:
    """Register ``memory_ppo``, then run rl_zoo3's ``train`` or ``enjoy`` script with the other arguments.

    :param argv: ``[script, *zoo_arguments]`` (``sys.argv[1:]`` by default); ``--help`` after the
        script name shows the zoo's own options.
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = argparse.ArgumentParser(
        prog="python -m sb3_memory.zoo",
        description="Run an RL Zoo script (rl_zoo3) with MemoryPPO registered as --algo memory_ppo.",
        epilog="Example: python -m sb3_memory.zoo train --algo memory_ppo --env sb3_memory/CueRecall-v0 "
        "--conf-file examples/zoo/memory_ppo.py -n 40000",
    )
    parser.add_argument("script", choices=sorted(_SCRIPTS), help="the zoo script to run")
    parser.add_argument("zoo_arguments", nargs=argparse.REMAINDER, help="arguments of the zoo script")
    args = parser.parse_args(argv[:1])
    zoo_arguments = argv[1:]
    if args.script == "train" and _trains_memory_ppo_without_conf_file(zoo_arguments):
        # The zoo would look for rl_zoo3/hyperparams/memory_ppo.yml, which it does not ship.
        parser.error("train --algo memory_ppo needs --conf-file, a Python file with a `hyperparams` dict (see examples/zoo/)")
    register_with_zoo()
    module_name, function_name = _SCRIPTS[args.script]
    script = getattr(importlib.import_module(module_name), function_name)
    saved_argv = sys.argv
    # The zoo's scripts parse sys.argv themselves.
    sys.argv = [f"{parser.prog} {args.script}", *zoo_arguments]
    try:
        script()
    finally:
        sys.argv = saved_argv


def _trains_memory_ppo_without_conf_file(arguments: list[str]) -> bool:
    """Whether the zoo's train arguments pick one of our algorithms but no ``--conf-file``."""
    # The two options as the zoo's parser reads them (abbreviations included); the others are left alone.
    parser = argparse.ArgumentParser(add_help=False)
    parser.add_argument("--algo", default="ppo")
    parser.add_argument("-conf", "--conf-file", default=None)
    known, _ = parser.parse_known_args(arguments)
    return known.algo in ZOO_ALGOS and known.conf_file is None


if __name__ == "__main__":
    main()
