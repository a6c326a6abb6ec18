"""CEMRL: Concurrent Episodic Meta-RL (thesis ch. 5, Algorithm 1), trained by A2C.

Why A2C: it is the thesis's trainer for every row of Tables 5.1-5.2, and CEMRL's batches are whole
meta-episodes whose explore rollouts share one return (the reward-sharing schemes), a target that
one on-policy gradient step per batch takes as it is. Each update plays ``n_envs`` concurrent
meta-episodes (:class:`~sb3_memory.cemrl.runner.ConcurrentMetaEpisodes`) and takes one gradient
step on

* the explore policy gradient: every acting step of rollout ``k`` has advantage ``R - V^(k)``, with
  ``R`` the shared return of its meta-episode (:func:`~sb3_memory.cemrl.reward_sharing.shared_return`,
  undiscounted as in §5.2.2);
* the exploit policy gradient: Monte-Carlo returns of the exploit sub-episode, discounted by
  ``gamma``, minus its value;
* value losses (``vf_coef``), entropy bonuses (``ent_coef``; the exploit's own ``exploit_ent_coef``
  where given, a number or a schedule such as :class:`GeometricSchedule`), and the divergence loss
  (``divergence_coef``, §5.2.3) between rollout policies on a derangement of the trajectories.

Each term is a mean over its phase's acting steps (explore and exploit weigh alike whatever ``K``).
The optimiser is Adam, as is MemoryPPO's; the RL²/ERL² baselines of the benchmark run MemoryPPO in
its A2C setting (one epoch, one minibatch of the whole rollout, no advantage normalisation: the
clipped loss's gradient at ratio 1 is the policy gradient), so both sides take one Adam step of the
plain actor-critic gradient per batch of meta-episodes.
"""

from __future__ import annotations

import sys
import time
from collections import deque
from typing import Any, ClassVar, TypeVar

import numpy as np
import torch as th
from stable_baselines3.common import utils
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, ConvertCallback, ProgressBarCallback
from stable_baselines3.common.type_aliases import MaybeCallback, Schedule

from sb3_memory.cemrl.divergence import check_divergence, derangement
from sb3_memory.cemrl.policy import COMMUNICATION_MEMORIES, CEMRLPolicy
from sb3_memory.cemrl.reward_sharing import check_reward_scheme, shared_return
from sb3_memory.cemrl.runner import ConcurrentMetaEpisodes, Rollout, as_task_distribution
from sb3_memory.memory.base import State, detach_state, state_to_numpy, state_to_tensor

SelfCEMRL = TypeVar("SelfCEMRL", bound="CEMRL")


class _RolloutProgressBar(ProgressBarCallback):
    """SB3's progress bar, advanced by the env steps of each batch of meta-episodes (there is no VecEnv)."""

    def _on_step(self) -> bool:
        self.pbar.update(self.locals["rollout"].env_steps)
        return True


class CEMRL(BaseAlgorithm):
    """Concurrent Episodic Meta-RL with a communication memory, reward sharing and divergence losses.

    :param policy: ``"MetaLSTM"`` or ``"CentralLSTM"`` (the communication memory, §5.2.1), or a
        :class:`~sb3_memory.cemrl.policy.CEMRLPolicy` subclass.
    :param env: the task family: a :class:`~sb3_memory.tasks.TaskDistribution`, or a TaskEnv class
        or registered id (its own family); ``K`` copies of each env are built by its ``make_env``.
    :param n_explore: concurrent explore rollouts ``K`` (the thesis uses N - 1 for N goals).
    :param n_envs: concurrent meta-episodes per update ``B``.
    :param learning_rate: Adam's learning rate (or schedule).
    :param gamma: discount of the exploit sub-episode's returns.
    :param ent_coef: entropy bonus coefficient (of the explore policies; of the exploit policy too
        unless ``exploit_ent_coef`` is given).
    :param exploit_ent_coef: entropy bonus coefficient of the exploit policy, a number or a schedule
        of the progress remaining (e.g. :class:`GeometricSchedule`); None: ``ent_coef``. The exploit
        needs its own: see :class:`GeometricSchedule`.
    :param vf_coef: value loss coefficient.
    :param max_grad_norm: gradient clipping norm.
    :param reward_scheme: ``"max"``, ``"stdev"``, ``"max+stdev"`` or ``"zero"`` (§5.2.2).
    :param divergence: ``"js"`` (Jensen-Shannon) or ``"kl"`` (symmetric KL).
    :param divergence_coef: weight of the divergence loss (0 disables it).
    :param max_steps: cap on the steps of one sub-episode.
    :param policy_kwargs: for the policy (``hidden_size``, ``meta_hidden_size``, ``exploit_hidden_size``,
        ``exploit_pi_gain``).
    :param env_kwargs: for ``env.make_env`` (``n_doors=10``, ...).
    :param stats_window_size: meta-episodes in the logged running means.
    :param tensorboard_log: tensorboard folder, or None.
    :param verbose: 0 or 1 (log to stdout).
    :param seed: seeds torch, the task draws and the resets.
    :param device: ``"auto"``, ``"cpu"`` or ``"cuda"``.

    >>> from sb3_memory.envs import MontyHall
    >>> from sb3_memory.tasks import TaskEnvTasks
    >>> model = CEMRL("MetaLSTM", TaskEnvTasks.from_class(MontyHall, n_doors=3), n_explore=2, n_envs=4, seed=0)
    >>> _ = model.learn(60)
    >>> model.num_timesteps
    60
    """

    policy_aliases: ClassVar[dict[str, type[CEMRLPolicy]]] = dict.fromkeys(COMMUNICATION_MEMORIES, CEMRLPolicy)  # type: ignore[assignment]
    policy: CEMRLPolicy

    def __init__(
        self,
        policy: str | type[CEMRLPolicy],
        env: Any,
        n_explore: int = 2,
        n_envs: int = 16,
        learning_rate: float | Schedule = 1e-3,
        gamma: float = 0.99,
        ent_coef: float = 0.01,
        exploit_ent_coef: float | Schedule | None = None,
        vf_coef: float = 0.5,
        max_grad_norm: float = 0.5,
        reward_scheme: str = "max",
        divergence: str = "js",
        divergence_coef: float = 0.1,
        max_steps: int = 1000,
        policy_kwargs: dict[str, Any] | None = None,
        env_kwargs: dict[str, Any] | None = None,
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: th.device | str = "auto",
        _init_setup_model: bool = True,
    ) -> None:
        if isinstance(policy, str) and policy not in COMMUNICATION_MEMORIES:
            raise ValueError(f"policy must be one of {sorted(COMMUNICATION_MEMORIES)} (the communication memory), got {policy!r}")
        self.memory_name = policy if isinstance(policy, str) else (policy_kwargs or {}).get("memory", "MetaLSTM")
        super().__init__(
            policy,  # type: ignore[arg-type]
            None,
            learning_rate,
            policy_kwargs=policy_kwargs,
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            verbose=verbose,
            device=device,
            seed=seed,
        )
        for name, value in (("n_explore", n_explore), ("n_envs", n_envs), ("max_steps", max_steps)):
            if isinstance(value, bool) or int(value) != value or value < 1:
                raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
        for name, value in (("ent_coef", ent_coef), ("vf_coef", vf_coef), ("divergence_coef", divergence_coef)):
            if not np.isfinite(value) or value < 0:
                raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
        if not 0 <= gamma <= 1:
            raise ValueError(f"gamma must be in [0, 1], got {gamma!r}")
        if divergence_coef > 0 and n_explore < 2:
            raise ValueError("the divergence loss compares rollouts: use n_explore >= 2, or divergence_coef=0")
        self.n_explore, self.n_envs, self.max_steps = int(n_explore), int(n_envs), int(max_steps)
        self.gamma, self.ent_coef, self.vf_coef, self.max_grad_norm = gamma, ent_coef, vf_coef, max_grad_norm
        if (
            exploit_ent_coef is not None
            and not callable(exploit_ent_coef)
            and not (np.isfinite(exploit_ent_coef) and exploit_ent_coef >= 0)
        ):
            raise ValueError(f"exploit_ent_coef must be a finite number >= 0 or a schedule, got {exploit_ent_coef!r}")
        self.exploit_ent_coef = exploit_ent_coef
        self.reward_scheme = check_reward_scheme(reward_scheme)
        self.divergence = check_divergence(divergence)
        self.divergence_coef = float(divergence_coef)
        self.env_kwargs = dict(env_kwargs or {})
        self.tasks: Any = None
        self.runner: ConcurrentMetaEpisodes | None = None
        if env is not None:
            self.set_tasks(env)
        if _init_setup_model:
            self._setup_model()

    # --- setup, env ---------------------------------------------------------------------------

    def set_tasks(self, env: Any) -> None:
        """Play the task family ``env`` from now on (what ``env`` is for SB3's ``set_env``)."""
        self.tasks = as_task_distribution(env)
        self.runner = ConcurrentMetaEpisodes(
            self.tasks, self.n_explore, self.n_envs, max_steps=self.max_steps, seed=self.seed, env_kwargs=self.env_kwargs
        )
        if getattr(self, "observation_space", None) is not None and (
            self.runner.observation_space != self.observation_space or self.runner.action_space != self.action_space
        ):
            raise ValueError(
                f"the task family's spaces {self.runner.observation_space}, {self.runner.action_space} differ from the "
                f"model's {self.observation_space}, {self.action_space}"
            )
        self.observation_space, self.action_space = self.runner.observation_space, self.runner.action_space

    def _setup_model(self) -> None:
        if self.observation_space is None:
            raise ValueError("CEMRL needs a task family (env=...) to build its policy")
        self._setup_lr_schedule()
        self.set_random_seed(self.seed)
        if self.runner is not None:
            self.runner.seed(self.seed)
        kwargs = {"memory": self.memory_name, **self.policy_kwargs}
        self.policy = self.policy_class(self.observation_space, self.action_space, self.n_explore, **kwargs)  # type: ignore[assignment]
        self.policy = self.policy.to(self.device)
        self.policy.optimizer = th.optim.Adam(self.policy.parameters(), lr=self.lr_schedule(1.0))  # type: ignore[assignment]
        self._derangement_rng = np.random.default_rng(self.seed)

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "tasks", "runner", "_derangement_rng"]

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        return ["policy", "policy.optimizer"], []

    @classmethod
    def load(  # type: ignore[override]
        cls: type[SelfCEMRL],
        path: Any,
        env: Any = None,
        device: th.device | str = "auto",
        custom_objects: dict[str, Any] | None = None,
        **kwargs: Any,
    ) -> SelfCEMRL:
        """Load a saved model; ``env`` (a task family, as in the constructor) is needed to train on, not to predict."""
        model = super().load(path, env=None, device=device, custom_objects=custom_objects, **kwargs)
        model.tasks, model.runner = None, None
        model._derangement_rng = np.random.default_rng(model.seed)
        if env is not None:
            model.set_tasks(env)
        return model

    def _init_callback(self, callback: MaybeCallback, progress_bar: bool = False) -> BaseCallback:
        if isinstance(callback, list):
            callback = CallbackList(callback)
        if not isinstance(callback, BaseCallback):
            callback = ConvertCallback(callback)
        if progress_bar:
            callback = CallbackList([callback, _RolloutProgressBar()])
        callback.init_callback(self)
        return callback

    # --- training -----------------------------------------------------------------------------

    def losses(self, rollout: Rollout, rho: np.ndarray | None = None) -> dict[str, th.Tensor]:
        """The A2C loss terms of one batch (recomputed through the memories with gradients).

        :param rollout: from :meth:`ConcurrentMetaEpisodes.collect`.
        :param rho: the derangement of the divergence loss (default: a fresh one).
        :return: ``loss`` and its terms, and ``explore_log_prob`` / ``exploit_log_prob`` of the actions taken.
        """
        policy, coder, device = self.policy, self.policy.actions, self.device
        r = {name: value.to(device) if isinstance(value, th.Tensor) else value for name, value in vars(rollout).items()}
        steps, batch = r["explore_features"].shape[:2]
        starts = th.zeros(steps, batch, device=device)
        starts[0] = 1.0
        initial = policy.explore_initial_state(batch, device)
        logp, values, explore_state = policy.explore_forward(r["explore_features"], initial, starts)
        valid = r["explore_valid"].float()
        n_valid = valid.sum().clamp_min(1.0)
        action_logp = coder.log_prob(logp, r["explore_actions"])
        exploit_return = (r["exploit_rewards"] * r["exploit_valid"]).sum(0)
        target = shared_return(r["explore_returns"], exploit_return, self.reward_scheme)[None, :, None].expand_as(values)
        advantage = (target - values).detach()
        explore_pg = -(advantage * action_logp * valid).sum() / n_valid
        explore_vf = (((target - values) ** 2) * valid).sum() / n_valid
        explore_entropy = (coder.entropy(logp) * valid).sum() / n_valid

        x_start = policy.exploit_initial_state(explore_state)
        x_steps = r["exploit_features"].shape[0]
        x_logp, x_values, _ = policy.exploit_forward(r["exploit_features"], x_start, th.zeros(x_steps, batch, device=device))
        x_valid = r["exploit_valid"].float()
        x_n = x_valid.sum().clamp_min(1.0)
        x_action_logp = coder.log_prob(x_logp, r["exploit_actions"])
        x_returns = discounted_returns(r["exploit_rewards"] * x_valid, self.gamma)
        exploit_pg = -((x_returns - x_values).detach() * x_action_logp * x_valid).sum() / x_n
        exploit_vf = (((x_returns - x_values) ** 2) * x_valid).sum() / x_n
        exploit_entropy = (coder.entropy(x_logp) * x_valid).sum() / x_n

        div = th.zeros((), device=device)
        if self.divergence_coef > 0:
            rho = derangement(self.n_explore, self._derangement_rng) if rho is None else np.asarray(rho)
            if (rho == np.arange(self.n_explore)).any() or sorted(rho.tolist()) != list(range(self.n_explore)):
                raise ValueError(f"rho must be a derangement of range({self.n_explore}), got {rho.tolist()}")
            div = self.divergence_term(r["explore_features"], r["explore_log_probs"], r["explore_valid"], rho)
        loss = (
            explore_pg
            + exploit_pg
            + self.vf_coef * (explore_vf + exploit_vf)
            - self.ent_coef * explore_entropy
            - self.current_exploit_ent_coef() * exploit_entropy
            - self.divergence_coef * div
        )
        return {
            "loss": loss,
            "explore_policy_loss": explore_pg,
            "exploit_policy_loss": exploit_pg,
            "value_loss": explore_vf + exploit_vf,
            "entropy": explore_entropy + exploit_entropy,
            "explore_entropy": explore_entropy,
            "exploit_entropy": exploit_entropy,
            "divergence": div,
            "explore_log_prob": action_logp,
            "exploit_log_prob": x_action_logp,
        }

    def current_exploit_ent_coef(self) -> float:
        """The exploit entropy coefficient now (``ent_coef`` unless set; a schedule is read at the progress left)."""
        if self.exploit_ent_coef is None:
            return self.ent_coef
        if callable(self.exploit_ent_coef):
            return float(self.exploit_ent_coef(self._current_progress_remaining))
        return float(self.exploit_ent_coef)

    def divergence_term(self, features: th.Tensor, cached_log_probs: th.Tensor, valid: th.Tensor, rho: np.ndarray) -> th.Tensor:
        """Mean over acting steps of ``D(pi^(i)(. | trajectory rho(i)), cached pi^(rho(i))(. | trajectory rho(i)))``.

        Slot ``i`` of the memory is fed trajectory ``rho(i)`` (so the channel sees every trajectory
        once, as in §5.2.3); the cached distributions carry no gradient.

        :param features: ``[T, B, K, d]``; :param cached_log_probs: ``[T, B, K, A]``; :param valid: ``[T, B, K]``.
        """
        index = th.as_tensor(rho, dtype=th.long, device=features.device)
        steps, batch = features.shape[:2]
        starts = th.zeros(steps, batch, device=features.device)
        starts[0] = 1.0
        permuted = features.index_select(2, index)
        initial = self.policy.explore_initial_state(batch, features.device)
        logp, _, _ = self.policy.explore_forward(permuted, initial, starts)
        mask = valid.index_select(2, index).float()
        d = self.policy.actions.divergence(logp, cached_log_probs.index_select(2, index).detach(), self.divergence)
        return (d * mask).sum() / mask.sum().clamp_min(1.0)

    def train(self, rollout: Rollout) -> dict[str, float]:
        """One A2C step on a batch of meta-episodes."""
        self.policy.set_training_mode(True)
        self._update_learning_rate(self.policy.optimizer)
        terms = self.losses(rollout)
        self.policy.optimizer.zero_grad()
        terms["loss"].backward()
        th.nn.utils.clip_grad_norm_(self.policy.parameters(), self.max_grad_norm)
        self.policy.optimizer.step()
        self._n_updates += 1
        return {name: float(value.detach()) for name, value in terms.items() if value.dim() == 0}

    def _setup_learn(  # type: ignore[override]
        self, total_timesteps: int, callback: MaybeCallback, reset_num_timesteps: bool, tb_log_name: str, progress_bar: bool
    ) -> tuple[int, BaseCallback]:
        # Our own: SB3's resets a VecEnv, and a concurrent meta-episode has none to reset.
        if self.runner is None:
            raise ValueError("this model has no task family to train on: CEMRL.load(path, env=tasks) or model.set_tasks(tasks)")
        self.start_time = time.time_ns()
        if self.ep_info_buffer is None or reset_num_timesteps:
            self.ep_info_buffer = deque(maxlen=self._stats_window_size)
            self.ep_success_buffer = deque(maxlen=self._stats_window_size)
        if reset_num_timesteps:
            self.num_timesteps, self._episode_num = 0, 0
        else:
            total_timesteps += self.num_timesteps
        self._total_timesteps = total_timesteps
        self._num_timesteps_at_start = self.num_timesteps
        if not self._custom_logger:
            self._logger = utils.configure_logger(self.verbose, self.tensorboard_log, tb_log_name, reset_num_timesteps)
        return total_timesteps, self._init_callback(callback, progress_bar)

    def learn(  # type: ignore[override]
        self: SelfCEMRL,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 10,
        tb_log_name: str = "CEMRL",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfCEMRL:
        """Train until ``total_timesteps`` env steps (explore and exploit) are played.

        The callback's ``on_step`` runs once per batch of meta-episodes (``locals()["rollout"]`` is
        the batch); returning False stops training.
        """
        total_timesteps, callback = self._setup_learn(total_timesteps, callback, reset_num_timesteps, tb_log_name, progress_bar)
        callback.on_training_start(locals(), globals())
        assert self.runner is not None
        iteration = 0
        while self.num_timesteps < total_timesteps:
            callback.on_rollout_start()
            self.policy.set_training_mode(False)
            rollout = self.runner.collect(self.policy)
            self.num_timesteps += rollout.env_steps
            self._episode_num += self.n_envs
            self._record_episodes(rollout)
            callback.update_locals(locals())
            if not callback.on_step():
                break
            callback.on_rollout_end()
            self._update_current_progress_remaining(self.num_timesteps, total_timesteps)
            terms = self.train(rollout)
            iteration += 1
            for name, value in terms.items():
                self.logger.record(f"train/{name}", value)
            if log_interval is not None and iteration % log_interval == 0:
                self._dump_logs(iteration)
        callback.on_training_end()
        return self

    def _record_episodes(self, rollout: Rollout) -> None:
        exploit_return = rollout.exploit_return.numpy()
        for b in range(self.n_envs):
            self.ep_info_buffer.extend(
                [
                    {
                        "r": float(exploit_return[b]),
                        "l": rollout.env_steps / self.n_envs,  # type: ignore[union-attr]
                        "explore_r": float(rollout.explore_returns[b].sum()),
                        "goals": float(rollout.unique_goals[b]),
                    }
                ]
            )
            if not np.isnan(rollout.exploit_success[b]):
                self.ep_success_buffer.append(bool(rollout.exploit_success[b]))  # type: ignore[union-attr]

    def _dump_logs(self, iteration: int) -> None:
        elapsed = max((time.time_ns() - self.start_time) / 1e9, sys.float_info.epsilon)
        fps = int((self.num_timesteps - self._num_timesteps_at_start) / elapsed)
        self.logger.record("time/iterations", iteration, exclude="tensorboard")
        if self.ep_info_buffer:
            self.logger.record("rollout/exploit_return_mean", float(np.mean([e["r"] for e in self.ep_info_buffer])))
            self.logger.record("rollout/explore_return_mean", float(np.mean([e["explore_r"] for e in self.ep_info_buffer])))
            self.logger.record("rollout/unique_goals_mean", float(np.mean([e["goals"] for e in self.ep_info_buffer])))
        if self.ep_success_buffer:
            self.logger.record("rollout/success_rate", float(np.mean(self.ep_success_buffer)))
        self.logger.record("time/fps", fps)
        self.logger.record("time/total_timesteps", self.num_timesteps, exclude="tensorboard")
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.dump(step=self.num_timesteps)

    # --- acting -------------------------------------------------------------------------------

    def predict(  # type: ignore[override]
        self,
        observation: dict[str, np.ndarray],
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, Any]:
        """One step of ``B`` concurrent meta-episodes.

        :param observation: ``{"features": [B, K, d], "exploit": [B]}``: the explore rollouts' step
            features (as :class:`~sb3_memory.cemrl.runner.ConcurrentMetaEpisodes` builds them:
            observation, previous action one-hots, previous reward, alive) during the explore phase;
            in the exploit phase ``features[:, 0]`` holds the exploit step's features. At the first
            exploit step the state switches to ``r(h^m_T)`` (after the explore memory read the
            final explore features, which the caller passes once more as ``"final_features"``).
        :param state: None at the start, then what the last call returned.
        :param episode_start: ``[B]``, 1 at the first step of a meta-episode.
        :return: actions ``[B, K, n_dims]`` (the exploit action in slot 0) and the new state.
        """
        features = th.as_tensor(np.asarray(observation["features"]), dtype=th.float32, device=self.device)
        exploit = np.asarray(observation.get("exploit", np.zeros(features.shape[0])), dtype=bool)
        if features.dim() != 3 or features.shape[1:] != (self.n_explore, self.policy.feature_dim):
            raise ValueError(
                f"observation['features'] must have shape [B, {self.n_explore}, {self.policy.feature_dim}], "
                f"got {tuple(features.shape)}"
            )
        batch = features.shape[0]
        starts = th.as_tensor(np.ones(batch) if episode_start is None else np.asarray(episode_start), dtype=th.float32)
        with th.no_grad():
            if state is None:
                explore: State = self.policy.explore_initial_state(batch, self.device)
                exploit_state: State = self.policy.exploit_initial_state(explore)
                started = np.zeros(batch, dtype=bool)
            else:
                explore = state_to_tensor(state["explore"], self.device)
                exploit_state = state_to_tensor(state["exploit"], self.device)
                started = np.asarray(state["exploit_started"], dtype=bool)
            started = started & ~starts.numpy().astype(bool)
            logp, _, new_explore = self.policy.explore_forward(features[None], explore, starts[None].to(self.device))
            actions = self.policy.actions.sample(logp[0], deterministic)
            switching = exploit & ~started
            if switching.any():
                final = th.as_tensor(np.asarray(observation["final_features"]), dtype=th.float32, device=self.device)
                _, _, final_explore = self.policy.explore_forward(final[None], explore, th.zeros(1, batch, device=self.device))
                fresh = self.policy.exploit_initial_state(final_explore)
                mask = th.as_tensor(switching, device=self.device)
                exploit_state = type(fresh)(
                    *(th.where(mask[:, None, None], f, e) for f, e in zip(fresh, exploit_state, strict=True))
                )
                new_explore = detach_state(final_explore)
            if exploit.any():
                x_logp, _, new_exploit = self.policy.exploit_forward(
                    features[None, :, 0], exploit_state, th.zeros(1, batch, device=self.device)
                )
                x_actions = self.policy.actions.sample(x_logp[0], deterministic)
                mask = th.as_tensor(exploit, device=self.device)
                actions[:, 0] = th.where(mask[:, None], x_actions, actions[:, 0])
                exploit_state = type(new_exploit)(
                    *(th.where(mask[:, None, None], n, e) for n, e in zip(new_exploit, exploit_state, strict=True))
                )
        new_state = {
            "explore": state_to_numpy(new_explore),
            "exploit": state_to_numpy(exploit_state),
            "exploit_started": exploit | started,
        }
        return actions.cpu().numpy(), new_state


class GeometricSchedule:
    """``end * (start / end) ** progress_remaining``: from ``start`` at the first update to ``end`` at the last, log-linearly.

    For ``exploit_ent_coef``. On Monty-Hall the exploit's good door is worth +0.1 against -1 for a
    bad one, so an entropy bonus that keeps it trying doors (about 1, where the door probabilities
    stay near those of the NOOP) is one that caps its sampled success (about 20% at coefficient 1,
    73% at 0.1, 96% at 0.03, 99% at 0.02, for an exploit that knows the door); a fixed coefficient
    either collapses to the NOOP before the exploit has learned to read the channel (0.05, 0.3) or
    caps the success. A geometric decay from about 1 to about 0.01 over the run does both in turn.

    :param start: the coefficient at the start (progress remaining 1), > 0.
    :param end: the coefficient at the end (progress remaining 0), > 0.

    >>> schedule = GeometricSchedule(1.0, 0.01)
    >>> [round(schedule(p), 3) for p in (1.0, 0.5, 0.0)]
    [1.0, 0.1, 0.01]
    """

    def __init__(self, start: float, end: float) -> None:
        for name, value in (("start", start), ("end", end)):
            if not np.isfinite(value) or value <= 0:
                raise ValueError(f"GeometricSchedule's {name} must be a finite number > 0, got {value!r}")
        self.start, self.end = float(start), float(end)

    def __call__(self, progress_remaining: float) -> float:
        return self.end * (self.start / self.end) ** float(progress_remaining)

    def __repr__(self) -> str:
        return f"GeometricSchedule({self.start}, {self.end})"


def discounted_returns(rewards: th.Tensor, gamma: float) -> th.Tensor:
    """``G_t = r_t + gamma * G_{t+1}`` over the time axis of ``[T, B]`` (rewards after the end must be zero)."""
    returns = th.zeros_like(rewards)
    running = th.zeros_like(rewards[0])
    for t in range(rewards.shape[0] - 1, -1, -1):
        running = rewards[t] + gamma * running
        returns[t] = running
    return returns
