"""Active Neural Localization against Markov and Active Markov Localization on 2D mazes (thesis Table 3.9), at a CPU budget.

Table ``localization`` (raw results in ``results/raw/localization/``). Every method plays episodes
of :class:`~sb3_memory.envs.localization_maze.LocalizationMaze` on the held-out test mazes
(``split="test"``) with the exact belief filter of the one-hot depth model, through one loop
(:func:`sb3_memory.localization.baselines.localize`: ``n_envs`` episodes in lock-step); only the
action choice differs, so the times per 1000 episodes compare the methods on one footing:

* ``Markov``: random actions (one cell per maze size x episode length x seed);
* ``AML n_l=.. n_g=.. n_m=..``: generalized Active Markov Localization, every setting of the
  thesis's sweep (n_l in {1, 5, 10}, n_g in {1, n_l}, n_m in {5, 10}; its n_l = 15 enumerates
  3^15 = 14M sequences per plan, out of reach here). A setting is first run on ``probe`` episodes;
  one whose time per 1000 episodes would exceed ``aml_cap_seconds`` is recorded as over the cap and
  stops there, and a costlier setting (n_g = 1 instead of n_l, n_m = 10 instead of 5) is then not
  run in that column. The table builder picks AML (fast) and AML (slow) from these runs by runtime, as the
  thesis does (see ``result_tables/localization.py``);
* ``ANL``: the Active Neural Localizer (:class:`~sb3_memory.localization.policy.ActiveNeuralLocalizationPolicy`)
  trained by MemoryPPO on the training mazes of one size at the short episode length, with the
  env's reward (the belief at the true pose after each step, the thesis's reward for localizing
  early), then scored at both episode lengths of the size with sampled actions.

* ``Markov (views, CNN)`` / ``Markov (views, pixels)``: the Table 3.10 analogue on 15x15 mazes:
  Markov Localization from first-person views with 10, 5 or 0 landmark walls
  (:mod:`sb3_memory.localization.views`), the likelihood from a CNN perceptual model trained
  through the filter on training mazes whose landmarks take the "seen" colours, or from the raw
  pixels; scored on the test mazes with seen and with unseen landmark colours.
* ``AML (views, CNN) n_l=.. n_g=.. n_m=..``: AML filtering with the same CNN's likelihood maps; it
  plans with the map design's geometry (which poses see the same depth, as in 2D), since the
  views of poses it has not visited are what it cannot foresee exactly (:data:`VIEWS_AML`).
* ``ANL (views, CNN)``: the Active Neural Localizer trained on the 2D mazes of the views' size
  (the depth model's beliefs, as the ``ANL`` cells) and then run, without fine-tuning, on the
  beliefs the CNN's likelihood maps give: its policy reads only the belief and the map design,
  which is how the thesis transfers it between ViZDoom and Unreal (§3.4.4, domain adaptation).
  The training runs once per seed and process and serves the landmark counts of that seed.

Seed ``s`` of every method plays the test episodes whose env seeds start at ``1000 s``, so the
methods meet the same mazes and start poses. A cell's ``budget`` is its episodes (baselines) or
training steps (ANL).

Run (from the repository root)::

    python benchmarks/localization.py            # sizes 7, 15, 21; about an hour on 2 cores
    python benchmarks/localization.py --quick    # 7x7 only, tiny budgets: a minute
    python benchmarks/localization.py --full     # 1000 episodes per AML setting, ANL 10x longer: many hours
    python benchmarks/regenerate.py --tables localization

A rerun skips the cells already recorded with the same config (see :mod:`harness`).
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from common import RAW
from harness import Cell, run_grid

TABLE = "localization"
#: Episode lengths of thesis Table 3.9 by maze size (the short, then the long setting).
EPISODE_LENGTHS = {7: (15, 30), 15: (20, 40), 21: (30, 60)}
#: The generalized AML sweep of thesis §3.4.3 that a CPU affords: (n_l, n_g, n_m).
AML_SETTINGS = [(n_l, n_g, n_m) for n_l in (1, 5, 10) for n_g in sorted({1, n_l}) for n_m in (5, 10)]
#: Test episodes of one seed start at env seed ``EPISODE_SEED_STRIDE * seed``.
EPISODE_SEED_STRIDE = 1000
#: The AML settings run on the first-person views: those picked as AML (fast) / (slow) on the 2D 15x15
#: mazes (the views' size), (n_l, n_g, n_m).
VIEWS_AML = [(5, 5, 10), (5, 1, 10)]
#: ANL training steps for the views cells (the 2D ANL's budget at 15x15).
VIEWS_ANL_STEPS = 40_000
QUICK_VIEWS_ANL_STEPS = 2_000


@dataclasses.dataclass(frozen=True)
class Config:
    """The settings every cell shares (the table header prints them)."""

    sizes: tuple[int, ...] = (7, 15, 21)
    n_envs: int = 50  # episodes in lock-step when scoring
    markov_episodes: int = 1000
    markov_seeds: tuple[int, ...] = (0, 1)
    aml_episodes: int = 100
    aml_seeds: tuple[int, ...] = (0, 1)
    aml_probe: int = 8
    aml_cap_seconds: float = 1200.0  # per 1000 episodes
    anl_seeds: tuple[int, ...] = (0, 1)
    anl_steps: tuple[int, ...] = (80_000, 40_000, 25_000)  # per size, in the order of ``sizes``
    anl_episodes: int = 500
    n_train_envs: int = 16
    n_steps: int = 60
    batch_size: int = 480
    n_epochs: int = 4
    learning_rate: float = 1e-3
    ent_coef: float = 0.01
    gamma: float = 0.99
    conv_channels: int = 16
    hidden_size: int = 256
    normalize_belief: bool = True
    device: str = "cpu"


@dataclasses.dataclass(frozen=True)
class ViewsConfig:
    """The settings of the first-person views cells (Table 3.10 analogue)."""

    size: int = 15
    landmarks: tuple[int, ...] = (10, 5, 0)
    seeds: tuple[int, ...] = (0, 1)
    train_steps: int = 150
    episodes: int = 100
    n_envs: int = 16


QUICK = dict(
    sizes=(7,),
    n_envs=16,
    markov_episodes=64,
    markov_seeds=(0,),
    aml_episodes=16,
    aml_seeds=(0,),
    aml_probe=8,
    anl_seeds=(0,),
    anl_steps=(4_000,),
    anl_episodes=32,
)
QUICK_VIEWS = dict(size=7, landmarks=(5,), seeds=(0,), train_steps=5, episodes=16)
QUICK_AML = [(1, 1, 5), (5, 5, 5)]
#: Toward the thesis's scale: 1000 episodes per AML setting, 3 seeds, ANL 10x longer (many hours on 2 cores).
FULL = dict(
    aml_episodes=1000,
    aml_seeds=(0, 1, 2),
    anl_seeds=(0, 1, 2),
    markov_seeds=(0, 1, 2),
    anl_episodes=1000,
    anl_steps=(3_000_000, 1_500_000, 1_000_000),
    aml_cap_seconds=20_000.0,
)


def _label(size: int, length: int) -> str:
    return f"maze{size}-L{length}"


def _parse(label: str) -> tuple[int, int]:
    size, length = label.removeprefix("maze").split("-L")
    return int(size), int(length)


def _result(result: Any) -> dict[str, Any]:
    return {
        "accuracy": result.accuracy,
        "episodes": result.episodes,
        "seconds": result.seconds,
        "seconds_per_1000": result.seconds_per_1000,
        "correct": [int(c) for c in result.correct],
    }


def run_cell(cell: Cell, config: dict[str, Any]) -> dict[str, Any]:
    """One cell: a baseline's episodes, or an ANL training run and its scoring (module level: runs in a worker)."""

    import torch as th

    from sb3_memory.localization.active_markov import ActiveMarkovSettings
    from sb3_memory.localization.baselines import ActiveMarkovActions, PolicyActions, localize, markov_localization

    first = EPISODE_SEED_STRIDE * cell.seed
    as_tuples = {k: tuple(v) if isinstance(v, list) else v for k, v in config.items()}
    if "(views" in cell.policy:
        return _views_cell(cell, ViewsConfig(**as_tuples), first)
    settings = Config(**as_tuples)
    if cell.policy == "Markov":
        size, length = _parse(cell.env_id)
        return _result(
            markov_localization(size, episode_length=length, n_episodes=cell.budget, n_envs=settings.n_envs, seed=first)
        )
    if cell.policy.startswith("AML"):
        size, length = _parse(cell.env_id)
        n_l, n_g, n_m = (int(part.split("=")[1]) for part in cell.policy.split()[1:])
        aml = ActiveMarkovSettings(n_l, n_g, n_m)
        probe = localize(
            size,
            ActiveMarkovActions(aml),
            episode_length=length,
            n_episodes=settings.aml_probe,
            n_envs=settings.n_envs,
            seed=first,
        )
        if probe.seconds_per_1000 > settings.aml_cap_seconds or cell.budget <= settings.aml_probe:
            return {**_result(probe), "over_cap": probe.seconds_per_1000 > settings.aml_cap_seconds}
        rest = localize(
            size,
            ActiveMarkovActions(aml),
            episode_length=length,
            n_episodes=cell.budget - settings.aml_probe,
            n_envs=settings.n_envs,
            seed=first + settings.aml_probe,
        )
        correct = [*probe.correct.tolist(), *rest.correct.tolist()]
        seconds = probe.seconds + rest.seconds
        return {
            "accuracy": sum(correct) / len(correct),
            "episodes": len(correct),
            "seconds": seconds,
            "seconds_per_1000": 1000 * seconds / len(correct),
            "correct": [int(c) for c in correct],
            "over_cap": False,
        }
    # ANL: train on the training mazes at the short length, score on the test mazes at both lengths.
    size = int(cell.env_id.removeprefix("maze"))
    short, long = EPISODE_LENGTHS[size]
    model, train_seconds = train_anl(size, cell.seed, cell.budget, settings)
    scores = {}
    for length in (short, long):
        th.manual_seed(cell.seed)
        result = localize(
            size,
            PolicyActions(model.policy),
            episode_length=length,
            n_episodes=settings.anl_episodes,
            n_envs=settings.n_envs,
            seed=first,
        )
        scores[str(length)] = _result(result)
    return {"train_seconds": train_seconds, "train_steps": int(model.num_timesteps), "by_length": scores}


def train_anl(size: int, seed: int, steps: int, settings: Config) -> tuple[Any, float]:
    """Train the Active Neural Localizer by MemoryPPO on the 2D training mazes of ``size`` at the short
    episode length; return the model and the training's wall seconds."""
    import time

    from stable_baselines3.common.env_util import make_vec_env

    from sb3_memory import MemoryPPO
    from sb3_memory.localization.policy import ActiveNeuralLocalizationPolicy

    env = make_vec_env("sb3_memory/LocalizationMaze-v0", n_envs=settings.n_train_envs, seed=seed, env_kwargs=dict(maze_size=size))
    model = MemoryPPO(
        ActiveNeuralLocalizationPolicy,
        env,
        n_steps=settings.n_steps,
        batch_size=settings.batch_size,
        n_epochs=settings.n_epochs,
        seq_len=EPISODE_LENGTHS[size][0],
        learning_rate=settings.learning_rate,
        ent_coef=settings.ent_coef,
        gamma=settings.gamma,
        seed=seed,
        device=settings.device,
        policy_kwargs=dict(
            conv_channels=settings.conv_channels, hidden_size=settings.hidden_size, normalize_belief=settings.normalize_belief
        ),
    )
    start = time.perf_counter()
    model.learn(steps)
    seconds = time.perf_counter() - start
    env.close()
    return model, seconds


@functools.lru_cache(maxsize=1)
def _views_anl(size: int, seed: int, steps: int) -> tuple[Any, float]:
    """The ANL the views cells of one seed share (trained with :class:`Config`'s defaults), once per process."""
    return train_anl(size, seed, steps, Config())


def _views_cell(cell: Cell, settings: ViewsConfig, first: int) -> dict[str, Any]:
    """Localization from first-person views (Table 3.10 analogue), scored with seen and unseen landmark colours.

    ``Markov (views, CNN)``: random actions, a CNN perceptual model trained on seen-colour landmarks for
    ``cell.budget`` steps; ``Markov (views, pixels)``: the raw pixels' cosine; ``AML (views, CNN) n_l=..``:
    AML's actions; ``ANL (views, CNN)``: the 2D-trained ANL (``cell.budget`` training steps). The AML and ANL
    cells train the CNN as the Markov cell of their seed does (``settings.train_steps``, the same seed).
    """
    import time

    import torch as th

    from sb3_memory.localization.active_markov import ActiveMarkovSettings
    from sb3_memory.localization.baselines import ActiveMarkovActions, PolicyActions, RandomActions, localize
    from sb3_memory.localization.perception import landmark_colours
    from sb3_memory.localization.views import ViewPerception, pixel_likelihood, train_view_likelihood

    landmarks = int(cell.env_id.split("landmarks")[1])
    method = cell.policy.split()[0]
    anl_seconds = None
    if method == "ANL":
        anl, anl_seconds = _views_anl(settings.size, cell.seed, cell.budget)
        choose: Any = PolicyActions(anl.policy)
    elif method == "AML":
        n_l, n_g, n_m = (int(part.split("=")[1]) for part in cell.policy.split()[3:])
        choose = ActiveMarkovActions(ActiveMarkovSettings(n_l, n_g, n_m))
    else:
        choose = RandomActions()
    start = time.perf_counter()
    if "CNN" in cell.policy:
        steps = cell.budget if method == "Markov" else settings.train_steps
        model = train_view_likelihood(settings.size, landmarks, steps=steps, seed=cell.seed)
    else:
        model = pixel_likelihood()
    train_seconds = time.perf_counter() - start
    scores = {}
    for colours in ("seen", "unseen"):
        th.manual_seed(cell.seed)  # the ANL samples its actions
        perception = ViewPerception(model, landmarks, landmark_colours(20, seen=colours == "seen"), seed=first)
        length = EPISODE_LENGTHS[settings.size][0] if settings.size in EPISODE_LENGTHS else 20
        result = localize(
            settings.size,
            choose,
            episode_length=length,
            n_episodes=settings.episodes,
            n_envs=settings.n_envs,
            seed=first,
            perception=perception,
        )
        scores[colours] = _result(result)
    found = {"train_seconds": train_seconds, "by_colours": scores}
    return found if anl_seconds is None else {**found, "anl_train_seconds": anl_seconds}


def cells(
    config: Config,
    aml_settings: Sequence[tuple[int, int, int]],
    views_config: ViewsConfig,
    views_aml: Sequence[tuple[int, int, int]] = VIEWS_AML,
    views_anl_steps: int = VIEWS_ANL_STEPS,
) -> list[tuple[str, list[Cell]]]:
    """The grid as ``(record kind, cells)`` groups in the order they run: Markov, the AML settings of small
    look-ahead, ANL, the first-person views (Markov, AML, ANL), then the AML settings of look-ahead 10
    (the costly ones last)."""
    markov, cheap, costly, anl = [], [], [], []
    for size, steps in zip(config.sizes, config.anl_steps, strict=True):
        for length in EPISODE_LENGTHS[size]:
            label = _label(size, length)
            markov += [Cell(label, "Markov", seed, config.markov_episodes) for seed in config.markov_seeds]
            for n_l, n_g, n_m in aml_settings:
                group = costly if n_l >= 10 else cheap
                group += [
                    Cell(label, f"AML n_l={n_l} n_g={n_g} n_m={n_m}", seed, config.aml_episodes) for seed in config.aml_seeds
                ]
        anl += [Cell(f"maze{size}", "ANL", seed, steps) for seed in config.anl_seeds]
    anl.sort(key=lambda cell: cell.seed)  # every size once before any second seed: a cut run still covers the sizes
    views = [
        Cell(
            f"maze{views_config.size}-landmarks{k}",
            f"Markov (views, {model})",
            seed,
            views_config.train_steps if model == "CNN" else 0,
        )
        for k in views_config.landmarks
        for model, seeds in (("CNN", views_config.seeds), ("pixels", views_config.seeds[:1]))
        for seed in seeds
    ]
    views += [
        Cell(f"maze{views_config.size}-landmarks{k}", f"AML (views, CNN) n_l={n_l} n_g={n_g} n_m={n_m}", seed, 0)
        for n_l, n_g, n_m in views_aml
        for k in views_config.landmarks
        for seed in views_config.seeds
    ]
    # Seed by seed, so that the landmark counts of a seed share one ANL training (:func:`_views_anl`).
    views += [
        Cell(f"maze{views_config.size}-landmarks{k}", "ANL (views, CNN)", seed, views_anl_steps)
        for seed in views_config.seeds
        for k in views_config.landmarks
    ]
    return [("markov", markov), ("aml", cheap), ("anl", anl), ("views", views), ("aml", costly)]


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    budget = parser.add_mutually_exclusive_group()
    budget.add_argument("--quick", action="store_true", help="7x7 only, two AML settings, 4k ANL steps (a minute)")
    budget.add_argument("--full", action="store_true", help="1000 episodes per AML setting, 3 seeds, ANL trained 10x longer")
    methods = ["Markov", "AML", "ANL", "Views"]
    parser.add_argument("--methods", nargs="+", default=methods, choices=methods, help="the parts of the grid to run")
    parser.add_argument("--out", type=Path, default=RAW / TABLE)
    args = parser.parse_args(argv)
    config = Config(**QUICK) if args.quick else Config(**FULL) if args.full else Config()
    # As JSON reads it back (lists, not tuples): a rerun recognises the cells done with this config.
    record = json.loads(json.dumps(dataclasses.asdict(config)))
    views_config = ViewsConfig(**QUICK_VIEWS) if args.quick else ViewsConfig()
    views_record = json.loads(json.dumps(dataclasses.asdict(views_config)))
    views_aml = QUICK_AML[1:] if args.quick else VIEWS_AML
    views_anl_steps = QUICK_VIEWS_ANL_STEPS if args.quick else VIEWS_ANL_STEPS
    for kind, group in cells(config, QUICK_AML if args.quick else AML_SETTINGS, views_config, views_aml, views_anl_steps):
        chosen = [c for c in group if ("Views" if kind == "views" else c.policy.split()[0]) in args.methods]
        if kind == "aml" and chosen and "n_l=10" in chosen[0].policy:
            _run_costly(chosen, record, args.out)
        elif chosen:
            shared = views_record if kind == "views" else record
            run_grid(chosen, run_cell, table=TABLE, kind=kind, config=shared, out=args.out, workers=1)


def _over_cap(out: Path, config: dict[str, Any]) -> set[tuple[str, str]]:
    """``(column, setting)`` pairs with a recorded run over the runtime cap."""
    found = set()
    for path in out.glob("*.jsonl") if out.exists() else []:
        for line in path.read_text(encoding="utf-8").splitlines():
            try:
                entry = json.loads(line)
            except json.JSONDecodeError:
                continue
            if entry.get("kind") == "aml" and entry.get("config") == config and entry["metrics"].get("over_cap"):
                found.add((entry["cell"]["env_id"], entry["cell"]["policy"]))
    return found


def _run_costly(chosen: list[Cell], config: dict[str, Any], out: Path) -> None:
    """The look-ahead-10 settings, cheapest first (n_g = n_l before n_g = 1, n_m = 5 before 10): a setting is
    not run in a column where a cheaper one was over the cap (it costs at least as much)."""
    rank = {policy: index for index, policy in enumerate(f"AML n_l=10 n_g={g} n_m={m}" for g in (10, 1) for m in (5, 10))}
    for policy in sorted({c.policy for c in chosen}, key=lambda p: rank.get(p, len(rank))):
        over = _over_cap(out, config)
        cheaper = [p for p, index in rank.items() if index < rank.get(policy, len(rank))]
        todo = [c for c in chosen if c.policy == policy and not any((c.env_id, p) in over for p in cheaper)]
        if todo:
            run_grid(todo, run_cell, table=TABLE, kind="aml", config=config, out=out, workers=1)


if __name__ == "__main__":
    main()
