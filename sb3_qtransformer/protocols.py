"""Training protocols: how a run's episodes, budget, update schedule and hyperparameters are set up.

- ``default``: MetaWorld's own 500-step episodes, success if any step succeeds, budgets in SB3
  timesteps (env steps of all agents together), ``QTransformer``'s own defaults (which, while training,
  play each chosen action for 2 env steps: ``action_repeat=2``).
- ``paper``: what the paper's seed code ran (``docs/protocols.md``):
  200 raw steps an episode with action repeat 2 (100 decisions, reward summed over the repeat and
  scaled by 0.5), success = the last step's, budgets and the x-axis in raw env steps of one agent,
  one gradient step per decision of each agent on a batch of 512 per agent, and its network and
  training settings. The seed code also divides the base LR by the number of agents; this protocol
  does not (``lr_divided_by_agents=False``): with a fresh batch per gradient step the division kept
  4 agents at success 0.0 to 150k (2 seeds), where the undivided LR reached 0.9 at 100k
  (``docs/results.md``). ``--hyperparams learning_rate=...`` sets any other base LR.
- ``paper-small``: the ``paper`` protocol with QTransformer's small default network (width 64, one
  layer, two heads, no dropout) and a batch of 256 per agent: the variant that fits a CPU.
- ``repeat2``: MetaWorld's own 500-step episodes (success if any step succeeds) with each action held
  for 2 raw steps (reward summed) and 2 gradient steps per decision, i.e. SAC's one update per raw env
  step; budgets and the x-axis in raw env steps of one agent; otherwise QTransformer's defaults but
  ``reward_scale=1.0`` (what it was measured with). The defaults' decisions with the repeat in the env
  instead (evaluation repeats too), where it was measured first (``docs/results.md``).
  Protocols whose env repeats set QTransformer's ``action_repeat`` to 1.

Where the seed code reuses one batch for a whole round of 100 updates, syncs agents only after
whole episodes and divides the LR by n, the ``paper`` protocol draws a fresh batch for every gradient
step, lets every agent act with the newest weights (SB3's loop) and keeps the base LR: all three are
improvements, not replications.
"""

import dataclasses
from dataclasses import dataclass, field
from typing import Any


@dataclass(frozen=True)
class Protocol:
    """One protocol. Env fields go to ``make_metaworld_env``; the rest become ``QTransformer`` kwargs.

    :param name: protocol name
    :param timesteps: default budget of a run, counted the protocol's way (``per_agent_budget``)
    :param eval_freq: default evaluation period, counted the same way
    :param max_episode_steps: raw env steps per episode (``None``: MetaWorld's 500)
    :param action_repeat: raw env steps per decision (reward summed)
    :param success: ``"any"`` (an episode succeeds if any step does) or ``"last"`` (its last step's)
    :param reward_scale: factor on every reward the learner sees (evaluation reports the raw reward;
        ``None``: QTransformer's default)
    :param per_agent_budget: ``True``: budgets and the x-axis count raw env steps of one agent;
        ``False``: SB3 timesteps, all agents' decisions together
    :param batch_size_per_agent: batch size is this times the number of agents (``None``: as given)
    :param learning_starts_per_agent: random decisions of each agent before learning (``None``: as given)
    :param lr_divided_by_agents: divide the base learning rate by the number of agents
    :param hyperparams: further ``QTransformer`` keyword arguments
    """

    name: str
    timesteps: int = 200_000
    eval_freq: int = 10_000
    max_episode_steps: int | None = None
    action_repeat: int = 1
    success: str = "any"
    reward_scale: float | None = None
    per_agent_budget: bool = False
    batch_size_per_agent: int | None = None
    learning_starts_per_agent: int | None = None
    lr_divided_by_agents: bool = False
    hyperparams: dict[str, Any] = field(default_factory=dict)

    def env_kwargs(self) -> dict[str, Any]:
        """Keyword arguments of ``make_metaworld_env`` (also for the evaluation env)."""
        kwargs: dict[str, Any] = {"action_repeat": self.action_repeat, "success": self.success}
        if self.max_episode_steps is not None:
            kwargs["episode_steps"] = self.max_episode_steps
        return kwargs

    def sb3_timesteps(self, budget: int, n_agents: int) -> int:
        """SB3 timesteps (decisions of all agents) for a budget counted the protocol's way."""
        if not self.per_agent_budget:
            return int(budget)
        return round(budget / self.action_repeat) * n_agents

    def x_per_timestep(self, n_agents: int) -> float:
        """Units of the protocol's x-axis per SB3 timestep (1, or ``action_repeat / n_agents``)."""
        return self.action_repeat / n_agents if self.per_agent_budget else 1.0

    def algo_kwargs(self, n_agents: int, hyperparams: dict[str, Any] | None = None) -> dict[str, Any]:
        """``QTransformer`` kwargs for ``n_agents``: the protocol's, then ``hyperparams`` on top.

        ``policy_kwargs`` merge key by key. Per-agent quantities (batch size, random decisions) and the LR
        division are applied after the merge, so a ``batch_size`` or ``learning_rate`` given in
        ``hyperparams`` is still per agent.
        """
        hyperparams = hyperparams or {}
        env_repeats = {"action_repeat": 1} if self.action_repeat > 1 else {}  # QTransformer must not repeat again
        kwargs = {**env_repeats, **self.hyperparams, **hyperparams}
        if "policy_kwargs" in self.hyperparams and "policy_kwargs" in hyperparams:  # merged one level deep
            kwargs["policy_kwargs"] = {**self.hyperparams["policy_kwargs"], **hyperparams["policy_kwargs"]}
        if self.batch_size_per_agent is not None:
            kwargs["batch_size"] = kwargs.pop("batch_size", self.batch_size_per_agent) * n_agents
        if self.learning_starts_per_agent is not None:
            kwargs["learning_starts"] = kwargs.pop("learning_starts", self.learning_starts_per_agent) * n_agents
        if self.lr_divided_by_agents and n_agents > 1:
            base = kwargs.get("learning_rate", 3e-4)
            if callable(base):
                raise ValueError(f"protocol {self.name!r} divides a constant learning_rate by the agents; got {base!r}")
            kwargs["learning_rate"] = float(base) / n_agents  # LR schedules then scale this base
        if self.reward_scale is not None:
            kwargs.setdefault("reward_scale", self.reward_scale)  # a reward_scale in hyperparams wins
        return kwargs


PAPER = Protocol(
    "paper",
    max_episode_steps=200,
    action_repeat=2,
    success="last",
    reward_scale=0.5,
    per_agent_budget=True,
    batch_size_per_agent=512,
    learning_starts_per_agent=2000,
    lr_divided_by_agents=False,  # the seed code's True: measured to stall 4 agents (module docstring)
    hyperparams={
        "learning_rate": 3e-4,
        "gamma": 0.98,
        "n_steps": 3,
        "train_freq": 1,
        "gradient_steps": 1,  # one per vectorized step = one per decision of each agent
        "tau": 0.005,
        "target_update_interval": 10,
        "td_loss": "huber",
        "eta": 0.0,
        "max_grad_norm": 20.0,
        "exploration_fraction": 0.5,
        "exploration_final_eps": 0.01,
        "policy_kwargs": {
            "n_bins": 256,
            "d_model": 128,
            "n_layers": 2,
            "n_heads": 8,
            "dropout": 0.1,
            "optimizer_kwargs": {"eps": 1e-5, "weight_decay": 1e-6},
        },
    },
)

# The paper's protocol with QTransformer's small default network and batch 256 per agent: what fits a CPU.
PAPER_SMALL = dataclasses.replace(
    PAPER,
    name="paper-small",
    batch_size_per_agent=256,
    hyperparams={
        **PAPER.hyperparams,
        "policy_kwargs": {
            **PAPER.hyperparams["policy_kwargs"],
            "d_model": 64,
            "n_layers": 1,
            "n_heads": 2,
            "dropout": 0.0,
        },
    },
)

# MetaWorld's 500-step episodes, each action held for 2 raw steps, one update per raw env step.
# Its reward scale stays the 1.0 it was measured with (the defaults' 0.1 came later and was not run on it).
REPEAT2 = Protocol(
    "repeat2", action_repeat=2, reward_scale=1.0, per_agent_budget=True, hyperparams={"gradient_steps": 2}
)

PROTOCOLS: dict[str, Protocol] = {
    "default": Protocol("default", timesteps=20_000, eval_freq=5_000),
    "paper": PAPER,
    "paper-small": PAPER_SMALL,
    "repeat2": REPEAT2,
}


def get_protocol(name: str) -> Protocol:
    """The protocol called ``name``.

    :raises ValueError: for an unknown name, listing the known ones
    """
    if name not in PROTOCOLS:
        raise ValueError(f"Unknown protocol {name!r}; choose one of {tuple(PROTOCOLS)}")
    return PROTOCOLS[name]
