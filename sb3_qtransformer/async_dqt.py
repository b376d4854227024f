"""Asynchronous DQT (Ape-X style): agents play on their own while the learner trains.

The paper's DQT (and ``QTransformer`` on a VecEnv) runs in synchronous rounds: every agent steps,
then the learner updates, so the learner waits for the slowest agent. ``AsyncQTransformer`` drops
the rounds. Each agent of a ``RayVecEnv`` keeps a copy of the policy and plays whole episodes with
it; the learner owns the replay buffer, adds each episode as it arrives, and takes gradient steps
without waiting for any agent. New weights go to the agents through Ray's object store every
``weights_interval`` updates; each episode records the version it was played with, so the learner
logs its agents' policy lag (in updates).

The update-to-data ratio is ``replay_ratio`` gradient steps per transition received (by default
the synchronous one: ``gradient_steps / (train_freq * n_agents)``). The learner runs ahead on the data
it has; agents get no new episode while the learner owes more than ``max_owed_updates`` updates, so
a slow learner throttles the agents rather than the ratio. Episodes arrive whole, so n-step returns
and episode-end bookkeeping in the (one-column) replay buffer stay within one agent's episode.

An agent whose actor dies is replaced (``RayVecEnv.restart``); the episode it was playing is lost and
counted (``stats["episodes_lost"]``, ``stats["transitions_lost"]``, estimated by the episode length).
"""

import io
import time
from typing import Any

import numpy as np
import ray
from ray.exceptions import RayActorError
from stable_baselines3.common.type_aliases import MaybeCallback

from sb3_qtransformer.qtransformer import QTransformer
from sb3_qtransformer.qtransformer.qtransformer import check_rewards
from sb3_qtransformer.ray_agents import RayVecEnv

ACTOR_EPSILONS = ("learner", "apex")
APEX_EPSILON, APEX_ALPHA = 0.4, 7.0  # Ape-X: epsilon_i = 0.4 ** (1 + 7 i / (n - 1))


def apex_epsilons(n_agents: int) -> list[float]:
    """Ape-X's fixed per-agent exploration rates, from 0.4 down to 0.4 ** 8."""
    if n_agents == 1:
        return [APEX_EPSILON]
    return [APEX_EPSILON ** (1 + APEX_ALPHA * i / (n_agents - 1)) for i in range(n_agents)]


class AsyncQTransformer(QTransformer):
    """QTransformer with asynchronous agents (Ape-X style) on a ``RayVecEnv``.

    :param policy: as for ``QTransformer``
    :param env: the agents, a ``RayVecEnv`` (``make_agents(..., backend="ray")``)
    :param replay_ratio: gradient steps per transition received; ``None``: the synchronous ratio,
        ``gradient_steps / (train_freq * n_agents)``
    :param weights_interval: send new weights to the agents every this many gradient steps (K)
    :param actor_epsilons: ``"learner"``: every agent explores with the learner's epsilon schedule (as
        synchronous DQT); ``"apex"``: agent i keeps ``0.4 ** (1 + 7 i / (n - 1))``
    :param max_owed_updates: agents wait while the learner owes more updates than this; ``None``: one
        round's worth (``replay_ratio * n_agents * episode length``)
    :param kwargs: ``QTransformer`` arguments (``action_repeat`` must stay 1 here: it is the env's job)
    """

    def __init__(
        self,
        policy,
        env: RayVecEnv,
        replay_ratio: float | None = None,
        weights_interval: int = 100,
        actor_epsilons: str = "learner",
        max_owed_updates: int | None = None,
        **kwargs,
    ):
        if kwargs.setdefault("action_repeat", 1) != 1:
            raise ValueError(
                "AsyncQTransformer's agents play whole episodes in Ray actors, one transition per env step: "
                f"action_repeat must be 1, got {kwargs['action_repeat']} (let the env repeat actions instead)"
            )
        if env is not None and not isinstance(env, RayVecEnv):
            raise TypeError(
                "AsyncQTransformer needs its agents in a RayVecEnv (make_agents(..., backend='ray')), "
                f"got {type(env).__name__}"
            )
        if actor_epsilons not in ACTOR_EPSILONS:
            raise ValueError(f"Unknown actor_epsilons {actor_epsilons!r}; choose one of {ACTOR_EPSILONS}")
        if replay_ratio is not None and not replay_ratio > 0:
            raise ValueError(f"replay_ratio must be > 0, got {replay_ratio}")
        if int(weights_interval) != weights_interval or weights_interval < 1:
            raise ValueError(f"weights_interval must be an integer >= 1, got {weights_interval}")
        self.replay_ratio = replay_ratio
        self.weights_interval = int(weights_interval)
        self.actor_epsilons = actor_epsilons
        self.max_owed_updates = max_owed_updates
        self.stats = {
            "episodes": 0,
            "transitions": 0,
            "episodes_lost": 0,
            "transitions_lost": 0,
            "restarts": 0,
            "policy_lag_sum": 0,
            "idle_s": 0.0,
            "learn_s": 0.0,
        }
        self._requests: dict[Any, int] = {}
        super().__init__(policy, env, **kwargs)

    def _setup_model(self) -> None:
        n_envs, self.n_envs = self.n_envs, 1  # one buffer column: episodes arrive whole, one at a time
        try:
            super()._setup_model()
        finally:
            self.n_envs = n_envs
        if self.replay_ratio is None:
            self.replay_ratio = max(self.gradient_steps, 1) / (self.train_freq.frequency * self.n_envs)

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "_requests", "_weights", "_versions", "_policy"]

    # --- the agents' side ------------------------------------------------------------------------
    def _publish_weights(self) -> None:
        """Put the current Q-network weights in the object store, versioned by the update count."""
        weights = {name: tensor.detach().cpu() for name, tensor in self.q_net.state_dict().items()}
        self._weights, self._weights_version = ray.put(weights), self._n_updates

    def _send_policy(self, index: int) -> None:
        """Give agent ``index`` its acting copy of the model (the weights follow with its next request)."""
        ray.get(self.env.actors[index].set_policy.remote(self._policy))
        self._versions[index] = -1

    def _request(self, index: int) -> None:
        """Ask agent ``index`` for one episode, with new weights if it has older ones (``_versions[index]``:
        the version of the weights the agent acts with, -1 for none)."""
        weights = self._weights if self._versions[index] != self._weights_version else None
        self._versions[index] = self._weights_version
        if self.actor_epsilons == "apex":
            epsilon = apex_epsilons(self.n_envs)[index]
        else:
            epsilon = self.exploration_rate
        random = self.num_timesteps + self._in_flight_steps() < self.learning_starts
        ref = self.env.actors[index].run_episode.remote(weights, epsilon, random)
        self._requests[ref] = index

    def _in_flight_steps(self) -> int:
        return len(self._requests) * (self._episode_steps or 0)

    def _start_agents(self) -> None:
        self._requests, self._versions = {}, [-1] * self.n_envs
        self._episode_steps = getattr(self, "_episode_steps", None)
        saved = io.BytesIO()
        self.save(saved)
        self._policy = ray.put(saved.getvalue())
        self._publish_weights()
        for index in range(self.n_envs):
            self._send_policy(index)

    def _stop_agents(self) -> None:
        self._requests = {}  # episodes still being played are not received (the agents finish them)

    # --- the learner's side ----------------------------------------------------------------------
    def owed_updates(self) -> int:
        """Gradient steps the ratio allows for the transitions received so far, minus those taken."""
        return int(self.replay_ratio * max(self.num_timesteps - self.learning_starts, 0)) - self._n_updates

    def _owed_limit(self) -> float:
        if self.max_owed_updates is not None:
            return self.max_owed_updates
        return max(self.replay_ratio * self.n_envs * (self._episode_steps or 1), 1)

    def _request_idle(self) -> None:
        """Ask every agent without an episode in progress for one, unless the learner owes too many updates."""
        for index in sorted(set(range(self.n_envs)) - set(self._requests.values())):
            if self.owed_updates() <= self._owed_limit():
                self._request(index)

    def _receive(self, callback, block: bool) -> bool:
        """Add every finished episode to the buffer (waiting for one if ``block``); False stops training."""
        self._request_idle()
        if not self._requests:
            return True
        start = time.perf_counter()
        ready, _ = ray.wait(list(self._requests), num_returns=1, timeout=None if block else 0)
        if ready:
            ready, _ = ray.wait(list(self._requests), num_returns=len(self._requests), timeout=0)
        if block:
            self.stats["idle_s"] += time.perf_counter() - start
        for ref in ready:
            index = self._requests.pop(ref)
            try:
                episode = ray.get(ref)
            except RayActorError:  # the agent died mid-episode: replace it, count what was lost
                self.stats["episodes_lost"] += 1
                self.stats["transitions_lost"] += self._episode_steps or 0
                self.stats["restarts"] += 1
                self.env.restart(index)
                self._send_policy(index)
                continue
            if not self._add_episode(episode, index, callback):
                return False
        self._request_idle()
        return True

    def _add_episode(self, episode: dict[str, Any], index: int, callback) -> bool:
        steps = len(episode["rewards"])
        self._episode_steps = steps
        lag = self._n_updates - self._versions[index]
        self.stats["policy_lag_sum"] += lag
        self.logger.record("async/policy_lag", lag)
        check_rewards(episode["rewards"])
        obs, next_obs = episode["obs"], episode["next_obs"]
        for t in range(steps):
            self.replay_buffer.add(
                _row(obs, t),
                _row(next_obs, t),
                episode["actions"][t : t + 1],
                episode["rewards"][t : t + 1],
                episode["dones"][t : t + 1],
                [{"TimeLimit.truncated": bool(episode["truncated"][t])}],
            )
            self.num_timesteps += 1
            self.stats["transitions"] += 1
            self._update_current_progress_remaining(self.num_timesteps, self._total_timesteps)
            self._on_step()
            if self.num_timesteps % self.n_envs == 0:  # callbacks count vectorized steps, as in a synchronous run
                callback.update_locals(locals())
                if not callback.on_step():
                    return False
        self.stats["episodes"] += 1
        self.stats.setdefault("agent_episodes", [0] * self.n_envs)[index] += 1
        self._episode_num += 1
        info = {"is_success": episode["is_success"]} if episode["is_success"] is not None else {}
        if episode["episode_info"] is not None:
            info["episode"] = episode["episode_info"]
        self._update_info_buffer([info], np.array([True]))
        return True

    def policy_lag(self) -> float:
        """Mean number of updates between the weights an episode was played with and its arrival."""
        return self.stats["policy_lag_sum"] / max(self.stats["episodes"], 1)

    def idle_fraction(self) -> float:
        """Fraction of ``learn()`` time the learner spent waiting for episodes."""
        return self.stats["idle_s"] / max(self.stats["learn_s"], 1e-9)

    def learn(
        self,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 4,
        tb_log_name: str = "QTransformer",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> "AsyncQTransformer":
        total_timesteps, callback = self._setup_learn(
            total_timesteps, callback, reset_num_timesteps, tb_log_name, progress_bar
        )
        callback.on_training_start(locals(), globals())
        start, logged_episodes = time.perf_counter(), self._episode_num
        self._start_agents()
        try:
            while self.num_timesteps < total_timesteps:
                if not self._receive(callback, block=self.owed_updates() <= 0):
                    break
                updates = min(self.owed_updates(), self.weights_interval)
                if updates > 0 and self.replay_buffer.size() >= self.batch_size:
                    self.train(gradient_steps=updates, batch_size=self.batch_size)
                    if self._n_updates - self._weights_version >= self.weights_interval:
                        self._publish_weights()
                if log_interval and self._episode_num - logged_episodes >= log_interval:
                    logged_episodes = self._episode_num
                    elapsed = self.stats["learn_s"] + time.perf_counter() - start
                    self.logger.record("async/idle_fraction", self.stats["idle_s"] / elapsed)
                    self.dump_logs()
            if self.owed_updates() > 0 and self.replay_buffer.size() >= self.batch_size:
                self.train(gradient_steps=self.owed_updates(), batch_size=self.batch_size)  # the ratio, to the end
        finally:
            self._stop_agents()
            self.stats["learn_s"] += time.perf_counter() - start
        callback.on_training_end()
        return self


def _row(obs: Any, t: int) -> Any:
    if isinstance(obs, dict):
        return {key: value[t : t + 1] for key, value in obs.items()}
    return obs[t : t + 1]
