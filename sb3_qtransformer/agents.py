"""The agents of DQT: ``make_agents`` builds n MetaWorld envs, with their reward side, as one VecEnv (local processes,
or Ray actors), all acting with the learner's newest weights."""

from typing import Any

import gymnasium as gym
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecEnv

from sb3_qtransformer import envs
from sb3_qtransformer.debias import CenteredReward
from sb3_qtransformer.envs import env_id
from sb3_qtransformer.wrappers import NoisyReward

BACKENDS = ("subproc", "ray")


def wrap_rewards(env: gym.Env, noise: dict[str, Any] | None = None, debias: bool = False) -> gym.Env:
    """The reward side of one agent: ``NoisyReward(**noise)`` (plain or median), then ``CenteredReward``."""
    if noise is not None:
        env = NoisyReward(env, **noise)
    if debias:
        env = CenteredReward(env)
    return env


def make_agents(
    task: str,
    n_agents: int = 1,
    seed: int | None = 0,
    noise_mean: float = 0.0,
    noise_std: float = 0.0,
    robust: bool = False,
    n_samples: int = 100,
    debias: bool = False,
    vec_env_cls: type[VecEnv] | None = None,
    env_kwargs: dict[str, Any] | None = None,
    backend: str = "subproc",
    ray_address: str | None = None,
) -> VecEnv:
    """``n_agents`` MetaWorld envs as one VecEnv: the agents of DQT, acting with the learner's weights.

    Agent i is seeded with ``seed + i`` (its resets, its action space and MetaWorld's task set). Noise is
    added when ``noise_std > 0`` or ``noise_mean != 0``; ``robust=True`` replaces a single noisy reading
    by the median of ``n_samples`` (eq. 14-15).

    :param task: MetaWorld task name (``door-unlock-v3``) or id (``MetaWorld/door-unlock-v3``)
    :param n_agents: number of parallel agents
    :param seed: base seed
    :param noise_mean: mean of the reward noise (mu)
    :param noise_std: standard deviation of the reward noise (sigma)
    :param robust: use the median robust reward
    :param n_samples: noisy readings for the robust reward
    :param debias: subtract the running average reward (``CenteredReward``), after the noise
    :param vec_env_cls: VecEnv class; default ``SubprocVecEnv`` for more than one agent
    :param env_kwargs: further MetaWorld options
    :param backend: ``"subproc"``: agents in local processes (one process for a single agent);
        ``"ray"``: agents in Ray actors (``RayVecEnv``), on this machine or a cluster
    :param ray_address: with ``backend="ray"``: ``None`` starts a local Ray, ``"auto"`` or ``"host:port"``
        joins a running cluster
    """
    if int(n_agents) != n_agents or n_agents < 1:
        raise ValueError(f"n_agents must be an integer >= 1, got {n_agents}")
    check_backend(backend)
    vec_env_kwargs = None
    if backend == "ray":
        from sb3_qtransformer.ray_agents import RayVecEnv  # Ray is an extra: imported only when asked for

        vec_env_cls, vec_env_kwargs = RayVecEnv, {"address": ray_address}
    gym_id = env_id(task)
    noise = None
    if noise_std > 0 or noise_mean != 0 or robust:
        noise = {"mean": noise_mean, "std": noise_std, "n_samples": n_samples if robust else 1}
    if vec_env_cls is None:
        vec_env_cls = SubprocVecEnv if n_agents > 1 else DummyVecEnv

    def agent(rank: int):
        def make() -> gym.Env:
            # "module:id" makes each worker import this module, which registers the ids; MetaWorld's
            # own seed fixes the agent's task set (its goals), which is otherwise drawn anew in each process
            kwargs = {**(env_kwargs or {}), "seed": None if seed is None else seed + rank}
            env = Monitor(gym.make(f"{envs.__name__}:{gym_id}", **kwargs))
            if seed is not None:
                env.action_space.seed(seed + rank)
            return wrap_rewards(env, noise, debias) if noise is not None or debias else env

        return make

    vec_env = vec_env_cls([agent(rank) for rank in range(int(n_agents))], **(vec_env_kwargs or {}))
    vec_env.seed(seed)  # reset seeds seed + i, as make_vec_env gives
    return vec_env


def check_backend(backend: str) -> str:
    """Validate an agents backend name; ``"ray"`` also needs Ray installed (the ``[ray]`` extra)."""
    if backend not in BACKENDS:
        raise ValueError(f"Unknown backend {backend!r}; choose one of {BACKENDS}")
    if backend == "ray":
        try:
            import ray  # noqa: F401
        except ImportError as error:
            raise ImportError('backend="ray" needs Ray: pip install -e ".[ray]"') from error
    return backend
