"""Table ``training_profile``: the share of MemoryPPO's ``learn`` time each phase takes, per memory and env."""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path
from typing import Any

from result_tables import distinct, generated_line, load_table, machine_text, markdown_table, number, ordered, write_table

TABLE = "training_profile"
ENVS = ("CartPole-v1", "sb3_memory/CueRecall-v0")
ALGOS = ("MemoryPPO-LSTM", "MemoryPPO-GRU", "MemoryPPO-LSTM-128", "MemoryPPO-GTrXL")
#: (column, phase, what it is): the phases of ``learn`` shown as a share of it. Nested phases sit
#: after the phase they belong to; ``other`` is ``train`` minus its timed parts.
SHARES = (
    ("rollout", "rollout", "`collect_rollouts`"),
    ("acting", "rollout_policy", "the policy's forward per rollout step (in rollout)"),
    ("env", "env_step", "`VecEnv.step` (in rollout)"),
    ("train", "train", "`train`"),
    ("forward", "forward", "`evaluate_samples`: features, memories, heads (in train)"),
    ("memory fwd", "memory_forward", "the actor and critic memories' forward (in forward)"),
    ("backward", "backward", "`loss.backward()` (in train)"),
    ("loss", "loss", "the PPO terms from the outputs (in train)"),
    ("clip + optim", "clip_optimizer", "`clip_grad_norm_` and `optimizer.step` (in train)"),
    ("other", "train_other", "the rest of train: minibatch assembly, memory caches, logging"),
)


def _shares(record: dict[str, Any]) -> dict[str, float]:
    """Every phase of one record as a fraction of its ``learn`` seconds."""
    seconds = {key.removesuffix("_seconds"): float(value) for key, value in record.items() if key.endswith("_seconds")}
    seconds["clip_optimizer"] = seconds["clip"] + seconds["optimizer"]
    timed = ("forward", "backward", "loss", "clip_optimizer")
    seconds["train_other"] = max(0.0, seconds["train"] - sum(seconds[phase] for phase in timed))
    return {phase: value / seconds["learn"] for phase, value in seconds.items()}


def _memory_bound(record: dict[str, Any]) -> float:
    """The memories' forward and backward alone (real episode starts) over every minibatch, as a fraction of ``learn``."""
    return float(record["memory_ms_real_starts"]) * int(record["minibatches"]) / 1000 / float(record["learn_seconds"])


def build_training_profile(raw: Path, out: Path) -> list[Path]:
    """``training_profile.md`` and ``.csv`` from ``raw/training_profile/*.jsonl``.

    :return: the files written.
    """
    runs = load_table(raw, TABLE)
    records = [record for _, record in runs]
    grouped: dict[tuple[str, str], list[dict[str, Any]]] = defaultdict(list)
    for record in records:
        grouped[(record["env_id"], record["algo"])].append(record)
    envs = ordered((r["env_id"] for r in records), ENVS)
    algos = ordered((r["algo"] for r in records), ALGOS)
    share_rows, memory_rows, csv_rows = [], [], []
    for env_id in envs:
        for algo in algos:
            group = grouped.get((env_id, algo))
            if not group:
                continue
            shares = [_shares(record) for record in group]
            mean_share = {phase: sum(s[phase] for s in shares) / len(shares) for _, phase, _ in SHARES}
            fps = sum(float(r["fps"]) for r in group) / len(group)
            share_rows.append(
                [f"`{env_id}`", algo, str(len(group)), f"{fps:,.0f}", *(f"{100 * mean_share[p]:.0f}%" for _, p, _ in SHARES)]
            )
            real = sum(float(r["memory_ms_real_starts"]) for r in group) / len(group)
            none = sum(float(r["memory_ms_no_starts"]) for r in group) / len(group)
            bound = sum(_memory_bound(r) for r in group) / len(group)
            memory_rows.append([f"`{env_id}`", algo, f"{none:.2f}", f"{real:.2f}", f"{real / none:.2f}", f"{100 * bound:.0f}%"])
            shares_cells = [number(mean_share[phase]) for _, phase, _ in SHARES]
            csv_rows.append([env_id, algo, len(group), number(fps), *shares_cells, number(none), number(real)])
    timesteps = distinct(r["timesteps"] for r in records)
    lines = [
        "# Where MemoryPPO's training time goes",
        "",
        generated_line(TABLE, f"{len(runs)} measurements"),
        "",
        "## Setting",
        "",
        "- `MemoryPPO-LSTM` / `-GRU`: `ppo_throughput.py`'s models (hidden 256, a critic memory of its own); "
        "`MemoryPPO-LSTM-128` / `-GTrXL`: `gtrxl_training.py`'s (hidden 128; the GTrXL of its table). "
        "8 envs, `n_steps=128`, `batch_size=128`, `n_epochs=10`, `seq_len=64`, CPU, "
        f"torch threads {distinct(r['torch_threads'] for r in records)}.",
        f"- Each measurement: one rollout and its training as a warm-up, then `learn({timesteps})` with a "
        "timer around each phase that reads the thread's CPU time (torch and the envs run on that one thread), "
        "so the time other processes held the core is not counted; the share is the phase's CPU seconds over "
        "`learn`'s, the mean over the measurements (n); fps is timesteps per CPU second of `learn`.",
        f"- Machine: {machine_text(records)}. Other processes still share caches and memory bandwidth: "
        "the shares are what a profile can say, the speed tables hold the ratios.",
        "",
        "## Shares of `learn`",
        "",
        *[f"- **{column}**: {what}." for column, _, what in SHARES],
        "",
        *markdown_table(["env", "algorithm", "n", "fps", *(c for c, _, _ in SHARES)], share_rows, "llrr" + "r" * len(SHARES)),
        "",
        "## The memories alone, on the rollout's minibatches",
        "",
        "Milliseconds per minibatch of the actor and critic memories' forward and backward (as the ceiling of "
        "`ppo_throughput.py` times them), on the last rollout's minibatches, best of three passes: with no "
        "episode start inside the chunks (the ceiling's condition) and with the rollout's own. `bound`: the "
        "memories alone with the real starts over all minibatches trained, as a share of `learn` — what is "
        "left when everything but the memories is free.",
        "",
        *markdown_table(["env", "algorithm", "no starts ms", "real starts ms", "real / none", "bound"], memory_rows, "llrrrr"),
        "",
    ]
    header = ["env_id", "algo", "n", "fps", *(phase for _, phase, _ in SHARES), "memory_ms_no_starts", "memory_ms_real_starts"]
    return write_table(out, TABLE, lines, header, csv_rows)


def _mean(group: list[dict[str, Any]], key: str) -> float:
    return sum(float(record[key]) for record in group) / len(group)


def where_the_time_goes(raw: Path, algos: tuple[str, ...]) -> list[str]:
    """A speed table's "where the time goes" lines for ``algos``, from ``raw/training_profile/`` (none if absent).

    Per env and algorithm: the memories' forward and backward alone (with the rollout's episode starts,
    over every minibatch) as a share of ``learn``, what the episode starts cost the memories over the
    ceiling's start-free chunks, the rollout's share, the rest; and ``ceiling / (memories + rollout)``:
    the ratio to the ceiling MemoryPPO would reach if the update cost nothing but the memories.
    """
    if not any((raw / TABLE).glob("*.jsonl")):
        return []
    grouped: dict[tuple[str, str], list[dict[str, Any]]] = defaultdict(list)
    for _, record in load_table(raw, TABLE):
        if record["algo"] in algos:
            grouped[(record["env_id"], record["algo"])].append(record)
    lines = [
        "### Where the time goes",
        "",
        f"From `training_profile.md` (`python benchmarks/training_profile.py`, {sum(map(len, grouped.values()))} "
        "measurements): per env and algorithm, the actor and critic memories' forward and backward alone on the "
        "rollout's own minibatches as a share of `learn`, what the rollout's episode starts cost them against "
        "start-free chunks (the ceiling's), the rollout's share (acting and env steps), and the rest of the update "
        "(features, heads, PPO terms, `clip_grad_norm_`, the optimizer, minibatch assembly). "
        "`free update`: ceiling time over (memories + rollout) time, the ratio to the ceiling if the update "
        "cost nothing but the memories; `headroom`: `learn` time over (memories + rollout) time, the most "
        "a faster update could still multiply MemoryPPO's fps by.",
        "",
    ]
    rows = []
    for env_id in ordered((env for env, _ in grouped), ENVS):
        for algo in ordered((a for _, a in grouped), ALGOS):
            group = grouped.get((env_id, algo))
            if not group:
                continue
            learn = _mean(group, "learn_seconds")
            minibatches = _mean(group, "minibatches")
            memories = _mean(group, "memory_ms_real_starts") * minibatches / 1000
            ceiling = _mean(group, "memory_ms_no_starts") * minibatches / 1000
            rollout = _mean(group, "rollout_seconds")
            rest = max(0.0, learn - memories - rollout)
            starts = _mean(group, "memory_ms_real_starts") / _mean(group, "memory_ms_no_starts")
            rows.append(
                [
                    f"`{env_id}`",
                    algo,
                    str(len(group)),
                    f"{100 * memories / learn:.0f}%",
                    f"{starts:.2f}x",
                    f"{100 * rollout / learn:.0f}%",
                    f"{100 * rest / learn:.0f}%",
                    f"{ceiling / (memories + rollout):.2f}",
                    f"{learn / (memories + rollout):.2f}x",
                ]
            )
    header = ["env", "algorithm", "n", "memories", "starts cost", "rollout", "rest", "free update", "headroom"]
    return [*lines, *markdown_table(header, rows, "llrrrrrrr"), ""]


def bound_against(raw: Path, algo: str, baseline: str) -> list[str]:
    """Lines on what bounds ``algo``'s fps ratio to ``baseline``'s, per env, from the profile (none if absent).

    The memories-alone cost ratio (real episode starts), and the fps ratio ``algo`` would reach if its
    update cost nothing but its memories while ``baseline`` stayed as profiled: ``baseline``'s
    ``learn`` seconds over ``algo``'s memories + rollout seconds (per timestep).
    """
    if not any((raw / TABLE).glob("*.jsonl")):
        return []
    grouped: dict[tuple[str, str], list[dict[str, Any]]] = defaultdict(list)
    for _, record in load_table(raw, TABLE):
        grouped[(record["env_id"], record["algo"])].append(record)
    lines = []
    for env_id in ordered((env for env, _ in grouped), ENVS):
        mine, theirs = grouped.get((env_id, algo)), grouped.get((env_id, baseline))
        if not mine or not theirs:
            continue
        memory_ratio = _mean(mine, "memory_ms_real_starts") / _mean(theirs, "memory_ms_real_starts")
        memories = _mean(mine, "memory_ms_real_starts") * _mean(mine, "minibatches") / 1000
        per_step_mine = (memories + _mean(mine, "rollout_seconds")) / _mean(mine, "timesteps")
        per_step_theirs = _mean(theirs, "learn_seconds") / _mean(theirs, "timesteps")
        measured = _mean(mine, "fps") / _mean(theirs, "fps")
        lines.append(
            f"- `{env_id}`: {algo}'s memories alone cost {memory_ratio:.1f}x {baseline}'s per minibatch; "
            f"with an update that cost nothing but its memories its fps ratio would be at most "
            f"{per_step_theirs / per_step_mine:.2f} (profiled ratio {measured:.2f})."
        )
    return [*lines, ""] if lines else []
