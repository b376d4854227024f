"""DQT's agents as Ray actors: ``RayVecEnv``, a drop-in for ``SubprocVecEnv`` on one machine or a cluster.

Each agent is one ``EnvActor``: a Ray actor holding one env (in a one-env ``DummyVecEnv``, which gives
SB3's auto-reset, ``terminal_observation`` and ``TimeLimit.truncated``). ``RayVecEnv`` steps them
in lockstep, so the algorithm, callbacks, LR schedules and reward wrappers see an ordinary VecEnv.
For the asynchronous actor-learner (``sb3_qtransformer.async_dqt``), an actor also keeps a copy of
the policy and plays whole episodes on its own (``run_episode``).

An actor that dies is replaced by a new one (fresh env, next seed); a synchronous step then reports
the lost episode as ended by a time limit, with ``info["agent_restarted"] = True``.
"""

import io
from collections.abc import Callable, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
import ray
from ray.exceptions import RayActorError
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv
from stable_baselines3.common.vec_env.base_vec_env import CloudpickleWrapper, VecEnvIndices, VecEnvStepReturn
from stable_baselines3.common.vec_env.subproc_vec_env import _stack_obs

RESTART_SEED_STRIDE = 100_003  # a restarted actor's env seed: seed + restarts * stride


def init_ray(address: str | None = None, num_cpus: int | None = None) -> None:
    """Start a local Ray (``address=None``) or join a cluster (``"auto"`` or ``"host:port"``), once."""
    if not ray.is_initialized():
        ray.init(address=address, num_cpus=None if address else num_cpus, log_to_driver=False)


@ray.remote
class EnvActor:
    """One agent: an env, and for asynchronous DQT a copy of the policy that plays whole episodes."""

    def __init__(self, env_fn: CloudpickleWrapper, torch_threads: int = 1):
        import torch

        torch.set_num_threads(torch_threads)
        self.venv = DummyVecEnv([env_fn.var])
        self.obs: Any = None
        self.model: Any = None

    def spaces(self) -> tuple[gym.Space, gym.Space]:
        return self.venv.observation_space, self.venv.action_space

    def reset(self, seed: int | None, options: dict[str, Any] | None) -> tuple[Any, dict[str, Any]]:
        if seed is not None:
            self.venv.seed(seed)
        if options:
            self.venv.set_options(options)
        self.obs = self.venv.reset()
        return _unbatch(self.obs), self.venv.reset_infos[0]

    def step(self, action: np.ndarray) -> tuple[Any, float, bool, dict[str, Any], dict[str, Any]]:
        self.obs, rewards, dones, infos = self.venv.step(np.asarray(action)[None])
        return _unbatch(self.obs), float(rewards[0]), bool(dones[0]), infos[0], self.venv.reset_infos[0]

    def call(self, method: str, *args, **kwargs) -> Any:
        """A ``VecEnv`` method of the one-env ``DummyVecEnv`` (``get_attr``, ``env_method``, ...), unbatched."""
        return getattr(self.venv, method)(*args, **kwargs)[0]

    def has_attr(self, attr_name: str) -> bool:
        return self.venv.has_attr(attr_name)

    def render(self) -> Any:
        return self.venv.envs[0].render()

    def set_policy(self, model_bytes: bytes) -> None:
        """Load the learner's model (saved to bytes) as this actor's acting copy."""
        from sb3_qtransformer.qtransformer import QTransformer

        self.model = QTransformer.load(
            io.BytesIO(model_bytes), env=self.venv, device="cpu", custom_objects={"buffer_size": 1}
        )
        self.model.replay_buffer = None

    def run_episode(self, weights: dict[str, Any] | None, exploration_rate: float, random: bool) -> dict[str, Any]:
        """Play one episode with the given Q-network weights: epsilon-greedy, or uniformly random
        (the warm-up before learning starts). Returns its transitions as arrays, as the buffer stores them."""
        model = self.model
        if weights is not None:
            model.q_net.load_state_dict(weights)
        model.exploration_rate = exploration_rate
        model.num_timesteps, model._last_obs = 0, self.obs
        if self.obs is None:
            model._last_obs = self.obs = self.venv.reset()
        columns: dict[str, list] = {
            "obs": [],
            "next_obs": [],
            "actions": [],
            "rewards": [],
            "dones": [],
            "truncated": [],
        }
        info, done = {}, False
        while not done:
            action, buffer_action = model._sample_action(learning_starts=1 if random else 0, n_envs=1)
            new_obs, rewards, dones, infos = self.venv.step(action)
            info, done = infos[0], bool(dones[0])
            next_obs = _batch(info["terminal_observation"]) if done else new_obs
            for name, value in (("obs", self.obs), ("next_obs", next_obs), ("actions", buffer_action)):
                columns[name].append(value)
            columns["rewards"].append(float(rewards[0]))
            columns["dones"].append(done)
            columns["truncated"].append(bool(info.get("TimeLimit.truncated", False)))
            model._last_obs = self.obs = new_obs
        episode = {name: _concat(values) for name, values in columns.items()}
        episode["episode_info"] = info.get("episode")
        episode["is_success"] = info.get("is_success")
        return episode


def _unbatch(obs: Any) -> Any:
    return {key: value[0] for key, value in obs.items()} if isinstance(obs, dict) else obs[0]


def _batch(obs: Any) -> Any:
    return (
        {key: np.asarray(value)[None] for key, value in obs.items()} if isinstance(obs, dict) else np.asarray(obs)[None]
    )


def _concat(values: list) -> Any:
    if values and isinstance(values[0], dict):
        return {key: np.concatenate([v[key] for v in values]) for key in values[0]}
    return np.concatenate(values) if values and np.ndim(values[0]) else np.asarray(values)


class RayVecEnv(VecEnv):
    """A VecEnv whose envs live in Ray actors, one per agent (DQT on a cluster).

    :param env_fns: one function per agent that builds its env (as for ``SubprocVecEnv``)
    :param address: ``None`` starts a local Ray; ``"auto"`` or ``"host:port"`` joins a running cluster
    :param num_cpus: CPUs of a local Ray (default: all)
    :param actor_options: Ray options of each actor, e.g. ``{"num_cpus": 1}`` to spread them over nodes
    """

    def __init__(
        self,
        env_fns: list[Callable[[], gym.Env]],
        address: str | None = None,
        num_cpus: int | None = None,
        actor_options: dict[str, Any] | None = None,
    ):
        init_ray(address, num_cpus)
        self.env_fns = [CloudpickleWrapper(fn) for fn in env_fns]
        self.actor_options = dict(actor_options or {})
        self.restarts = [0] * len(env_fns)
        self.actors = [self._new_actor(i) for i in range(len(env_fns))]
        observation_space, action_space = ray.get(self.actors[0].spaces.remote())
        super().__init__(len(env_fns), observation_space, action_space)
        self.closed = False
        self._last_obs: list[Any] = [None] * self.num_envs
        self._pending: list[Any] = []
        self._first_seeds: list[int | None] = [None] * self.num_envs

    def seed(self, seed: int | None = None):
        super().seed(seed)
        self._first_seeds = list(self._seeds)
        return self._seeds

    def _new_actor(self, index: int):
        return EnvActor.options(**self.actor_options).remote(self.env_fns[index])

    def restart(self, index: int) -> Any:
        """Replace a dead actor by a fresh one (next seed) and reset it; return its first observation."""
        ray.kill(self.actors[index], no_restart=True)
        self.restarts[index] += 1
        self.actors[index] = self._new_actor(index)
        seed = self._first_seeds[index]
        seed = None if seed is None else seed + self.restarts[index] * RESTART_SEED_STRIDE
        obs, reset_info = ray.get(self.actors[index].reset.remote(seed, self._options[index]))
        self.reset_infos[index] = reset_info
        return obs

    def reset(self):
        refs = [actor.reset.remote(self._seeds[i], self._options[i]) for i, actor in enumerate(self.actors)]
        results = ray.get(refs)
        self._last_obs = [obs for obs, _ in results]
        self.reset_infos = [info for _, info in results]
        self._reset_seeds()
        self._reset_options()
        return _stack_obs(self._last_obs, self.observation_space)

    def step_async(self, actions: np.ndarray) -> None:
        self._pending = [actor.step.remote(action) for actor, action in zip(self.actors, actions, strict=True)]

    def step_wait(self) -> VecEnvStepReturn:
        observations, rewards, dones, infos = [], [], [], []
        for index, ref in enumerate(self._pending):
            try:
                obs, reward, done, info, reset_info = ray.get(ref)
                self.reset_infos[index] = reset_info
            except RayActorError:  # the agent died: its episode ends here, a new agent takes over
                obs, reward, done = self.restart(index), 0.0, True
                info = {
                    "TimeLimit.truncated": True,
                    "terminal_observation": self._last_obs[index],
                    "agent_restarted": True,
                }
            self._last_obs[index] = obs
            observations.append(obs)
            rewards.append(reward)
            dones.append(done)
            infos.append(info)
        self._pending = []
        return (
            _stack_obs(observations, self.observation_space),
            np.array(rewards, dtype=np.float32),
            np.array(dones),
            infos,
        )

    def close(self) -> None:
        if self.closed:
            return
        for actor in self.actors:
            ray.kill(actor, no_restart=True)
        self.closed = True

    def get_images(self) -> Sequence[np.ndarray | None]:
        return ray.get([actor.render.remote() for actor in self.actors])

    def _call(self, indices: VecEnvIndices, method: str, *args, **kwargs) -> list[Any]:
        actors = [self.actors[i] for i in self._get_indices(indices)]
        return ray.get([actor.call.remote(method, *args, **kwargs) for actor in actors])

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        return self._call(indices, "get_attr", attr_name)

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        self._call(indices, "set_attr", attr_name, value)

    def env_method(self, method_name: str, *method_args, indices: VecEnvIndices = None, **method_kwargs) -> list[Any]:
        return self._call(indices, "env_method", method_name, *method_args, **method_kwargs)

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None) -> list[bool]:
        return self._call(indices, "env_is_wrapped", wrapper_class)

    def has_attr(self, attr_name: str) -> bool:
        return ray.get(self.actors[0].has_attr.remote(attr_name))
