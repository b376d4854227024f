"""Q-Transformer (Chebotar et al., 2023) as an SB3 off-policy algorithm, following section 4.1 of
"Scalability and Noise Resilience in Q-Transformer" (equations 1-10)."""

import io
import json
import warnings
import zipfile
from functools import partial
from typing import Any, ClassVar, TypeVar

import numpy as np
import torch as th
import torch.nn.functional as F
from gymnasium import spaces
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.noise import ActionNoise, NormalActionNoise
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.save_util import open_path
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, PyTorchObs, Schedule
from stable_baselines3.common.utils import LinearSchedule

from sb3_qtransformer.qtransformer.action_repeat import RepeatedActions
from sb3_qtransformer.qtransformer.buffers import MCReturnNStepReplayBuffer, MCReturnReplayBuffer
from sb3_qtransformer.qtransformer.policies import (
    MlpPolicy,
    QTransformerNetwork,
    QTransformerPolicy,
    actions_to_bins,
    bins_to_actions,
    true_false_or,
)

# compile_update="auto": eager updates before the loss is compiled. On the 2-core CPU here the compile takes 3-30 s
# and, in bf16, saves about 3 ms per update at batch 256 (learn() 1.22x, docs/benchmarks.md), so it pays back within
# about 10k updates: runs of fewer updates (one per env step at the defaults, past learning_starts) never compile.
# In fp32 it measured no gain on CPU (0.89x-1.06x, docs/benchmarks.md), so "auto" compiles a bf16 body only.
COMPILE_UPDATE_AFTER = 10_000

SelfQTransformer = TypeVar("SelfQTransformer", bound="QTransformer")

TD_LOSSES = ("mse", "huber")
SAME_STEP_TARGETS = ("online", "target")
REGULARIZERS = ("cql", "min_value", "none")
BACKUPS = ("max", "soft", "double")


EZ_MAX_DURATION = 100  # longest hold of a random action under ez_greedy, in steps


def check_rewards(rewards: np.ndarray) -> None:
    """Refuse a NaN or infinite reward before it reaches the replay buffer (it would make a NaN model)."""
    if not np.isfinite(rewards).all():
        raise ValueError(
            f"QTransformer: the environment returned a NaN or infinite reward ({rewards}); "
            "check the environment or reward wrapper (for example the noise parameters)"
        )


def state_value(q_values: th.Tensor, temperature: th.Tensor | None = None) -> th.Tensor:
    """Value of choosing the next bin: min over twin heads, then max over bins, or soft max.

    :param q_values: (..., H, K)
    :param temperature: ``None``: ``max_k Q`` (eq. 9). A scalar alpha: ``alpha * logsumexp_k(Q / alpha)``,
        the value of the policy ``softmax(Q / alpha)`` with its entropy bonus (soft Q-learning)
    :return: (...)
    """
    q_min = q_values.amin(dim=-2)  # (..., K)
    if temperature is None:
        return q_min.amax(dim=-1)
    return temperature * th.logsumexp(q_min / temperature, dim=-1)


def double_value(q_values: th.Tensor) -> th.Tensor:
    """Value of choosing the next bin, double Q-learning over the twin heads: each head picks its best bin,
    the next head values it, and the lower of those values is taken.

    Where the heads' fitting errors differ, the max no longer picks the bin whose error is largest
    (van Hasselt, 2010), so rarely tried bins stop pulling the targets up.

    :param q_values: (..., H, K), H >= 2
    :return: (...)
    """
    best = q_values.argmax(dim=-1, keepdim=True)  # (..., H, 1): each head's own argmax
    valued_by_next_head = q_values.roll(1, dims=-2).gather(-1, best).squeeze(-1)  # (..., H)
    return valued_by_next_head.amin(dim=-1)


def policy_entropy(q_values: th.Tensor, temperature: th.Tensor) -> th.Tensor:
    """Mean entropy (nats) of ``softmax(min_h Q / alpha)`` over bins, for (..., H, K) Q-values."""
    log_policy = F.log_softmax(q_values.amin(dim=-2) / temperature, dim=-1)  # (..., K)
    return -(log_policy.exp() * log_policy).sum(dim=-1).mean()


def bellman_targets(
    next_dim_q_max: th.Tensor,
    next_state_q_max: th.Tensor,
    rewards: th.Tensor,
    dones: th.Tensor,
    discounts: th.Tensor | float,
) -> th.Tensor:
    """Per-dimension Bellman targets, eq. 9.

    :param next_dim_q_max: ``max_a Q_target(s, a^{1:i}, a^{i+1})`` for i = 1..N-1, shape (B, N-1)
    :param next_state_q_max: ``max_a Q_target(s', a^1)``, shape (B, 1)
    :param rewards: (B, 1)
    :param dones: termination (not truncation), (B, 1)
    :param discounts: gamma, or gamma^n for n-step returns, (B, 1) or a float
    :return: targets (B, N)
    """
    last_dim_target = rewards + (1.0 - dones) * discounts * next_state_q_max  # (B, 1)
    return th.cat([next_dim_q_max, last_dim_target], dim=1)


class QTransformer(OffPolicyAlgorithm):
    """
    Q-Transformer: autoregressive Q-learning over discretized action dimensions.

    Each action dimension is cut into ``n_bins`` bins; a causal transformer gives the Q-values of
    dimension i given the state and dimensions 1..i-1; actions are chosen by argmax one dimension at
    a time (eq. 1) with epsilon-greedy exploration (eq. 2). The loss is a TD loss on per-dimension
    Bellman targets (eq. 6, 9) plus ``eta`` times a conservative term (eq. 7-8); the target network
    is an EMA of the online one (eq. 10). With a VecEnv of n envs it is the paper's DQT: n agents
    acting with the newest weights (eq. 11), feeding one learner.

    :param policy: The policy model to use ("MlpPolicy" or a class)
    :param env: The environment to learn from (if registered in Gym, can be str)
    :param learning_rate: learning rate, or a schedule of the progress remaining (1 to 0)
    :param buffer_size: size of the replay buffer
    :param learning_starts: how many steps to collect (uniformly random actions) before learning starts
    :param batch_size: minibatch size of each gradient update
    :param tau: EMA coefficient of the target network (eq. 10)
    :param gamma: discount factor
    :param train_freq: update the model every ``train_freq`` steps, or a tuple like ``(5, "step")``
    :param gradient_steps: gradient steps after each rollout (-1: as many as env steps)
    :param action_repeat: during training, each action chosen (random, exploring or greedy) is played for
        this many env steps and stored as one transition with the rewards summed (as gymnasium's
        ``RepeatAction``, cut short by the episode's end), so ``gamma`` and ``n_steps`` count these
        decisions. Timesteps, ``train_freq``, ``learning_starts`` and callbacks still count env steps, and
        ``predict`` decides at every step. 1: off. Keep 1 where the env repeats actions itself
    :param action_noise: noise added to the (epsilon-greedy) action in [-1, 1] at every step, as in SB3's
        TD3: local exploration around the greedy action; the buffer keeps its bin. A float ``sigma`` is
        ``NormalActionNoise`` with that standard deviation on every dimension (0: none)
    :param replay_buffer_class: replay buffer class (``None``: chosen automatically)
    :param replay_buffer_kwargs: keyword arguments of the replay buffer
    :param optimize_memory_usage: memory efficient replay buffer
    :param n_steps: n-step returns (SB3's ``NStepReplayBuffer``) when > 1
    :param target_update_interval: update the target network every ``target_update_interval`` gradient steps
    :param exploration_fraction: fraction of training over which epsilon decays linearly (eq. 2)
    :param exploration_initial_eps: initial probability of a random action
    :param exploration_final_eps: final probability of a random action
    :param ez_greedy: mu of εz-greedy exploration (Dabney et al., 2021): an agent that explores holds its
        random action for n ~ zeta(mu) steps (n <= 100, ended by the episode's end), so that exploring moves
        the arm somewhere rather than jittering in place; mu = 2 as in that paper. ``None``: epsilon-greedy,
        one random step at a time
    :param td_loss: "mse" (eq. 6) or "huber"
    :param regularizer: conservative term: "cql" (eq. 7, logsumexp over bins minus the dataset bin),
        "min_value" (Q-Transformer's original: push non-dataset bins towards ``min_q_value``) or "none"
    :param eta: weight of the conservative term (eq. 8); 0 (the default, as the paper's code online) skips it
    :param min_q_value: value the "min_value" regulariser pushes towards (the lowest return)
    :param max_grad_norm: maximum gradient norm (``None``: no clipping)
    :param same_step_target: network giving the within-step maxima of eq. 9 (dimension i < N):
        "online" (the online network's detached Q-values, already computed for the loss: no lag between
        dimensions) or "target" (the EMA target network, as Q-Transformer: one target lag per dimension)
    :param reward_scale: factor on every reward in the targets (keeps Q-values in a range the network fits;
        0.1 measured above 1.0 on MetaWorld, ``docs/results.md``; rewards of order 1 in short episodes, or
        ``backup="soft"``, may want 1.0)
    :param mc_return_bound: clamp the targets from below by the discounted return the data obtained
        (Q-Transformer's Monte-Carlo lower bound; valid for non-negative rewards, such as MetaWorld's)
    :param advantage_learning: weight ``k`` in [0, 1) of the advantage-learning operator (Bellemare et al.,
        2016): every target minus ``k * (max_b Q(s, a^{<i}, b) - Q(s, a^{<=i}))``, from the same Q-values as the
        within-step maxima. It widens the gap between the best bin and the others about 1 / (1 - k) times and
        keeps the greedy policy optimal; for small action gaps (short time steps). 0: off
    :param backup: "max" (eq. 9: the max over bins) or "soft" (soft Q-learning: ``alpha * logsumexp(Q / alpha)``
        over bins for every dimension, which under the autoregressive factorisation is the soft value of the
        whole action; non-deterministic actions are then sampled from ``softmax(Q / alpha)`` dimension by
        dimension, on top of the epsilon-greedy exploration, which you may set to 0) or "double" (double
        Q-learning over the twin heads: each head's best bin valued by the other head, the lower value taken;
        needs ``n_q_heads >= 2``)
    :param ent_coef: alpha of ``backup="soft"``: a float, or "auto" / "auto_0.1" to learn it (initial value
        1 / 0.1) so that each dimension's policy keeps ``target_entropy``, as SAC does
    :param target_entropy: entropy per action dimension, in nats, that a learned ``ent_coef`` aims at.
        "auto": SAC's -1 nat per dimension as bins of width 2 / K hold it, ``log(K / 2) - 1``
    :param compile_update: ``torch.compile`` the loss (the forward, the targets, the TD and conservative terms)
        and its backward, one static graph for the batch size (3-30 s on CPU); the optimizer step and the target
        update stay eager. ``True``: from the first update; ``"auto"`` (default): after ``COMPILE_UPDATE_AFTER``
        eager updates, for networks whose body runs in bf16 (in fp32 the compile measured no gain) and without
        dropout (whose masks would be drawn inside the graph, which made the compiled attention slower,
        ``qtransformer/dropout.py``); ``False``: never. After a failed compile it warns and trains eagerly.
        ``learn()`` at the bf16 defaults is about 1.2x faster with it (``docs/benchmarks.md``)
    :param stats_window_size: window size of the rollout logging
    :param tensorboard_log: log location for tensorboard (``None``: no logging)
    :param policy_kwargs: policy keyword arguments (``n_bins``, ``d_model``, ``n_layers``, ...)
    :param verbose: 0 no output, 1 info, 2 debug
    :param seed: seed of the pseudo random generators
    :param device: device (cpu, cuda, auto)
    :param _init_setup_model: whether to build the network at the creation of the instance
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"MlpPolicy": MlpPolicy}
    exploration_schedule: Schedule
    q_net: QTransformerNetwork
    q_net_target: QTransformerNetwork
    policy: QTransformerPolicy

    def __init__(
        self,
        policy: str | type[QTransformerPolicy],
        env: GymEnv | str,
        learning_rate: float | Schedule = 3e-4,
        buffer_size: int = 1_000_000,
        learning_starts: int = 1000,
        batch_size: int = 256,
        tau: float = 0.005,
        gamma: float = 0.98,
        train_freq: int | tuple[int, str] = 1,
        gradient_steps: int = 1,
        action_repeat: int = 2,
        action_noise: ActionNoise | float | None = None,
        replay_buffer_class: type[ReplayBuffer] | None = None,
        replay_buffer_kwargs: dict[str, Any] | None = None,
        optimize_memory_usage: bool = False,
        n_steps: int = 3,
        target_update_interval: int = 10,
        exploration_fraction: float = 0.1,
        exploration_initial_eps: float = 1.0,
        exploration_final_eps: float = 0.05,
        ez_greedy: float | None = None,
        td_loss: str = "huber",
        regularizer: str = "cql",
        eta: float = 0.0,
        min_q_value: float = 0.0,
        max_grad_norm: float | None = 20.0,
        same_step_target: str = "online",
        reward_scale: float = 0.1,
        mc_return_bound: bool = False,
        advantage_learning: float = 0.0,
        backup: str = "max",
        ent_coef: str | float = "auto",
        target_entropy: str | float = "auto",
        compile_update: bool | str = "auto",
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: th.device | str = "auto",
        _init_setup_model: bool = True,
    ):
        if td_loss not in TD_LOSSES:
            raise ValueError(f"Unknown td_loss {td_loss!r}; choose one of {TD_LOSSES}")
        if regularizer not in REGULARIZERS:
            raise ValueError(f"Unknown regularizer {regularizer!r}; choose one of {REGULARIZERS}")
        if same_step_target not in SAME_STEP_TARGETS:
            raise ValueError(f"Unknown same_step_target {same_step_target!r}; choose one of {SAME_STEP_TARGETS}")
        if backup not in BACKUPS:
            raise ValueError(f"Unknown backup {backup!r}; choose one of {BACKUPS}")
        self._check_ent_coef(ent_coef)
        if not (target_entropy == "auto" or isinstance(target_entropy, (int, float))):
            raise ValueError(f"target_entropy must be 'auto' or a float (nats per dimension), got {target_entropy!r}")
        if not 0.0 <= advantage_learning < 1.0:
            raise ValueError(f"advantage_learning must be in [0, 1), got {advantage_learning}")
        if not reward_scale > 0:
            raise ValueError(f"reward_scale must be > 0, got {reward_scale}")
        if eta < 0:
            raise ValueError(f"eta must be >= 0, got {eta}")
        if isinstance(action_noise, (int, float)) and not action_noise >= 0:
            raise ValueError(f"action_noise as a float is a standard deviation and must be >= 0, got {action_noise}")
        if ez_greedy is not None and not ez_greedy > 1:
            raise ValueError(f"ez_greedy is the exponent mu of a zeta distribution and must be > 1, got {ez_greedy}")
        if int(action_repeat) != action_repeat or action_repeat < 1:
            raise ValueError(f"action_repeat must be an integer >= 1, got {action_repeat}")
        if target_update_interval < 1:
            raise ValueError(f"target_update_interval must be >= 1, got {target_update_interval}")
        compile_update = true_false_or("compile_update", compile_update, "auto")
        if not isinstance(env, str) and env is not None:
            self._check_action_space(env.action_space)  # before SB3's own, less explicit, checks
        super().__init__(
            policy,
            env,
            learning_rate,
            buffer_size,
            learning_starts,
            batch_size,
            tau,
            gamma,
            train_freq,
            gradient_steps,
            action_noise=action_noise,
            replay_buffer_class=replay_buffer_class,
            replay_buffer_kwargs=replay_buffer_kwargs,
            optimize_memory_usage=optimize_memory_usage,
            n_steps=n_steps,
            policy_kwargs=policy_kwargs,
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            verbose=verbose,
            device=device,
            seed=seed,
            sde_support=False,
            supported_action_spaces=None,  # checked below with a clearer message
            support_multi_env=True,
        )
        if env is not None:  # load() builds the model without an env first
            self._check_action_space(self.action_space)  # envs given by id
        self.exploration_initial_eps = exploration_initial_eps
        self.exploration_final_eps = exploration_final_eps
        self.exploration_fraction = exploration_fraction
        self.ez_greedy = ez_greedy
        self._hold_left: np.ndarray | None = None  # per env: steps its held random action has left (ez_greedy)
        self._held_action: np.ndarray | None = None  # per env: that action, scaled to [-1, 1]
        self.action_repeat = int(action_repeat)
        self._repeated: RepeatedActions | None = None  # rollout state of action_repeat, not saved
        self.target_update_interval = target_update_interval
        self.td_loss = td_loss
        self.regularizer = regularizer
        self.eta = eta
        self.min_q_value = min_q_value
        self.max_grad_norm = max_grad_norm
        self.same_step_target = same_step_target
        self.reward_scale = reward_scale
        self.mc_return_bound = mc_return_bound
        self.advantage_learning = advantage_learning
        self.backup = backup
        self.ent_coef = ent_coef
        self.target_entropy = target_entropy
        self.compile_update = compile_update
        self._compiled_losses: Any = None  # torch.compile of _losses (compile_update), made at the first update
        self.log_ent_coef: th.Tensor | None = None  # learned alpha (backup="soft", ent_coef="auto...")
        self.ent_coef_tensor: th.Tensor | None = None  # fixed alpha
        self.ent_coef_optimizer: th.optim.Adam | None = None
        # "epsilon" of the epsilon-greedy exploration
        self.exploration_rate = 0.0

        if _init_setup_model:
            self._setup_model()

    @staticmethod
    def _check_ent_coef(ent_coef: str | float) -> float:
        """alpha's fixed or initial value: ``ent_coef`` itself, 1 for "auto", X for "auto_X"."""
        value = ent_coef
        if isinstance(ent_coef, str):
            value = ent_coef.split("_", 1)[1] if ent_coef.startswith("auto_") else ("1" if ent_coef == "auto" else "")
        try:
            value = float(value)
        except (TypeError, ValueError):
            value = 0.0
        if not value > 0:
            raise ValueError(f"ent_coef must be a float > 0, 'auto' or 'auto_<initial value > 0>', got {ent_coef!r}")
        return value

    @staticmethod
    def _check_action_space(action_space: spaces.Space | None) -> None:
        if not isinstance(action_space, spaces.Box):
            raise TypeError(
                "QTransformer needs a continuous Box action space (each dimension is discretized into bins), "
                f"got {action_space}"
            )
        if not (np.all(np.isfinite(action_space.low)) and np.all(np.isfinite(action_space.high))):
            raise ValueError(
                "QTransformer needs a bounded Box action space (finite low and high) to place its bins, "
                f"got {action_space}"
            )

    def _setup_model(self) -> None:
        if self.mc_return_bound and self.replay_buffer_class is None:
            self.replay_buffer_class = MCReturnNStepReplayBuffer if self.n_steps > 1 else MCReturnReplayBuffer
            self.replay_buffer_kwargs = {**self.replay_buffer_kwargs, "gamma": self.gamma}
            if self.n_steps > 1:
                self.replay_buffer_kwargs["n_steps"] = self.n_steps
        with warnings.catch_warnings():  # our n-step buffer above is set up with n_steps
            warnings.filterwarnings("ignore", message="`n_steps=.*` is ignored because a custom")
            super()._setup_model()
        self._create_aliases()
        if isinstance(self.action_noise, (int, float)):  # a sigma: Gaussian noise on every dimension
            sigma, shape = float(self.action_noise), self.action_space.shape
            self.action_noise = NormalActionNoise(np.zeros(shape), np.full(shape, sigma)) if sigma > 0 else None
        self.exploration_schedule = LinearSchedule(
            self.exploration_initial_eps, self.exploration_final_eps, self.exploration_fraction
        )
        if self.backup == "soft":
            self._setup_ent_coef()
        if self.backup == "double" and self.q_net.n_q_heads < 2:
            raise ValueError(f"backup='double' needs policy_kwargs n_q_heads >= 2, got {self.q_net.n_q_heads}")

    def _setup_ent_coef(self) -> None:
        """alpha of the soft backup: a fixed tensor, or a learned log-alpha with its optimizer (as SB3's SAC)."""
        if self.target_entropy == "auto":
            self.target_entropy = float(np.log(self.n_bins / 2.0) - 1.0)
        self.target_entropy = float(self.target_entropy)
        value = self._check_ent_coef(self.ent_coef)
        if isinstance(self.ent_coef, str):  # "auto" or "auto_<initial>": learned
            self.log_ent_coef = th.full((1,), np.log(value), device=self.device).requires_grad_(True)
            self.ent_coef_optimizer = th.optim.Adam([self.log_ent_coef], lr=self.lr_schedule(1))
        else:
            self.ent_coef_tensor = th.tensor(value, device=self.device)

    def _alpha(self) -> th.Tensor:
        """Current alpha of the soft backup (a detached scalar tensor)."""
        if self.log_ent_coef is not None:
            return self.log_ent_coef.detach().exp().squeeze()
        assert self.ent_coef_tensor is not None
        return self.ent_coef_tensor

    def _create_aliases(self) -> None:
        self.q_net = self.policy.q_net
        self.q_net_target = self.policy.q_net_target
        self.n_bins = self.policy.n_bins

    @th.no_grad()
    def _update_target(self) -> None:
        """Eq. 10, theta' <- (1 - tau) theta' + tau theta, as one fused op over all tensors (SB3's
        ``polyak_update`` loops over them in Python: 3.5x the time, ``benchmarks/target_ema.py``)."""
        th._foreach_lerp_(list(self.q_net_target.parameters()), list(self.q_net.parameters()), self.tau)

    def _on_step(self) -> None:
        """Update the exploration rate (eq. 2); called after each env step in ``collect_rollouts``."""
        self.exploration_rate = self.exploration_schedule(self._current_progress_remaining)
        self.logger.record("rollout/exploration_rate", self.exploration_rate)

    # --- targets and losses (eq. 6-9) ------------------------------------------------------------
    def compute_targets(
        self,
        observations: PyTorchObs,
        action_bins: th.Tensor,
        next_observations: PyTorchObs,
        rewards: th.Tensor,
        dones: th.Tensor,
        discounts: th.Tensor | float,
        same_step_q: th.Tensor | None = None,
        temperature: th.Tensor | None = None,
    ) -> th.Tensor:
        """Targets of eq. 9, min over twin Q-heads, shape (B, N).

        The next state's value always comes from the target network. The within-step maxima (i < N) come
        from ``same_step_q`` (B, N, H, K) when given (the online network's detached Q-values, see
        ``same_step_target``), else from the target network too. With ``temperature`` (alpha), every max
        over bins is the soft one of ``state_value``; with ``backup="double"`` it is ``double_value``.
        ``advantage_learning`` subtracts its gap term from them.
        """
        with th.no_grad():
            # i < N: max over bins of dimension i+1 given the dataset's a^{1:i}
            if same_step_q is None:
                same_step_q = self.q_net_target(observations, action_bins)  # (B, N, H, K)
            value = double_value if self.backup == "double" else partial(state_value, temperature=temperature)
            next_dim_q_max = value(same_step_q[:, 1:])  # (B, N-1)
            # i = N: bootstrap from dimension 1 of the next state (needs the state token only)
            q_next_state = self.q_net_target.first_dim_q_values(next_observations)  # (B, H, K)
            next_state_q_max = value(q_next_state).unsqueeze(1)  # (B, 1)
            targets = bellman_targets(next_dim_q_max, next_state_q_max, rewards, dones, discounts)
            if self.advantage_learning > 0:  # T Q(s, a) - k (V(s) - Q(s, a)), per dimension
                index = action_bins[:, :, None, None].expand(-1, -1, same_step_q.shape[2], 1)
                q_taken = same_step_q.gather(dim=3, index=index).squeeze(3).amin(dim=2)  # (B, N)
                targets = targets - self.advantage_learning * (value(same_step_q) - q_taken)
            return targets

    def conservative_loss(self, q_values: th.Tensor, action_bins: th.Tensor, q_taken: th.Tensor) -> th.Tensor:
        """Conservative term of eq. 7 (``"cql"``) or Q-Transformer's original regulariser (``"min_value"``).

        :param q_values: (B, N, H, K)
        :param action_bins: dataset bins (B, N)
        :param q_taken: Q-values of the dataset bins (B, N, H)
        """
        if self.regularizer == "cql":
            return (th.logsumexp(q_values, dim=-1) - q_taken).mean()
        if self.regularizer == "min_value":
            not_taken = 1.0 - F.one_hot(action_bins, self.n_bins).unsqueeze(2).to(q_values.dtype)  # (B, N, 1, K)
            squared = (q_values - self.min_q_value).pow(2) * not_taken
            return squared.sum(dim=-1).mean() / (self.n_bins - 1)
        return q_values.new_zeros(())

    def _setup_learn(self, *args, **kwargs):
        self._repeated = None  # a new learn() starts a new decision in every env
        return super()._setup_learn(*args, **kwargs)

    def _store_transition(self, replay_buffer, buffer_action, new_obs, reward, dones, infos) -> None:
        check_rewards(reward)  # here, on the host: train() then needs no device sync to check them
        if self.action_repeat > 1:  # SB3's bookkeeping, with the repeat's decisions between it and the buffer
            repeated = self._repeated_actions(len(dones))
            repeated.replay_buffer = replay_buffer
            replay_buffer = repeated
        super()._store_transition(replay_buffer, buffer_action, new_obs, reward, dones, infos)
        if self._hold_left is not None:
            self._hold_left[dones] = 0  # a held random action ends with its episode

    def _sample_action(self, learning_starts: int, action_noise=None, n_envs: int = 1) -> tuple[np.ndarray, np.ndarray]:
        """SB3's, with ``action_repeat``: envs in the middle of a decision play its action again."""
        if self.action_repeat == 1:
            return self._choose_action(learning_starts, action_noise, n_envs)
        repeated = self._repeated_actions(n_envs)
        choosing = repeated.choosing
        if not choosing.any():  # the common case: no forward pass
            assert repeated.action is not None and repeated.buffer_action is not None
            return repeated.action.copy(), repeated.buffer_action.copy()
        hold_left = None if self._hold_left is None else self._hold_left.copy()
        action, buffer_action = self._choose_action(learning_starts, action_noise, n_envs)
        if not choosing.all():
            assert repeated.action is not None and repeated.buffer_action is not None
            action[~choosing], buffer_action[~choosing] = repeated.action[~choosing], repeated.buffer_action[~choosing]
            if hold_left is not None and self._hold_left is not None and len(hold_left) == n_envs:
                self._hold_left[~choosing] = hold_left[~choosing]  # ez_greedy counts decisions
        repeated.action, repeated.buffer_action = action.copy(), buffer_action.copy()
        return action, buffer_action

    def _repeated_actions(self, n_envs: int) -> RepeatedActions:
        if self._repeated is None or len(self._repeated.steps) != n_envs:
            self._repeated = RepeatedActions(self.replay_buffer, self.action_repeat, n_envs)  # type: ignore[arg-type]
        return self._repeated

    def _choose_action(self, learning_starts: int, action_noise=None, n_envs: int = 1) -> tuple[np.ndarray, np.ndarray]:
        """SB3's ``_sample_action``, with ``ez_greedy``: an env that starts exploring draws a random action
        and a duration n ~ zeta(mu), and plays that action for n decisions; the other envs act greedily."""
        if self.ez_greedy is None or self.num_timesteps < learning_starts:
            return super()._sample_action(learning_starts, action_noise, n_envs)
        if self._hold_left is None or len(self._hold_left) != n_envs:
            self._hold_left = np.zeros(n_envs, dtype=np.int64)
            self._held_action = np.zeros((n_envs, *self.action_space.shape), dtype=np.float32)
        assert self._held_action is not None
        starts = (self._hold_left == 0) & (np.random.rand(n_envs) < self.exploration_rate)
        if starts.any():
            self._hold_left[starts] = np.minimum(np.random.zipf(self.ez_greedy, int(starts.sum())), EZ_MAX_DURATION)
            self._held_action[starts] = self.policy.scale_action(self._random_actions(int(starts.sum())))
        holding = self._hold_left > 0
        rate, self.exploration_rate = self.exploration_rate, 0.0  # the others: greedy (or soft) actions
        try:
            action, buffer_action = super()._sample_action(learning_starts, action_noise, n_envs)
        finally:
            self.exploration_rate = rate
        buffer_action[holding] = self._held_action[holding]
        action[holding] = self.policy.unscale_action(self._held_action[holding])
        self._hold_left[holding] -= 1
        return action, buffer_action

    def train(self, gradient_steps: int, batch_size: int = 256) -> None:
        if self.replay_buffer is not None and self.replay_buffer.size() == 0:
            return  # with action_repeat and learning_starts < action_repeat, no decision is complete yet
        self.policy.set_training_mode(True)
        optimizers = [self.policy.optimizer]
        if self.ent_coef_optimizer is not None:
            optimizers.append(self.ent_coef_optimizer)
        self._update_learning_rate(optimizers)

        losses, td_losses, conservative_losses, q_means, alphas, entropies = [], [], [], [], [], []
        for _ in range(gradient_steps):
            alpha = self._alpha() if self.backup == "soft" else None
            replay_data = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)  # type: ignore[union-attr]
            loss, td_loss, conservative_loss, q_taken, q_values = self._batch_losses(replay_data, alpha)
            if conservative_loss is not None:
                conservative_losses.append(conservative_loss.detach())

            if alpha is not None:  # SAC's temperature loss, per dimension: raise alpha when entropy is too low
                entropy = policy_entropy(q_values.detach(), alpha)
                if self.ent_coef_optimizer is not None and self.log_ent_coef is not None:
                    ent_coef_loss = self.log_ent_coef * (entropy - self.target_entropy)
                    self.ent_coef_optimizer.zero_grad()
                    ent_coef_loss.sum().backward()
                    self.ent_coef_optimizer.step()
                alphas.append(alpha)
                entropies.append(entropy)

            self.policy.optimizer.zero_grad()
            loss.backward()
            if self.max_grad_norm is not None:
                th.nn.utils.clip_grad_norm_(self.q_net.parameters(), self.max_grad_norm)
            self.policy.optimizer.step()
            self._n_updates += 1

            if self._n_updates % self.target_update_interval == 0:
                self._update_target()

            losses.append(loss.detach())
            td_losses.append(td_loss.detach())
            q_means.append(q_taken.detach().mean())

        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/loss", th.stack(losses).mean().item())
        self.logger.record("train/td_loss", th.stack(td_losses).mean().item())
        if conservative_losses:  # not computed when it is not in the loss (eta = 0 or no regularizer)
            self.logger.record("train/conservative_loss", th.stack(conservative_losses).mean().item())
        self.logger.record("train/q_mean", th.stack(q_means).mean().item())
        if alphas:
            self.logger.record("train/ent_coef", th.stack(alphas).mean().item())
            self.logger.record("train/entropy", th.stack(entropies).mean().item())

    def _losses(
        self, replay_data: Any, alpha: th.Tensor | None
    ) -> tuple[th.Tensor, th.Tensor, th.Tensor | None, th.Tensor, th.Tensor]:
        """One batch's loss (eq. 6, plus eq. 8's conservative term): loss, TD loss, conservative loss (or None),
        the taken bins' Q-values (B, N, H) and every bin's (B, N, H, K)."""
        # For n-step replay, the discount is gamma**n (when no early termination)
        discounts = replay_data.discounts if replay_data.discounts is not None else self.gamma
        action_bins = actions_to_bins(replay_data.actions.flatten(1), self.n_bins)  # (B, N)
        conservative = self.eta > 0 and self.regularizer != "none"  # a term over all bins, with gradients

        q_taken, q_values = self.q_net.taken_and_all_q_values(
            replay_data.observations, action_bins, grad_all_bins=conservative
        )  # (B, N, H), (B, N, H, K)
        targets = self.compute_targets(
            replay_data.observations,
            action_bins,
            replay_data.next_observations,
            replay_data.rewards * self.reward_scale,
            replay_data.dones,
            discounts,
            same_step_q=q_values.detach() if self.same_step_target == "online" else None,
            temperature=alpha,
        )  # (B, N)
        if self.mc_return_bound and hasattr(replay_data, "mc_returns"):
            # Q(s, a^{1:i}) >= Q(s, a) >= the return the data obtained (Q-Transformer's lower bound)
            targets = targets.maximum(replay_data.mc_returns * self.reward_scale)

        targets = targets.unsqueeze(2).expand_as(q_taken)
        if self.td_loss == "huber":
            td_loss = F.smooth_l1_loss(q_taken, targets)
        else:
            td_loss = F.mse_loss(q_taken, targets)  # eq. 6, averaged over dimensions
        if not conservative:
            return td_loss, td_loss, None, q_taken, q_values
        conservative_loss = self.conservative_loss(q_values, action_bins, q_taken)
        return td_loss + self.eta * conservative_loss, td_loss, conservative_loss, q_taken, q_values  # eq. 8

    def _batch_losses(
        self, replay_data: Any, alpha: th.Tensor | None
    ) -> tuple[th.Tensor, th.Tensor, th.Tensor | None, th.Tensor, th.Tensor]:
        """``_losses``, compiled as ``compile_update`` says (eagerly from a failed compile on)."""
        if self._compile_update_now():
            if self._compiled_losses is None:
                self._compiled_losses = th.compile(self._losses, dynamic=False)
            try:
                return self._compiled_losses(replay_data, alpha)
            except Exception as error:  # no C++ compiler, an op inductor cannot lower: train eagerly
                warnings.warn(
                    f"compile_update: torch.compile failed ({type(error).__name__}: {error}); training eagerly",
                    stacklevel=2,
                )
                self.compile_update = False
        return self._losses(replay_data, alpha)

    def _compile_update_now(self) -> bool:
        if self.compile_update != "auto":
            return bool(self.compile_update)
        # the count first: the first 10k updates of the training step skip the checks of the network
        return (
            self._n_updates >= COMPILE_UPDATE_AFTER
            and self.q_net.bf16()
            and not any(block.dropout > 0 for block in self.q_net.blocks)
        )

    # --- acting (eq. 1) ---------------------------------------------------------------------------
    def predict(
        self,
        observation: np.ndarray | dict[str, np.ndarray],
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
        """Greedy autoregressive action; with probability ``exploration_rate`` (per env) a random one.

        Deterministic predictions never explore. With ``backup="soft"`` the non-random actions are sampled
        from the per-dimension ``softmax(Q / alpha)``.
        """
        if self.backup == "soft":
            self.policy.sampling_temperature = None if deterministic else self._alpha().item()
        if deterministic or self.exploration_rate <= 0:  # the hot path: no exploration bookkeeping
            return self.policy.predict(observation, state, episode_start, deterministic)
        vectorized = self.policy.is_vectorized_observation(observation)
        n_batch = 1
        if vectorized:
            first = observation[next(iter(observation.keys()))] if isinstance(observation, dict) else observation
            n_batch = first.shape[0]
        explore = np.random.rand(n_batch) < self.exploration_rate
        if explore.all():
            action = self._random_actions(n_batch)
        else:
            action, state = self.policy.predict(observation, state, episode_start, deterministic)
            action = action.reshape((n_batch, *self.action_space.shape))
            if explore.any():
                action[explore] = self._random_actions(int(explore.sum()))
        if not vectorized:
            action = action[0]
        return action, state

    def _random_actions(self, n: int) -> np.ndarray:
        """Uniformly random bins, returned as actions in the env's scale, shape (n, *action_shape)."""
        n_dims = int(np.prod(self.action_space.shape))
        bins = th.as_tensor(np.random.randint(0, self.n_bins, size=(n, n_dims)))
        scaled = bins_to_actions(bins, self.n_bins).numpy()
        return self.policy.unscale_action(scaled).reshape((n, *self.action_space.shape)).astype(self.action_space.dtype)

    def learn(
        self: SelfQTransformer,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 4,
        tb_log_name: str = "QTransformer",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfQTransformer:
        return super().learn(
            total_timesteps=total_timesteps,
            callback=callback,
            log_interval=log_interval,
            tb_log_name=tb_log_name,
            reset_num_timesteps=reset_num_timesteps,
            progress_bar=progress_bar,
        )

    @classmethod
    def load(
        cls, path, env=None, device="auto", custom_objects=None, print_system_info=False, force_reset=True, **kwargs
    ):
        """SB3's ``load``; a model saved before ``action_repeat`` existed keeps its behaviour (``action_repeat=1``)."""
        model = super().load(path, env, device, custom_objects, print_system_info, force_reset, **kwargs)
        if isinstance(path, io.IOBase):
            path.seek(0)
        with zipfile.ZipFile(open_path(path, "r", verbose=0, suffix="zip")) as archive:
            if "action_repeat" not in json.loads(archive.read("data")):
                model.action_repeat = 1
        return model

    def _excluded_save_params(self) -> list[str]:
        return [
            *super()._excluded_save_params(),
            *("q_net", "q_net_target", "_hold_left", "_held_action", "_repeated", "_compiled_losses"),
        ]

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        if self.ent_coef_optimizer is not None:
            return ["policy", "policy.optimizer", "ent_coef_optimizer"], ["log_ent_coef"]
        return ["policy", "policy.optimizer"], ["ent_coef_tensor"] if self.ent_coef_tensor is not None else []
