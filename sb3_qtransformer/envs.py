"""MetaWorld v3 tasks as gymnasium ids, and ``make_agents``: n parallel agents as one VecEnv (DQT).

Importing this module registers ``MetaWorld/<task>`` (e.g. ``MetaWorld/door-unlock-v3``) for every
MetaWorld v3 task, so ``gym.make`` and rl-zoo3's ``--gym-packages sb3_qtransformer.envs`` work, also
inside ``SubprocVecEnv`` workers.
"""

import difflib
from typing import Any

import gymnasium as gym
import metaworld
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecEnv

from sb3_qtransformer.debias import CenteredReward
from sb3_qtransformer.wrappers import EpisodeSuccess, NoisyReward

TASKS: tuple[str, ...] = tuple(sorted(metaworld.ALL_V3_ENVIRONMENTS))
BACKENDS = ("subproc", "ray")
PAPER_TASKS: tuple[str, ...] = ("door-unlock-v3", "hammer-v3", "reach-wall-v3", "plate-slide-v3")
NAMESPACE = "MetaWorld"


def check_task(task: str) -> str:
    """Return the MetaWorld task name of ``task`` (``door-unlock-v3`` or ``MetaWorld/door-unlock-v3``).

    :raises ValueError: for an unknown task, suggesting close names
    """
    name = task.removeprefix(f"{NAMESPACE}/")
    if name not in TASKS:
        close = difflib.get_close_matches(name, TASKS, n=3, cutoff=0.5)
        hint = f" Did you mean {', '.join(close)}?" if close else ""
        raise ValueError(f"Unknown MetaWorld task {task!r}.{hint} Known tasks: {', '.join(TASKS)}")
    return name


def env_id(task: str) -> str:
    """The gymnasium id registered for a task, e.g. ``MetaWorld/door-unlock-v3``."""
    return f"{NAMESPACE}/{check_task(task)}"


def make_metaworld_env(
    task: str,
    seed: int | None = None,
    render_mode: str | None = None,
    action_repeat: int = 1,
    success: str = "any",
    episode_steps: int | None = None,
    **kwargs: Any,
) -> gym.Env:
    """One MetaWorld v3 env (random goal per episode, 500-step episodes) that reports ``is_success``.

    :param task: MetaWorld task name, e.g. ``door-unlock-v3``
    :param seed: seed of MetaWorld's task sampler (reset seeds still apply)
    :param render_mode: passed to MetaWorld
    :param action_repeat: raw steps per decision, rewards summed (gymnasium's ``RepeatAction``)
    :param success: ``"any"``: an episode succeeds if any step does; ``"last"``: if its last step does
    :param episode_steps: raw env steps per episode (MetaWorld's ``max_episode_steps``; ``None``: its 500).
        Through ``gym.make`` pass this, not ``max_episode_steps``, which gymnasium takes for a TimeLimit
        of its own counting decisions
    :param kwargs: further MetaWorld options (``terminate_on_success``, ...)
    """
    if episode_steps is not None:
        kwargs["max_episode_steps"] = int(episode_steps)
    env = metaworld.make_mt_envs(check_task(task), seed=seed, render_mode=render_mode, **kwargs)
    if int(action_repeat) != action_repeat or action_repeat < 1:
        raise ValueError(f"action_repeat must be an integer >= 1, got {action_repeat}")
    if action_repeat > 1:
        env = gym.wrappers.RepeatAction(env, int(action_repeat))
    return EpisodeSuccess(env, success=success)


def register_envs() -> None:
    """Register ``MetaWorld/<task>`` for every MetaWorld v3 task (idempotent)."""
    for task in TASKS:
        gym_id = f"{NAMESPACE}/{task}"
        if gym_id not in gym.registry:
            gym.register(
                id=gym_id,
                entry_point="sb3_qtransformer.envs:make_metaworld_env",
                kwargs={"task": task},
                disable_env_checker=True,  # MetaWorld's obs leave their declared bounds
            )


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
            env = Monitor(gym.make(f"{__name__}:{gym_id}", **kwargs))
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


register_envs()
