"""MetaEpisode: an RL² (and ERL²) meta-episode of several trials on one task (thesis §1.1.1, §5.1-5.2)."""

from __future__ import annotations

from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.core import ActType, ObsType

from sb3_memory.tasks.base import TaskDistribution
from sb3_memory.tasks.builtin import TaskEnvTasks, task_env
from sb3_memory.tasks.seed import SeedTasks
from sb3_memory.tasks.success import IS_SUCCESS_KEY, EpisodeSuccess

OBSERVATION_KEY = "observation"
PREV_ACTION_KEY = "prev_action"
PREV_REWARD_KEY = "prev_reward"
TRIAL_DONE_KEY = "trial_done"
EXPLOIT_KEY = "exploit"
META_KEYS = (PREV_ACTION_KEY, PREV_REWARD_KEY, TRIAL_DONE_KEY, EXPLOIT_KEY)


class MetaEpisode(gym.Wrapper[Any, ActType, ObsType, ActType], gym.utils.RecordConstructorArgs):
    """Play ``n_trials`` episodes of the inner env on one task, as one episode (RL², ERL²).

    At each reset the wrapper draws a task from ``tasks`` and fixes it on the inner env; the inner env
    is then reset ``n_trials`` times on that task. SB3 sees one meta-episode as one episode:
    ``terminated``/``truncated`` are returned only at the end of the last trial (with the inner env's
    flags of that step), so a memory policy keeps its state across trials and learns to adapt.

    **Any gymnasium env.** Without ``tasks=``, a suite env plays its own task family; any other env
    plays :class:`~sb3_memory.tasks.SeedTasks`: the task is a reset seed. Each meta-episode draws a
    seed from the wrapper's own generator (seeded by ``reset(seed=...)``, so meta-episodes are
    reproducible) and every one of its trials resets the inner env with that seed. A procedurally
    generated env thus keeps its layout across the trials (that is the task) and gets a new one in
    the next meta-episode; an env with a fixed layout repeats its start state in every trial. For a
    hidden task of your own (CartPole's pole length, say), subclass :class:`TaskDistribution`.

    **Observation.** A ``Dict`` with

    * ``"observation"`` — the inner observation (the keys of a ``Dict`` inner observation are kept as
      they are instead, since SB3 rejects nested ``Dict`` spaces);
    * ``"prev_action"`` — the previous action, flattened (one-hot for ``Discrete``, concatenated
      one-hots for ``MultiDiscrete``, clipped to the bounds for ``Box``), float32;
    * ``"prev_reward"`` — ``Box(1,)``: the previous *environment* reward (in ERL² exploration trials the
      agent still observes the reward that training does not get);
    * ``"trial_done"`` — ``Box(0, 1, (1,))``: 1 on the first observation of trials 2..n (the previous
      step ended a trial), else 0;
    * ``"exploit"`` — ``Box(0, 1, (1,))``, ERL² only: 1 during the exploit trials.

    The previous action, reward and flags are zeros at the meta-episode start. With ``flatten=True``
    the observation is one float32 ``Box``: the flattened inner observation followed by those entries
    in that order.

    **ERL²** (``n_exploit`` set): the first ``n_trials - n_exploit`` trials explore. Their reward is
    withheld from training (the step returns 0; ``info["env_reward"]`` has the real one) and summed
    separately as the explore return; the thesis uses ``n_exploit=1``.

    **Info.** The inner env's entries, and every step: ``"trial"`` (0-based index of the trial of
    this step), ``"exploit"``, ``"env_reward"`` and, where the task family reports success,
    ``"is_success"``: whether the *current trial* has succeeded so far (the steps' success signals of
    :meth:`TaskDistribution.step_success`, at any step or at all steps as
    :attr:`TaskDistribution.success_mode` says). The last step's is the last trial's success, the
    meta-episode's outcome after adapting (the thesis's exploit success): what SB3's
    ``rollout/success_rate`` and ``EvalCallback`` record for the meta-episode, and what
    ``sb3-memory evaluate`` and ``memory/success_rate`` report. At the end of a trial:
    ``"trial_return"`` (environment reward), ``"trial_success"`` (the same aggregate over that trial's
    steps; None without a signal), ``"trial_length"`` and ``"trial_final_observation"`` (the inner
    observation that ended the trial). At the end of the meta-episode, ``"meta_episode"``: a dict
    with lists ``"returns"``, ``"successes"``, ``"lengths"`` per trial and ``"return"``,
    ``"explore_return"``, ``"exploit_return"`` (environment reward sums), ``"task"``.

    :param env: the inner env (a task env of the suite, a Meta-World env from :class:`MetaWorldTasks`, a
        highway-env env, ...). It is never modified besides being reset and having its task set.
    :param tasks: the task distribution; default: the env's own family when it is a
        :class:`~sb3_memory.envs.base.TaskEnv` (its split), else :class:`~sb3_memory.tasks.SeedTasks`.
    :param n_trials: inner episodes per meta-episode (>= 1).
    :param n_exploit: ERL² mode: the number of final exploit trials (1 ..  ``n_trials``); None is RL²
        (every trial's reward is trained on, no exploit flag).
    :param flatten: return one flat ``Box`` instead of a ``Dict``.

    >>> from sb3_memory.envs import MontyHall
    >>> env = MetaEpisode(MontyHall(n_doors=3), n_trials=2)
    >>> sorted(env.observation_space.spaces)
    ['observation', 'prev_action', 'prev_reward', 'trial_done']
    >>> obs, info = env.reset(seed=0)
    >>> obs["prev_action"], obs["trial_done"]
    (array([0., 0., 0., 0.], dtype=float32), array([0.], dtype=float32))
    >>> obs, reward, terminated, truncated, info = env.step(0)  # the NOOP ends trial 0 ...
    >>> obs["prev_action"], obs["trial_done"], terminated, info["trial"]
    (array([1., 0., 0., 0.], dtype=float32), array([1.], dtype=float32), False, 0)
    >>> obs, reward, terminated, truncated, info = env.step(0)  # ... and trial 1 ends the meta-episode
    >>> terminated, info["meta_episode"]["returns"], info["is_success"]
    (True, [0.0, 0.0], False)

    Any gymnasium env, with the reset seed as the task: the trials of a meta-episode start alike.

    >>> env = MetaEpisode(gym.make("CartPole-v1"), n_trials=3)
    >>> env.tasks
    SeedTasks(split='train')
    >>> obs, info = env.reset(seed=0)
    >>> first = obs["observation"]
    >>> while not obs["trial_done"][0]:  # push left until the pole falls: trial 0 ends
    ...     obs, reward, terminated, truncated, info = env.step(0)
    >>> bool((obs["observation"] == first).all())  # trial 1 starts where trial 0 did
    True
    """

    def __init__(
        self,
        env: gym.Env[ObsType, ActType],
        tasks: TaskDistribution[Any] | None = None,
        n_trials: int = 2,
        *,
        n_exploit: int | None = None,
        flatten: bool = False,
    ) -> None:
        if isinstance(n_trials, bool) or int(n_trials) != n_trials or n_trials < 1:
            raise ValueError(f"n_trials must be an integer >= 1 (inner episodes per meta-episode), got {n_trials!r}")
        n_trials = int(n_trials)
        if n_exploit is not None and (int(n_exploit) != n_exploit or not 1 <= n_exploit <= n_trials):
            raise ValueError(
                f"n_exploit must be between 1 and n_trials={n_trials} (ERL²: the thesis uses 1), "
                f"or None for RL²; got {n_exploit!r}"
            )
        if tasks is None:
            tasks = SeedTasks() if task_env(env) is None else TaskEnvTasks.from_env(env)
        if not isinstance(tasks, TaskDistribution):
            raise ValueError(f"tasks must be a TaskDistribution, got {type(tasks).__name__}")
        tasks.check_env(env)
        gym.utils.RecordConstructorArgs.__init__(self, tasks=tasks, n_trials=n_trials, n_exploit=n_exploit, flatten=flatten)
        gym.Wrapper.__init__(self, env)

        self.tasks = tasks
        self.n_trials = n_trials
        self.n_exploit = None if n_exploit is None else int(n_exploit)
        self.n_explore = 0 if n_exploit is None else n_trials - int(n_exploit)
        self.flatten = bool(flatten)

        inner_space = env.observation_space
        flat_action = spaces.flatten_space(env.action_space)
        if not isinstance(flat_action, spaces.Box):
            raise ValueError(f"MetaEpisode cannot encode actions of {env.action_space} as a previous-action vector")
        self._action_low = np.asarray(flat_action.low, dtype=np.float32)
        self._action_high = np.asarray(flat_action.high, dtype=np.float32)
        meta_spaces: dict[str, spaces.Box] = {
            PREV_ACTION_KEY: spaces.Box(self._action_low, self._action_high, dtype=np.float32),
            PREV_REWARD_KEY: spaces.Box(-np.inf, np.inf, (1,), dtype=np.float32),
            TRIAL_DONE_KEY: spaces.Box(0.0, 1.0, (1,), dtype=np.float32),
        }
        if self.n_exploit is not None:
            meta_spaces[EXPLOIT_KEY] = spaces.Box(0.0, 1.0, (1,), dtype=np.float32)

        if isinstance(inner_space, spaces.Dict):
            clash = set(inner_space.spaces) & set(META_KEYS)
            if clash:
                raise ValueError(f"the inner observation already has the keys {sorted(clash)}; rename them before MetaEpisode")
            dict_space = spaces.Dict({**inner_space.spaces, **meta_spaces})
        else:
            dict_space = spaces.Dict({OBSERVATION_KEY: inner_space, **meta_spaces})
        self._dict_space = dict_space
        if self.flatten:
            inner_flat = spaces.flatten_space(inner_space)
            if not isinstance(inner_flat, spaces.Box):
                raise ValueError(f"flatten=True needs an inner observation space that flattens to a Box, got {inner_space}")
            lows = [np.asarray(inner_flat.low, dtype=np.float32)] + [np.asarray(s.low, np.float32) for s in meta_spaces.values()]  # type: ignore[attr-defined]
            highs = [np.asarray(inner_flat.high, dtype=np.float32)] + [
                np.asarray(s.high, np.float32) for s in meta_spaces.values()
            ]  # type: ignore[attr-defined]
            self.observation_space = spaces.Box(np.concatenate(lows), np.concatenate(highs), dtype=np.float32)
        else:
            self.observation_space = dict_space

        # A generator of the wrapper's own for the task draws, so they do not consume the inner env's.
        self._task_rng: np.random.Generator | None = None
        self._task: Any = None
        self._trial = 0
        self._running = False
        self._prev_action = np.zeros_like(self._action_low)
        self._prev_reward = 0.0
        self._trial_done = 0.0
        self._trial_success = EpisodeSuccess(tasks.success_mode)
        self._clear_meta_episode()

    # --- public state -----------------------------------------------------------------------

    @property
    def task(self) -> Any:
        """The task of the current meta-episode (None before the first reset)."""
        return self._task

    @property
    def trial(self) -> int:
        """The 0-based index of the current trial."""
        return self._trial

    # --- gymnasium API ------------------------------------------------------------------------

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict[str, Any]]:
        """Start a meta-episode: draw a task (or play ``options["task"]``) and reset the inner env on it.

        :param seed: seeds the task draws and (unless the task is itself a seed) the inner env.
        :param options: ``{"task": task}`` plays that task; other keys go to the inner reset.
        """
        if seed is not None:
            # Derived from the seed but distinct from the inner env's stream, which gets the seed itself.
            self._task_rng = np.random.default_rng([int(seed), 0x4D455441])
        elif self._task_rng is None:
            self._task_rng = np.random.default_rng()
        options = dict(options or {})
        task = options.pop("task") if "task" in options else self.tasks.sample(self._task_rng)
        self.tasks.set(self.env, task)
        self._task = task
        self._trial = 0
        self._clear_meta_episode()
        inner_seed = self.tasks.reset_seed(task, 0)
        obs, info = self.env.reset(seed=seed if inner_seed is None else inner_seed, options=self._inner_options(0, options))
        self._running = True
        self._prev_action = np.zeros_like(self._action_low)
        self._prev_reward = 0.0
        self._trial_done = 0.0
        return self._observation(obs), self._info(info)

    def step(self, action: ActType) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        """Step the inner env; at a trial's end reset it on the same task, at the last trial's end stop."""
        if not self._running:
            raise RuntimeError("the meta-episode is over (or never began): call reset() first")
        obs, reward, terminated, truncated, info = self.env.step(action)
        env_reward = float(reward)
        exploring = self._trial < self.n_explore
        info = self._info(info)
        info["env_reward"] = env_reward
        self._trial_return += env_reward
        self._trial_length += 1
        step_success = self.tasks.step_success(info)
        if self._trial_success.update(step_success) is not None:
            info[IS_SUCCESS_KEY] = self._trial_success.value
        if exploring:
            self._explore_return += env_reward
        else:
            self._exploit_return += env_reward

        self._prev_action = self._encode_action(action)
        self._prev_reward = env_reward
        self._trial_done = 0.0
        meta_terminated = meta_truncated = False
        if terminated or truncated:
            self._end_trial(info, obs)
            if self._trial + 1 >= self.n_trials:
                self._running = False
                meta_terminated, meta_truncated = bool(terminated), bool(truncated)
                info["meta_episode"] = self._summary()
            else:
                self._trial += 1
                obs, _ = self.env.reset(
                    seed=self.tasks.reset_seed(self._task, self._trial), options=self._inner_options(self._trial, {})
                )
                self._trial_done = 1.0
        # ERL²: exploration trials train on nothing; the agent still observes env_reward as prev_reward.
        train_reward = 0.0 if exploring else env_reward
        return self._observation(obs), train_reward, meta_terminated, meta_truncated, info

    # --- helpers --------------------------------------------------------------------------------

    def _inner_options(self, trial: int, extra: dict[str, Any]) -> dict[str, Any] | None:
        options = {**(self.tasks.reset_options(self._task, trial) or {}), **extra}
        return options or None

    def _clear_meta_episode(self) -> None:
        self._returns: list[float] = []
        self._successes: list[bool | None] = []
        self._lengths: list[int] = []
        self._explore_return = 0.0
        self._exploit_return = 0.0
        self._start_trial()

    def _start_trial(self) -> None:
        self._trial_return = 0.0
        self._trial_length = 0
        self._trial_success.reset()

    def _end_trial(self, info: dict[str, Any], final_observation: Any) -> None:
        success = self._trial_success.value
        info["trial_return"] = self._trial_return
        info["trial_success"] = success
        info["trial_length"] = self._trial_length
        info["trial_final_observation"] = final_observation
        self._returns.append(self._trial_return)
        self._successes.append(success)
        self._lengths.append(self._trial_length)
        self._start_trial()

    def _summary(self) -> dict[str, Any]:
        return {
            "returns": list(self._returns),
            "successes": list(self._successes),
            "lengths": list(self._lengths),
            "return": float(sum(self._returns)),
            "explore_return": self._explore_return,
            "exploit_return": self._exploit_return,
            "task": self._task,
        }

    def _info(self, info: dict[str, Any]) -> dict[str, Any]:
        info = dict(info)
        info["trial"] = self._trial
        info["exploit"] = self._trial >= self.n_explore
        return info

    def _encode_action(self, action: ActType) -> np.ndarray:
        flat = np.asarray(spaces.flatten(self.env.action_space, action), dtype=np.float32)
        return np.clip(flat, self._action_low, self._action_high).astype(np.float32)

    def _observation(self, obs: Any) -> Any:
        extras: dict[str, Any] = {
            PREV_ACTION_KEY: self._prev_action.copy(),
            PREV_REWARD_KEY: np.array([self._prev_reward], dtype=np.float32),
            TRIAL_DONE_KEY: np.array([self._trial_done], dtype=np.float32),
        }
        if self.n_exploit is not None:
            extras[EXPLOIT_KEY] = np.array([float(self._trial >= self.n_explore)], dtype=np.float32)
        if self.flatten:
            inner = np.asarray(spaces.flatten(self.env.observation_space, obs), dtype=np.float32)
            return np.concatenate([inner, *extras.values()])
        if isinstance(self.env.observation_space, spaces.Dict):
            return {**obs, **extras}
        return {OBSERVATION_KEY: obs, **extras}
