"""Per-env hyperparameters of :class:`~sb3_memory.MemoryPPO`, as YAML files shipped with the package.

Each registered env ``sb3_memory/<Name>-v0`` has ``<Name>.yml`` beside this module; Meta-World ids
(``metaworld/...``) read ``metaworld.yml``, highway-env ids ``highway.yml``, and every other id
``default.yml`` alone. A file is a plain YAML mapping read with ``yaml.safe_load`` (no Python is
evaluated). Its keys are the arguments of ``MemoryPPO`` (``n_steps``, ``batch_size``, ``seq_len``,
``learning_rate``, ``policy_kwargs``, ...) and

* ``policy`` — a name of :attr:`MemoryPPO.policy_aliases` (``MlpGruPolicy``, ...);
* ``n_envs`` — envs stepped side by side; ``n_timesteps`` — the training budget in env steps;
* ``env_kwargs`` — constructor options of the env (``gym.make(env_id, **env_kwargs)``);
* ``meta_trials`` — play RL² meta-episodes of that many trials (:class:`~sb3_memory.MetaEpisode`),
  ``null`` or 0 for plain episodes; ``n_exploit`` — ERL²: the number of final exploit trials.

:func:`load_hparams` merges, key by key, ``default.yml``, the env's file and a file of the user's.
``env_kwargs`` is merged one level deep, so a file may change one option of the env. A file's
``policy_kwargs`` replaces the earlier one as a whole: the options of one memory (``lstm_hidden_size``)
are no options of another (GTrXL's ``memory_kwargs``), and a merge could never remove one. The
shipped files' ``policy_kwargs`` are written for their own ``policy``; when the policy trained has
another memory kind, or no file sets ``policy_kwargs``, the kind's defaults of ``memory_kinds.yml``
are used (:func:`default_policy_kwargs`). A user's file's ``policy_kwargs`` are always used.

>>> hparams = load_hparams("sb3_memory/CueRecall-v0")
>>> hparams["policy"], hparams["env_kwargs"]
('MlpGruPolicy', {'n_cues': 2, 'delay': 8})
"""

from __future__ import annotations

import copy
import inspect
import numbers
from pathlib import Path
from typing import Any

import yaml
from stable_baselines3 import PPO
from stable_baselines3.common.policies import ActorCriticPolicy
from torch import nn

from sb3_memory.ppo import MemoryPPO

HPARAMS_DIR = Path(__file__).resolve().parent
DEFAULT_FILE = HPARAMS_DIR / "default.yml"
#: ``policy_kwargs`` per memory kind (not a hyperparameter file: a mapping of kinds).
MEMORY_KINDS_FILE = HPARAMS_DIR / "memory_kinds.yml"

#: Keys that are not ``MemoryPPO`` arguments: how the env is built and how long training runs.
RUN_KEYS = ("policy", "n_envs", "n_timesteps", "env_kwargs", "meta_trials", "n_exploit")
#: ``MemoryPPO`` arguments that the command line sets, not a hyperparameter file.
_COMMAND_LINE_ARGS = ("self", "policy", "env", "tensorboard_log", "verbose", "seed", "device", "_init_setup_model")
_MAPPING_KEYS = ("env_kwargs", "policy_kwargs")
_FLOAT_KEYS = (
    "learning_rate",
    "gamma",
    "gae_lambda",
    "clip_range",
    "clip_range_vf",
    "ent_coef",
    "vf_coef",
    "max_grad_norm",
    "target_kl",
)
_POSITIVE_INT_KEYS = ("n_envs", "n_timesteps", "n_steps", "n_epochs", "batch_size", "seq_len")
#: First words of highway-env's ids (``highway-fast-v0``, ``merge-v0``, ``two-way-v0``, ...).
HIGHWAY_PREFIXES = ("highway", "merge", "roundabout", "intersection", "racetrack", "parking", "exit", "two", "u", "lane")


class HyperparameterError(ValueError):
    """A hyperparameter file (or value) that cannot be used; the message says what to change."""


def memory_ppo_args() -> tuple[str, ...]:
    """The ``MemoryPPO`` constructor arguments a hyperparameter file may set."""
    return tuple(name for name in inspect.signature(MemoryPPO.__init__).parameters if name not in _COMMAND_LINE_ARGS)


def valid_keys() -> tuple[str, ...]:
    """Every key a hyperparameter file may hold, sorted."""
    return tuple(sorted({*RUN_KEYS, *memory_ppo_args()}))


def hparams_file(env_id: str) -> Path | None:
    """The shipped file for ``env_id`` besides ``default.yml``, or None (foreign ids use the default alone).

    :param env_id: a gymnasium id (``"sb3_memory/CueRecall-v0"``, ``"metaworld/reach-v3"``, ``"CartPole-v1"``).
    """
    if env_id.startswith("sb3_memory/"):
        name = env_id.removeprefix("sb3_memory/").rsplit("-v", 1)[0]
    elif env_id.startswith("metaworld/"):
        name = "metaworld"
    elif env_id.split("-", 1)[0] in HIGHWAY_PREFIXES:
        name = "highway"
    else:
        return None
    path = HPARAMS_DIR / f"{name}.yml"
    return path if path.is_file() else None


def read_hparams_file(path: str | Path) -> dict[str, Any]:
    """Read and check one hyperparameter file.

    :param path: a YAML file holding a mapping of the keys in :func:`valid_keys`.
    :raises HyperparameterError: the file is missing, is not YAML, is not a mapping or has a bad key or value.
    """
    path = Path(path)
    if not path.is_file():
        raise HyperparameterError(f"hyperparameter file {path} does not exist")
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except yaml.YAMLError as error:
        raise HyperparameterError(f"{path} is not valid YAML: {error}") from error
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise HyperparameterError(
            f"{path} must hold a YAML mapping of hyperparameters (key: value lines, e.g. 'n_steps: 128'), "
            f"not a {type(data).__name__}"
        )
    return check_hparams(data, source=str(path))


def check_hparams(hparams: dict[str, Any], source: str = "hyperparameters") -> dict[str, Any]:
    """Validate keys and value types; return a copy with YAML 1.1's string floats (``3e-4``) read as floats.

    :param hparams: a mapping of keys from :func:`valid_keys`.
    :param source: where the mapping came from, for the error messages.
    :raises HyperparameterError: naming the bad key and what it should be.
    """
    valid = valid_keys()
    checked: dict[str, Any] = {}
    for key, value in hparams.items():
        if key not in valid:
            raise HyperparameterError(f"{source}: unknown key {key!r}; valid keys are {', '.join(valid)}")
        if key in _MAPPING_KEYS:
            if value is None:
                value = {}
            if not isinstance(value, dict):
                raise HyperparameterError(f"{source}: {key} must be a mapping (e.g. '{key}: {{name: value}}'), got {value!r}")
            value = dict(value)
        elif key == "policy":
            try:
                policy_class(value)
            except HyperparameterError as error:
                raise HyperparameterError(f"{source}: {error}") from None
        elif key in _FLOAT_KEYS and value is not None:
            value = _as_float(key, value, source)
        elif key in _POSITIVE_INT_KEYS and value is not None:
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise HyperparameterError(f"{source}: {key} must be an integer >= 1, got {value!r}")
        elif (
            key in ("meta_trials", "n_exploit")
            and value is not None
            and (isinstance(value, bool) or not isinstance(value, int) or value < 0)
        ):
            raise HyperparameterError(f"{source}: {key} must be an integer >= 0 or null, got {value!r}")
        checked[key] = value
    return checked


def _as_float(key: str, value: Any, source: str) -> float:
    # PyYAML follows YAML 1.1, which reads 3e-4 (no dot) as a string: accept what float() parses,
    # nothing else (schedules as strings are not evaluated).
    if isinstance(value, bool):
        raise HyperparameterError(f"{source}: {key} must be a number, got {value!r}")
    if isinstance(value, numbers.Real):
        return float(value)
    if isinstance(value, str):
        try:
            return float(value)
        except ValueError:
            pass
    raise HyperparameterError(f"{source}: {key} must be a number (write 3.0e-4 or 0.0003), got {value!r}")


def merge_hparams(base: dict[str, Any], override: dict[str, Any]) -> dict[str, Any]:
    """``base`` updated key by key from ``override``; ``env_kwargs`` is merged one level deep, ``policy_kwargs`` replaced.

    :param base: the defaults.
    :param override: the keys to change.
    """
    merged = dict(base)
    for key, value in override.items():
        if key == "env_kwargs" and isinstance(merged.get(key), dict) and isinstance(value, dict):
            merged[key] = {**merged[key], **value}
        else:
            merged[key] = value
    return merged


def load_hparams(env_id: str, path: str | Path | None = None, policy: str | None = None) -> dict[str, Any]:
    """The hyperparameters for ``env_id``: ``default.yml``, then the env's own file, then ``path``, then ``policy``.

    ``policy_kwargs`` are the last file's that sets them, where that is the user's file or a shipped
    file whose policy has the memory kind of the policy trained; otherwise the kind's defaults
    (:func:`default_policy_kwargs`).

    :param env_id: a gymnasium id; ids without a shipped file get ``default.yml`` alone.
    :param path: a YAML file of the user's whose keys override the shipped ones.
    :param policy: the policy to train, overriding the files' (``--policy``).
    :return: a dict with every key of ``default.yml`` (``policy``, ``n_envs``, ``n_timesteps``, ...) and ``policy_kwargs``.
    :raises HyperparameterError: a file is not a mapping or has a bad key or value, or the policy is unknown.
    """
    own = hparams_file(env_id)
    layers = [read_hparams_file(DEFAULT_FILE)] + ([read_hparams_file(own)] if own is not None else [])
    hparams: dict[str, Any] = {}
    written_for: str | None = None  # the policy that the policy_kwargs in force were tuned for
    for layer in layers:
        hparams = merge_hparams(hparams, layer)
        if "policy_kwargs" in layer:
            written_for = hparams["policy"]
    if path is not None:
        mine = read_hparams_file(path)
        hparams = merge_hparams(hparams, mine)
        if "policy_kwargs" in mine:
            written_for = None  # the user's own: always used
    if policy is not None:
        hparams.update(check_hparams({"policy": policy}, source="--policy"))
    if "policy_kwargs" not in hparams or (written_for is not None and memory_kind(written_for) != memory_kind(hparams["policy"])):
        hparams["policy_kwargs"] = default_policy_kwargs(hparams["policy"])
    return hparams


def memory_kinds() -> dict[str, dict[str, Any]]:
    """The memory kinds of ``memory_kinds.yml``: name -> ``{"memories": [class names], "policy_kwargs": {...}}``."""
    kinds = yaml.safe_load(MEMORY_KINDS_FILE.read_text(encoding="utf-8"))
    for name, kind in kinds.items():
        if not (
            isinstance(kind, dict) and isinstance(kind.get("memories"), list) and isinstance(kind.get("policy_kwargs"), dict)
        ):
            raise HyperparameterError(f"{MEMORY_KINDS_FILE}: kind {name!r} needs a 'memories' list and a 'policy_kwargs' mapping")
    return kinds


def policy_class(policy: str | type) -> type:
    """The policy class of a name of :attr:`MemoryPPO.policy_aliases` (a class is returned as it is).

    :raises HyperparameterError: the name is not a MemoryPPO policy.
    """
    if isinstance(policy, type):
        return policy
    if not isinstance(policy, str) or policy not in MemoryPPO.policy_aliases:
        raise HyperparameterError(
            f"policy {policy!r} unknown; MemoryPPO's policies are {', '.join(sorted(MemoryPPO.policy_aliases))}"
        )
    return MemoryPPO.policy_aliases[policy]


def memory_kind(policy: str | type) -> str | None:
    """The kind in ``memory_kinds.yml`` of a policy's memory class (or of its nearest listed base class); None if unlisted.

    :param policy: a name of :attr:`MemoryPPO.policy_aliases` or a policy class.
    """
    memory = getattr(policy_class(policy), "memory_class", None)
    kinds = memory_kinds()
    for cls in memory.__mro__ if isinstance(memory, type) else ():
        for name, kind in kinds.items():
            if cls.__name__ in kind["memories"]:
                return name
    return None


def default_policy_kwargs(policy: str | type) -> dict[str, Any]:
    """The ``policy_kwargs`` of the policy's memory kind (``memory_kinds.yml``); ``{}`` for a memory of no listed kind.

    >>> default_policy_kwargs("MlpGruPolicy")
    {'lstm_hidden_size': 64}

    :param policy: a name of :attr:`MemoryPPO.policy_aliases` or a policy class.
    """
    kind = memory_kind(policy)
    return copy.deepcopy(memory_kinds()[kind]["policy_kwargs"]) if kind is not None else {}


def memory_ppo_kwargs(hparams: dict[str, Any]) -> dict[str, Any]:
    """The ``MemoryPPO`` keyword arguments of a hyperparameter dict: the run keys dropped, activation names as classes.

    :param hparams: a dict from :func:`load_hparams`.
    :raises HyperparameterError: ``policy_kwargs.activation_fn`` names no known activation.
    """
    kwargs = {key: value for key, value in hparams.items() if key not in RUN_KEYS}
    policy_kwargs = dict(kwargs.get("policy_kwargs") or {})
    if isinstance(policy_kwargs.get("activation_fn"), str):
        policy_kwargs["activation_fn"] = activation_class(policy_kwargs["activation_fn"])
    kwargs["policy_kwargs"] = policy_kwargs
    return kwargs


def activation_class(name: str) -> type:
    """The ``torch.nn`` activation named ``name`` (``"tanh"``, ``"ReLU"``, ``"nn.GELU"``, ...).

    :param name: the class name, any case, with or without ``nn.`` / ``torch.nn.``.
    :raises HyperparameterError: the name is not in the table.
    """
    # A fixed table rather than evaluating the string as the RL Zoo does.
    table = {cls.__name__.lower(): cls for cls in (nn.Tanh, nn.ReLU, nn.ELU, nn.LeakyReLU, nn.GELU, nn.SiLU)}
    key = name.removeprefix("torch.").removeprefix("nn.").lower()
    if key not in table:
        raise HyperparameterError(f"activation_fn {name!r} unknown; use one of {', '.join(c.__name__ for c in table.values())}")
    return table[key]


def feed_forward_kwargs(kwargs: dict[str, Any]) -> dict[str, Any]:
    """The part of :func:`memory_ppo_kwargs`'s result that SB3's ``PPO`` and its feed-forward policy take.

    Memory options (``seq_len``, ``lstm_hidden_size``, ``memory_kwargs``, ...) are dropped, so a
    baseline trains with the same budget, rollout and optimiser settings.

    :param kwargs: ``MemoryPPO`` keyword arguments.
    """
    ppo_args = set(inspect.signature(PPO.__init__).parameters)
    policy_args = set(inspect.signature(ActorCriticPolicy.__init__).parameters)
    baseline = {key: value for key, value in kwargs.items() if key in ppo_args}
    baseline["policy_kwargs"] = {key: value for key, value in (kwargs.get("policy_kwargs") or {}).items() if key in policy_args}
    return baseline


__all__ = [
    "HPARAMS_DIR",
    "MEMORY_KINDS_FILE",
    "RUN_KEYS",
    "HyperparameterError",
    "activation_class",
    "check_hparams",
    "default_policy_kwargs",
    "feed_forward_kwargs",
    "hparams_file",
    "load_hparams",
    "memory_kind",
    "memory_kinds",
    "memory_ppo_args",
    "memory_ppo_kwargs",
    "merge_hparams",
    "policy_class",
    "read_hparams_file",
    "valid_keys",
]
