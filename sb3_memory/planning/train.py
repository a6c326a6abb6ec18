"""Supervised training of a VIN or GPPN on a maze dataset (thesis §3.3.1), resumable.

Each step predicts the policy of *every* state of a batch of mazes at once (no sampled rollouts)
and minimises, over every state that has an optimal action, minus the log-probability that the
policy takes one of its optimal actions (all of them count; the authors' code scored one of them,
drawn when the dataset was made). RMSprop (lr 1e-3, eps 1e-6), batches of 32 mazes, gradient
norm clipped at 40, 30 epochs: the thesis's settings. After every epoch the greedy policy is scored
on the validation split (and on the first ``train_eval_mazes`` training mazes) with
:func:`~sb3_memory.planning.metrics.score_policy`; the weights of the best validation %Opt are
kept, and they are the ones scored on the test split at the end.

A run directory holds ``checkpoint.pt`` (written every ``checkpoint_every`` steps and after each
epoch, atomically), ``best.pt`` (the best weights) and, once finished, ``metrics.json``. Starting a
run on a directory with a checkpoint resumes it from the step saved: the batches come from a
permutation fixed by the seed and the epoch, so a resumed run takes the same steps as one that was
never stopped. ``python -m sb3_memory.planning.train --help`` lists the options.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import re
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm.auto import tqdm

from sb3_memory.planning.data import MazeDataset, MazeSplit
from sb3_memory.planning.kernels import TransitionKernel
from sb3_memory.planning.metrics import score_policy
from sb3_memory.planning.models import PLANNERS, Planner
from sb3_memory.planning.solver import goal_maps


@dataclass
class TrainConfig:
    """Options of a training run (the command line's flags, with ``-`` for ``_``).

    :param data: the dataset ``.npz`` (:mod:`~sb3_memory.planning.data`).
    :param out: the run directory (checkpoints, best weights, metrics).
    :param model: ``vin`` or ``gppn``.
    :param iterations: K, the planner's recurrent steps.
    :param kernel_size: F, the odd size of its planning convolution.
    :param hidden: the planner's hidden size (None: VIN 600, GPPN 150).
    :param embedding: the VIN's first-layer width (None: 150).
    :param epochs: passes over the training mazes; a resumed run may ask for more.
    :param batch_size: mazes per step.
    :param lr: RMSprop's learning rate.
    :param eps: RMSprop's epsilon.
    :param clip_grad: gradient-norm clip (0: none).
    :param n_train: train on the first ``n_train`` training mazes only (None: all).
    :param train_eval_mazes: training mazes scored after each epoch (0: none).
    :param eval_batch_size: mazes per evaluation batch.
    :param checkpoint_every: steps between checkpoints.
    :param seed: seeds the weights and the batch order.
    :param device: ``auto`` (CUDA when there is one), ``cpu``, ``cuda``, ...
    """

    data: str
    out: str
    model: str = "gppn"
    iterations: int = 10
    kernel_size: int = 3
    hidden: int | None = None
    embedding: int | None = None
    epochs: int = 30
    batch_size: int = 32
    lr: float = 1e-3
    eps: float = 1e-6
    clip_grad: float = 40.0
    n_train: int | None = None
    train_eval_mazes: int = 1000
    eval_batch_size: int = 128
    checkpoint_every: int = 100
    seed: int = 0
    device: str = "auto"


#: Options that a resumed run may change.
_FREE_ON_RESUME = ("epochs", "device", "eval_batch_size", "checkpoint_every")


def planning_loss(logits: torch.Tensor, optimal: torch.Tensor) -> torch.Tensor:
    """Mean over states with an optimal action of ``-log sum_{a optimal} pi(a | s)``.

    :param logits: ``[B, A, O, H, W]``; :param optimal: ``[B, A, O, H, W]`` bool.
    """
    counted = optimal.any(dim=1)  # [B, O, H, W]
    log_probs = logits.log_softmax(dim=1).movedim(1, -1)[counted]  # [n, A]
    return -log_probs.masked_fill(~optimal.movedim(1, -1)[counted], float("-inf")).logsumexp(dim=-1).mean()


def _batch(mazes: MazeSplit, index: np.ndarray, device: torch.device) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Map designs ``[B, 1, H, W]``, goal maps ``[B, O, H, W]`` and optimal actions of the mazes at ``index``."""
    maps = torch.as_tensor(mazes.maps[index], dtype=torch.float32, device=device).unsqueeze(1)
    goal = torch.as_tensor(goal_maps(mazes.goals[index], mazes.distances.shape[1], *mazes.maps.shape[1:]), device=device)
    return maps, goal, torch.as_tensor(mazes.optimal_actions[index], device=device)


@torch.no_grad()
def evaluate(model: Planner, mazes: MazeSplit, kernel: TransitionKernel, batch_size: int = 128) -> dict[str, float]:
    """Loss, %Opt and %Suc of the model's greedy policy on a split (means over its mazes).

    :return: ``{"loss", "percent_optimal", "percent_success"}``.
    """
    device = next(model.parameters()).device
    losses, optimal, success = [], [], []
    for start in range(0, len(mazes), batch_size):
        index = np.arange(start, min(start + batch_size, len(mazes)))
        maps, goal, actions = _batch(mazes, index, device)
        logits = model(maps, goal)
        losses.append(float(planning_loss(logits, actions)) * len(index))
        scores = score_policy(
            mazes.maps[index], mazes.goals[index], mazes.distances[index], logits.argmax(1).cpu().numpy(), kernel
        )
        optimal.append(scores.optimal)
        success.append(scores.success)
    return {
        "loss": sum(losses) / len(mazes),
        "percent_optimal": float(np.concatenate(optimal).mean()),
        "percent_success": float(np.concatenate(success).mean()),
    }


def build_model(config: TrainConfig, kernel: TransitionKernel) -> Planner:
    """The planner that ``config`` asks for, for the kernel's actions and orientations."""
    if config.model not in PLANNERS:
        raise ValueError(f"unknown model {config.model!r}: choose one of {sorted(PLANNERS)}")
    sizes = {} if config.hidden is None else {"hidden": config.hidden}
    if config.embedding is not None:
        if config.model != "vin":
            raise ValueError("embedding is the VIN's first-layer width; leave it out for the GPPN")
        sizes["embedding"] = config.embedding
    torch.manual_seed(config.seed)
    return PLANNERS[config.model](
        in_channels=1,
        num_actions=kernel.num_actions,
        num_orientations=kernel.num_orientations,
        iterations=config.iterations,
        kernel_size=config.kernel_size,
        **sizes,
    )


def _save(state: dict[str, Any], path: Path) -> None:
    """Write atomically: a run killed while saving keeps its previous checkpoint."""
    partial = path.with_suffix(".partial")
    torch.save(state, partial)
    os.replace(partial, path)


def _resume(config: TrainConfig, path: Path, device: torch.device) -> dict[str, Any] | None:
    if not path.exists():
        return None
    state = torch.load(path, map_location=device, weights_only=False)
    saved, asked = state["config"], dataclasses.asdict(config)
    changed = sorted(k for k in asked if k not in _FREE_ON_RESUME and saved.get(k) != asked[k])
    if changed:
        raise ValueError(f"{config.out} holds a run with other options ({', '.join(changed)}); choose another --out")
    return state


def _planner_loss(model: torch.nn.Module, maps: torch.Tensor, goal: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
    return planning_loss(model(maps, goal), actions)


def train(
    config: TrainConfig,
    progress_bar: bool = False,
    callback: Callable[[dict[str, Any]], None] | None = None,
    *,
    build: Callable[[Any, TransitionKernel], torch.nn.Module] = build_model,
    loss_fn: Callable[[Any, torch.Tensor, torch.Tensor, torch.Tensor], torch.Tensor] = _planner_loss,
    evaluate_fn: Callable[..., dict[str, float]] = evaluate,
) -> dict[str, Any]:
    """Train (or resume) a planner; see the module docstring.

    :param config: the run's options.
    :param progress_bar: show a tqdm bar over the steps.
    :param callback: called after every step with ``{"epoch", "step", "loss"}``.
    :param build: ``build(config, kernel)`` makes the model (a model over other inputs than the map
        design, e.g. :mod:`~sb3_memory.planning.first_person`, brings its own three functions).
    :param loss_fn: ``loss_fn(model, maps [B, 1, H, W], goal maps, optimal actions)``, the step's loss.
    :param evaluate_fn: ``evaluate_fn(model, mazes, kernel, batch_size)``, as :func:`evaluate`.
    :return: the contents of ``metrics.json``: the options, the per-epoch history, the best epoch
        with its validation scores, the test scores of the best weights, the wall time.
    """
    device = torch.device(("cuda" if torch.cuda.is_available() else "cpu") if config.device == "auto" else config.device)
    dataset = MazeDataset.load(config.data)
    kernel = dataset.transition_kernel
    train_mazes = dataset.splits["train"].subset(slice(config.n_train))
    validation = dataset.splits["validation"]
    if len(train_mazes) == 0 or len(validation) == 0:
        raise ValueError(f"{config.data} needs training and validation mazes to train on and to pick the best epoch")
    out = Path(config.out)
    out.mkdir(parents=True, exist_ok=True)
    model = build(config, kernel).to(device)
    optimizer = torch.optim.RMSprop(model.parameters(), lr=config.lr, eps=config.eps)
    state = _resume(config, out / "checkpoint.pt", device)
    if state is None:
        state = {"epoch": 0, "step": 0, "history": [], "best": None, "loss_sum": 0.0, "elapsed": 0.0}
    else:
        model.load_state_dict(state["model"])
        optimizer.load_state_dict(state["optimizer"])
    steps_per_epoch = -(-len(train_mazes) // config.batch_size)
    started = time.perf_counter() - state["elapsed"]

    def checkpoint() -> None:
        state.update(model=model.state_dict(), optimizer=optimizer.state_dict(), config=dataclasses.asdict(config))
        state["elapsed"] = time.perf_counter() - started
        _save(state, out / "checkpoint.pt")

    bar = tqdm(
        total=config.epochs * steps_per_epoch,
        initial=min(state["epoch"] * steps_per_epoch + state["step"], config.epochs * steps_per_epoch),
        desc=f"{config.model} K={config.iterations} F={config.kernel_size}",
        unit="step",
        disable=not progress_bar,
    )
    with bar:
        while state["epoch"] < config.epochs:
            epoch = state["epoch"]
            order = np.random.default_rng([config.seed, epoch]).permutation(len(train_mazes))
            model.train()
            while state["step"] < steps_per_epoch:
                index = np.sort(order[state["step"] * config.batch_size :][: config.batch_size])
                maps, goal, actions = _batch(train_mazes, index, device)
                loss = loss_fn(model, maps, goal, actions)
                optimizer.zero_grad()
                loss.backward()
                if config.clip_grad:
                    torch.nn.utils.clip_grad_norm_(model.parameters(), config.clip_grad)
                optimizer.step()
                state["step"] += 1
                state["loss_sum"] += loss.item()
                bar.update()
                if state["step"] % config.checkpoint_every == 0:
                    checkpoint()
                if callback is not None:
                    callback({"epoch": epoch, "step": state["step"], "loss": loss.item()})
            model.eval()
            record = {"epoch": epoch + 1, "train_loss": state["loss_sum"] / steps_per_epoch}
            if config.train_eval_mazes:
                scored = evaluate_fn(model, train_mazes.subset(slice(config.train_eval_mazes)), kernel, config.eval_batch_size)
                record.update({f"train_{k}": v for k, v in scored.items() if k != "loss"})
            record.update(
                {f"validation_{k}": v for k, v in evaluate_fn(model, validation, kernel, config.eval_batch_size).items()}
            )
            record["elapsed"] = time.perf_counter() - started
            state["history"].append(record)
            if state["best"] is None or record["validation_percent_optimal"] > state["best"]["validation_percent_optimal"]:
                state["best"] = record
                _save({"model": model.state_dict(), "epoch": epoch + 1}, out / "best.pt")
            bar.set_postfix(loss=f"{record['train_loss']:.3f}", val_opt=f"{record['validation_percent_optimal']:.1f}")
            state.update(epoch=epoch + 1, step=0, loss_sum=0.0)
            checkpoint()
    model.load_state_dict(torch.load(out / "best.pt", map_location=device, weights_only=True)["model"])
    metrics = {
        "config": dataclasses.asdict(config),
        "kernel": dataset.kernel,
        "size": dataset.size,
        "n_train": len(train_mazes),
        "history": state["history"],
        "best": state["best"],
        "test": evaluate_fn(model, dataset.splits["test"], kernel, config.eval_batch_size),
        "wall_time_s": time.perf_counter() - started,
    }
    (out / "metrics.json").write_text(json.dumps(metrics, indent=1))
    return metrics


def main(argv: Sequence[str] | None = None) -> None:
    """The command line: ``python -m sb3_memory.planning.train --data mazes.npz --out runs/gppn``."""
    parser = argparse.ArgumentParser(
        prog="python -m sb3_memory.planning.train",
        description="Train a VIN or GPPN on a maze dataset (thesis §3.3); rerun with the same --out to resume.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    defaults = TrainConfig(data="", out="")
    # Each flag's help is its ":param name:" text in TrainConfig's docstring, so that the two never drift.
    params = re.findall(r":param (\w+): (.*?)(?=:param |\n\s*\n|$)", TrainConfig.__doc__ or "", flags=re.DOTALL)
    helps = {name: " ".join(text.split()).rstrip(".") for name, text in params}
    for field in dataclasses.fields(TrainConfig):
        flag = "--" + field.name.replace("_", "-")
        value = getattr(defaults, field.name)
        if field.name in ("data", "out"):
            parser.add_argument(flag, required=True, help="dataset .npz" if field.name == "data" else "run directory")
        elif field.name == "model":
            parser.add_argument(flag, choices=sorted(PLANNERS), default=value, help="planner")
        else:
            kind = float if isinstance(value, float) else str if isinstance(value, str) else int
            parser.add_argument(flag, type=kind, default=value, help=helps.get(field.name, field.name))
    parser.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    args = vars(parser.parse_args(argv))
    progress = not args.pop("no_progress")
    try:
        metrics = train(TrainConfig(**args), progress_bar=progress)
    except (FileNotFoundError, ValueError) as error:  # a missing or wrong dataset, a bad option
        parser.exit(2, f"{parser.prog}: error: {error}\n")
    best, test = metrics["best"], metrics["test"]
    print(
        f"best epoch {best['epoch']}: validation %Opt {best['validation_percent_optimal']:.1f} "
        f"%Suc {best['validation_percent_success']:.1f}; test %Opt {test['percent_optimal']:.1f} "
        f"%Suc {test['percent_success']:.1f} ({metrics['wall_time_s']:.0f} s)"
    )


if __name__ == "__main__":
    main()
