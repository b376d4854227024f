"""MetaWorld v3 tasks as gymnasium ids (n agents as one VecEnv: :mod:`sb3_qtransformer.agents`).

Importing this module registers ``MetaWorld/<task>`` (e.g. ``MetaWorld/door-unlock-v3``) for every
MetaWorld v3 task, so ``gym.make`` and rl-zoo3's ``--gym-packages sb3_qtransformer.envs`` work, also
inside ``SubprocVecEnv`` workers.
"""

import difflib
from typing import Any

import gymnasium as gym
import metaworld

from sb3_qtransformer.wrappers import EpisodeSuccess

TASKS: tuple[str, ...] = tuple(sorted(metaworld.ALL_V3_ENVIRONMENTS))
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


register_envs()
