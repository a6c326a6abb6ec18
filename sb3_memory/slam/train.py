"""Staged training of the Neural Graph Optimizer (thesis §4.3), resumable, and its evaluation.

Stages, in order, each on fresh streamed data (:class:`~sb3_memory.slam.data.TrajectoryStream`,
every trajectory used once):

1. ``local``: the Local Pose Estimation model on frame pairs: each batch of trajectories gives
   ``batch_size * (T - 1)`` pairs, shuffled into minibatches of ``local_minibatch``; loss the MSE of
   ``(dx, dy, dtheta)``.
2. ``global_M<m>`` for each ``m`` of ``iterations``: the Pose Aggregation and Neural Graph Optimizer
   with m Attend-Opt iterations, the local model fixed (its features computed without gradients, the
   thesis's memory-saving reason for staging); loss the MSE of the final global meta-poses
   ``P^(m)`` (x, y in blocks, theta in radians) against the truth at the same steps.
3. ``deepvo`` (when ``deepvo``): the DeepVO-style baseline, trained end to end on the same kind of
   trajectories by truncated back-propagation through ``deepvo_chunk``-step pieces (the LSTM state
   carried across them), loss the MSE of the per-step relative poses (as DeepVO).

Adam (``lr``), gradient norm clipped at ``clip_grad``. A run directory holds ``config.json``, the
fixed test sets (``test_<split>.npz``), ``<stage>.pt`` checkpoints (written every
``checkpoint_every`` steps and when the stage ends, atomically) and, once finished, ``metrics.json``.
Starting a run on a directory with checkpoints resumes it: a finished stage is loaded, an unfinished
one continues from its step with the stream at the batch it had reached, so it sees the data an
unstopped run would. ``python -m sb3_memory.slam.train --help`` lists the options.

Evaluation (:func:`evaluate`) scores every model on every test split at the meta-poses (the ends of
the ``2**halvings``-step windows; the last one is the trajectory's last pose): global RMSE, %
translation / rotation drift, error by step, and a few trajectories for the before/after picture.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import json
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm.auto import tqdm

from sb3_memory.slam import metrics
from sb3_memory.slam.data import VARIANTS, StreamSpec, TrajectorySet, TrajectoryStream, make_test_sets, world_config
from sb3_memory.slam.deepvo import DeepVO
from sb3_memory.slam.graph_optimizer import NeuralGraphOptimizer
from sb3_memory.slam.local import LocalPoseEstimator
from sb3_memory.slam.poses import global_to_relative, meta_poses, relative_to_global, to_start_frame


@dataclass
class TrainConfig:
    """Options of a run (the command line's flags, with ``-`` for ``_``).

    :param out: the run directory.
    :param variant: ``2d`` or ``first_person`` (:data:`~sb3_memory.slam.data.VARIANTS`).
    :param steps: T, steps per trajectory; :param cells: maze cells per side.
    :param n_test: trajectories per test split; :param data_seed: seed of the test sets and seen pool.
    :param seen_mazes: the first-person variant's pool of training mazes.
    :param local_batches: trajectory batches of the local stage; :param local_trajectories: trajectories per batch.
    :param local_minibatch: frame pairs per gradient step.
    :param global_batches: batches of each global stage; :param global_trajectories: trajectories per batch.
    :param iterations: the Attend-Opt iterations M of each global model trained.
    :param hidden: the meta-feature size; :param halvings: the aggregation's halvings.
    :param conv_layers: the optimisation phase's convolutions; :param feature_dim: the local pose feature size.
    :param use_actions: the local model (and DeepVO) read the action.
    :param deepvo: also train the DeepVO baseline; :param deepvo_batches: its batches.
    :param deepvo_chunk: its truncated-BPTT length.
    :param lr: Adam's learning rate; :param clip_grad: gradient-norm clip (0: none).
    :param workers: data-generating processes (0: in this process).
    :param checkpoint_every: steps between checkpoints; :param seed: weights and training data.
    :param device: ``cpu``, ``cuda``, or ``auto``.
    """

    out: str
    variant: str = "2d"
    steps: int = 512
    cells: int = 5
    n_test: int = 32
    data_seed: int = 0
    seen_mazes: int = 64
    local_batches: int = 60
    local_trajectories: int = 4
    local_minibatch: int = 256
    global_batches: int = 100
    global_trajectories: int = 8
    iterations: list[int] = field(default_factory=lambda: [1, 5])
    hidden: int = 64
    halvings: int = 2
    conv_layers: int = 9
    feature_dim: int = 128
    use_actions: bool = True
    deepvo: bool = False
    deepvo_batches: int = 60
    deepvo_chunk: int = 64
    lr: float = 1e-3
    clip_grad: float = 10.0
    workers: int = 1
    checkpoint_every: int = 20
    seed: int = 0
    device: str = "cpu"

    def __post_init__(self) -> None:
        if self.variant not in VARIANTS:
            raise ValueError(f"variant must be one of {sorted(VARIANTS)}, got {self.variant!r}")
        if self.steps % 2**self.halvings:
            raise ValueError(f"steps ({self.steps}) must be a multiple of 2**halvings ({2**self.halvings})")
        if any(m < 1 for m in self.iterations):
            raise ValueError(f"every Attend-Opt iteration count must be >= 1, got {self.iterations}")


#: Options a resumed run may change (more batches extend a stage: it continues where it stopped).
_FREE_ON_RESUME = ("workers", "checkpoint_every", "device", "deepvo", "local_batches", "global_batches", "deepvo_batches")


def _device(name: str) -> torch.device:
    return torch.device("cuda" if name == "auto" and torch.cuda.is_available() else "cpu" if name == "auto" else name)


def _save(state: dict[str, Any], path: Path) -> None:
    """Write atomically: a run killed while saving keeps its previous checkpoint."""
    partial = path.with_suffix(".partial")
    torch.save(state, partial)
    os.replace(partial, path)


def _tensors(batch: dict[str, np.ndarray], device: torch.device) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Observations, actions and start-frame global poses ``[B, T, 3]`` of a batch of trajectories."""
    observations = torch.as_tensor(batch["observations"], device=device)
    actions = torch.as_tensor(batch["actions"].astype(np.int64), device=device)
    poses = to_start_frame(torch.as_tensor(batch["poses"], dtype=torch.float64)).float().to(device)
    return observations, actions, poses


class Run:
    """The models of one run directory, trained stage by stage (see the module docstring)."""

    def __init__(self, config: TrainConfig, progress_bar: bool = True, log: Callable[[str], None] = print) -> None:
        self.config, self.progress_bar, self.log = config, progress_bar, log
        self.out = Path(config.out)
        self.out.mkdir(parents=True, exist_ok=True)
        self._check_config()
        self.device = _device(config.device)
        self.world = world_config(config.variant, steps=config.steps, cells=config.cells)
        self.test_sets = self._test_sets()
        exclude = frozenset(key for split in self.test_sets.values() for key in split.layout_keys.tolist())
        self.spec = lambda batch_size, stream: StreamSpec(
            config.variant, self.world, batch_size, config.seed * 1000 + stream, config.data_seed, config.seen_mazes, exclude
        )
        torch.manual_seed(config.seed)
        shape = self.world.observation_shape
        self.local = LocalPoseEstimator(shape, config.feature_dim, config.use_actions).to(self.device)
        self.stage_seconds: dict[str, float] = {}

    def _check_config(self) -> None:
        path = self.out / "config.json"
        mine = dataclasses.asdict(self.config)
        if path.exists():
            saved = json.loads(path.read_text())
            changed = [k for k in mine if k not in _FREE_ON_RESUME and k != "out" and saved.get(k) != mine[k]]
            if changed:
                raise ValueError(f"{self.out} holds a run with other settings ({', '.join(changed)}); use a new --out")
        path.write_text(json.dumps(mine, indent=2, sort_keys=True))

    def _test_sets(self) -> dict[str, TrajectorySet]:
        names = VARIANTS[self.config.variant][1]
        paths = {name: self.out / f"test_{name}.npz" for name in names}
        if all(p.exists() for p in paths.values()):
            return {name: TrajectorySet.load(p) for name, p in paths.items()}
        sets = make_test_sets(self.config.variant, self.world, self.config.n_test, self.config.data_seed, self.config.seen_mazes)
        for name, split in sets.items():
            split.save(paths[name])
        return sets

    def _stage(
        self,
        name: str,
        model: torch.nn.Module,
        batches: int,
        batch_size: int,
        stream: int,
        step: Callable[[dict, torch.optim.Optimizer, int], float],
    ) -> None:
        """Train ``model`` on ``batches`` streamed batches; ``step(batch, optimizer, index) -> loss`` takes the update(s)."""
        config, path = self.config, self.out / f"{name}.pt"
        optimizer = torch.optim.Adam([p for p in model.parameters() if p.requires_grad], lr=config.lr)
        state: dict[str, Any] = {"step": 0, "losses": [], "seconds": 0.0}
        if path.exists():
            saved = torch.load(path, map_location=self.device, weights_only=False)
            model.load_state_dict(saved["model"])
            optimizer.load_state_dict(saved["optimizer"])
            state = saved["state"]
        if state["step"] >= batches:
            self.stage_seconds[name] = state["seconds"]
            return

        def checkpoint() -> None:
            _save({"model": model.state_dict(), "optimizer": optimizer.state_dict(), "state": state}, path)

        bar = tqdm(total=batches, initial=state["step"], desc=name, disable=not self.progress_bar, dynamic_ncols=True)
        model.train()
        with TrajectoryStream(self.spec(batch_size, stream), start=state["step"], workers=config.workers) as data:
            for batch in data:
                started = time.perf_counter()
                loss = step(batch, optimizer, state["step"])
                state["step"] += 1
                state["losses"].append(float(loss))
                state["seconds"] += time.perf_counter() - started
                bar.update(1)
                bar.set_postfix(loss=f"{float(loss):.4g}", wait=f"{data.wait_seconds:.0f}s")
                if state["step"] % config.checkpoint_every == 0 or state["step"] >= batches:
                    checkpoint()
                if state["step"] >= batches:
                    break
            state["data_wait_seconds"] = state.get("data_wait_seconds", 0.0) + data.wait_seconds
        checkpoint()
        bar.close()
        self.stage_seconds[name] = state["seconds"]

    def _update(self, models: Sequence[torch.nn.Module], optimizer: torch.optim.Optimizer, losses: Callable[[], float]) -> float:
        """One optimizer step: zero the gradients, ``losses()`` back-propagates and returns the loss, clip each model, step."""
        optimizer.zero_grad(set_to_none=True)
        loss = losses()
        if self.config.clip_grad:
            for model in models:
                torch.nn.utils.clip_grad_norm_(model.parameters(), self.config.clip_grad)
        optimizer.step()
        return loss

    # --- the stages ------------------------------------------------------------------------------

    def train_local(self) -> LocalPoseEstimator:
        config, local = self.config, self.local

        def step(batch: dict, optimizer: torch.optim.Optimizer, index: int) -> float:
            observations, actions, poses = _tensors(batch, self.device)
            target = global_to_relative(poses)[:, 1:].flatten(0, 1)
            previous, current = observations[:, :-1].flatten(0, 1), observations[:, 1:].flatten(0, 1)
            taken = actions[:, 1:].flatten(0, 1)
            # The shuffle depends on the batch's index only, so a resumed stage shuffles as an unstopped one.
            generator = torch.Generator().manual_seed(config.seed * 1_000_003 + index)
            chunks = torch.randperm(len(target), generator=generator).split(config.local_minibatch)

            def minibatch(chunk: torch.Tensor) -> float:
                delta, _ = local(previous[chunk], current[chunk], taken[chunk])
                loss = torch.nn.functional.mse_loss(delta, target[chunk])
                loss.backward()
                return loss.item()

            # Every pair of the batch once, one optimizer step per minibatch.
            return float(np.mean([self._update([local], optimizer, functools.partial(minibatch, chunk)) for chunk in chunks]))

        self._stage("local", local, config.local_batches, config.local_trajectories, 0, step)
        local.eval()
        for parameter in local.parameters():
            parameter.requires_grad_(False)
        return local

    def train_global(self) -> dict[str, NeuralGraphOptimizer]:
        """The global models of every M in ``iterations``, trained side by side on one stream.

        Each model sees each batch once, as if trained alone (their parameters are disjoint and each
        is clipped on its own); sharing the batches shares the data generation and the fixed local
        model's pass over them, the costly parts.
        """
        config = self.config
        torch.manual_seed(config.seed * 100 + 1)
        models = torch.nn.ModuleDict(
            {
                f"global_M{m}": NeuralGraphOptimizer(config.feature_dim, m, config.hidden, config.halvings, config.conv_layers)
                for m in config.iterations
            }
        ).to(self.device)

        def step(batch: dict, optimizer: torch.optim.Optimizer, index: int) -> float:
            observations, actions, poses = _tensors(batch, self.device)
            with torch.no_grad():
                relative, features = self.local.trajectory(observations, actions)
            target = meta_poses(poses, config.halvings)

            def losses() -> float:
                total = 0.0
                for model in models.values():
                    loss = torch.nn.functional.mse_loss(model(features, relative)[-1], target)
                    loss.backward()
                    total += loss.item() / len(models)
                return total

            return self._update(list(models.values()), optimizer, losses)

        name = "global_" + "_".join(f"M{m}" for m in config.iterations)
        self._stage(name, models, config.global_batches, config.global_trajectories, 1, step)
        models.eval()
        return dict(models.items())  # type: ignore[arg-type]

    def train_deepvo(self) -> DeepVO:
        config = self.config
        torch.manual_seed(config.seed * 100 + 99)
        model = DeepVO(self.world.observation_shape, use_actions=config.use_actions).to(self.device)

        def step(batch: dict, optimizer: torch.optim.Optimizer, index: int) -> float:
            observations, actions, poses = _tensors(batch, self.device)
            target = global_to_relative(poses)

            def losses() -> float:
                # Truncated BPTT: the gradients of every piece, summed, one step per batch.
                state, previous, total = None, None, 0.0
                pieces = range(0, config.steps, config.deepvo_chunk)
                for start in pieces:
                    piece = slice(start, start + config.deepvo_chunk)
                    relative, state = model(observations[:, piece], actions[:, piece], state, previous)
                    loss = torch.nn.functional.mse_loss(relative, target[:, piece]) / len(pieces)
                    loss.backward()
                    total += loss.item()
                    state = (state[0].detach(), state[1].detach())
                    previous = observations[:, piece][:, -1]
                return total

            return self._update([model], optimizer, losses)

        self._stage("deepvo", model, config.deepvo_batches, config.global_trajectories, 99, step)
        model.eval()
        return model


@torch.no_grad()
def predict(run: Run, split: TrajectorySet, models: dict[str, torch.nn.Module], batch_size: int = 8) -> dict[str, np.ndarray]:
    """Global meta-poses ``[N, T', 3]`` of each model (``local``, ``global_M<m>``, ``deepvo``) and of the truth."""
    h = run.config.halvings
    out: dict[str, list[np.ndarray]] = {"truth": [], "local": [], **{name: [] for name in models}}
    for start in range(0, len(split), batch_size):
        index = slice(start, start + batch_size)
        batch = {"observations": split.observations[index], "actions": split.actions[index], "poses": split.poses[index]}
        observations, actions, poses = _tensors(batch, run.device)
        relative, features = run.local.trajectory(observations, actions)
        out["truth"].append(meta_poses(poses, h).cpu().numpy())
        out["local"].append(meta_poses(relative_to_global(relative), h).cpu().numpy())
        for name, model in models.items():
            if isinstance(model, DeepVO):
                estimate = meta_poses(relative_to_global(model(observations, actions)[0]), h)
            else:
                estimate = model(features, relative)[-1]
            out[name].append(estimate.cpu().numpy())
    return {name: np.concatenate(values) for name, values in out.items()}


def evaluate(run: Run, models: dict[str, torch.nn.Module], examples: int = 3) -> dict[str, Any]:
    """Every model's metrics on every test split: RMSE, drift %, error by step, ``examples`` trajectories."""
    result: dict[str, Any] = {}
    for name, split in run.test_sets.items():
        poses = predict(run, split, models)
        truth = poses.pop("truth")
        scores = {}
        for model, estimate in poses.items():
            translation, rotation = metrics.drift_percent(estimate, truth)
            by_step = metrics.error_by_step(estimate, truth)
            scores[model] = {
                "rmse": metrics.global_rmse(estimate, truth),
                "translation_percent": translation,
                "rotation_percent": rotation,
                "by_step": {key: np.round(value, 5).tolist() for key, value in by_step.items()},
                "examples": np.round(estimate[:examples], 4).tolist(),
            }
        scores["truth"] = {"examples": np.round(truth[:examples], 4).tolist()}
        result[name] = scores
    return result


def train(config: TrainConfig, progress_bar: bool = True, log: Callable[[str], None] = print) -> dict[str, Any]:
    """Run every stage (resuming what a previous call left) and evaluate; write and return ``metrics.json``'s content."""
    run = Run(config, progress_bar, log)
    run.train_local()
    models: dict[str, torch.nn.Module] = dict(run.train_global())
    if config.deepvo:
        models["deepvo"] = run.train_deepvo()
    result = {
        "test": evaluate(run, models),
        "stage_seconds": run.stage_seconds,
        "local_train_loss": torch.load(run.out / "local.pt", weights_only=False)["state"]["losses"][-5:],
    }
    (run.out / "metrics.json").write_text(json.dumps(result))
    return result


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        description="Train the Neural Graph Optimizer in stages (local, then global); rerun to resume."
    )
    defaults = TrainConfig(out="")
    for item in dataclasses.fields(TrainConfig):
        flag = "--" + item.name.replace("_", "-")
        value = getattr(defaults, item.name)
        if item.name == "out":
            parser.add_argument(flag, required=True, help="the run directory")
        elif isinstance(value, bool):
            parser.add_argument(flag, action=argparse.BooleanOptionalAction, default=value)
        elif isinstance(value, list):
            parser.add_argument(flag, type=int, nargs="+", default=value)
        else:
            parser.add_argument(flag, type=type(value), default=value)
    args = parser.parse_args(argv)
    result = train(TrainConfig(**vars(args)))
    for split, scores in result["test"].items():
        for model, score in scores.items():
            if "rmse" in score:
                drift = f"{score['translation_percent']:.2f}% / {score['rotation_percent']:.3f}%"
                print(f"{split} {model}: RMSE {score['rmse']:.3f}, drift {drift}")


if __name__ == "__main__":
    main()
