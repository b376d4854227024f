"""Q-Transformer (Chebotar et al., 2023) as an SB3 off-policy algorithm, following section 4.1 of
"Scalability and Noise Resilience in Q-Transformer" (equations 1-10)."""

import warnings
from typing import Any, ClassVar, TypeVar

import numpy as np
import torch as th
import torch.nn.functional as F
from gymnasium import spaces
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.noise import ActionNoise
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, PyTorchObs, Schedule
from stable_baselines3.common.utils import LinearSchedule

from sb3_qtransformer.qtransformer.action_repeat import RepeatedActions
from sb3_qtransformer.qtransformer.bins import actions_to_bins, bins_to_actions
from sb3_qtransformer.qtransformer.buffers import ReturnReplayBuffer
from sb3_qtransformer.qtransformer.policies import MlpPolicy, QTransformerNetwork, QTransformerPolicy, true_false_or

# compile_update="auto": eager updates before the loss is compiled. On a 2-core CPU the compile takes 3-30 s and,
# in bf16, saves about 3 ms per update at batch 256 (learn() 1.22x, docs/benchmarks.md), so it pays back within
# about 10k updates: runs of fewer updates (one per decision at the defaults, past learning_starts) never compile.
# In fp32 it measured no gain on CPU (0.89x-1.06x, docs/benchmarks.md), so "auto" compiles a bf16 body only.
COMPILE_UPDATE_AFTER = 10_000

SelfQTransformer = TypeVar("SelfQTransformer", bound="QTransformer")

TD_LOSSES = ("mse", "huber")


def check_rewards(rewards: np.ndarray) -> None:
    """Refuse a NaN or infinite reward before it reaches the replay buffer (it would make a NaN model)."""
    if not np.isfinite(rewards).all():
        raise ValueError(
            f"QTransformer: the environment returned a NaN or infinite reward ({rewards}); "
            "check the environment or reward wrapper (for example the noise parameters)"
        )


def state_value(q_values: th.Tensor) -> th.Tensor:
    """Value of choosing the next bin (eq. 9): min over the twin heads, then max over bins, (..., H, K) -> (...)."""
    return q_values.amin(dim=-2).amax(dim=-1)


def bellman_targets(
    next_dim_q_max: th.Tensor,
    next_state_q_max: th.Tensor,
    rewards: th.Tensor,
    dones: th.Tensor,
    discounts: th.Tensor | float,
) -> th.Tensor:
    """Per-dimension Bellman targets, eq. 9.

    :param next_dim_q_max: ``max_a Q(s, a^{1:i}, a^{i+1})`` for i = 1..N-1, shape (B, N-1)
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
    Bellman targets (eq. 6, 9) plus ``eta`` times the conservative term (eq. 7-8); the target network
    is an EMA of the online one (eq. 10). With a VecEnv of n envs it is the paper's DQT: n agents
    acting with the newest weights (eq. 11), feeding one learner.

    Where a default departs from the paper's seed code, it measured better (``docs/algorithm.md``).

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
    :param action_noise: SB3's action noise, added to the (epsilon-greedy) action in [-1, 1] at every step;
        the buffer keeps its bin
    :param replay_buffer_class: replay buffer class (``None``: chosen automatically)
    :param replay_buffer_kwargs: keyword arguments of the replay buffer
    :param optimize_memory_usage: memory efficient replay buffer (each next observation stored once; SB3's rule:
        needs ``replay_buffer_kwargs={"handle_timeout_termination": False}``), also with n-step returns
    :param n_steps: n-step returns when > 1 (:class:`.ReturnReplayBuffer`, SB3's ``NStepReplayBuffer`` computation)
    :param target_update_interval: update the target network every ``target_update_interval`` gradient steps
    :param exploration_fraction: fraction of training over which epsilon decays linearly (eq. 2)
    :param exploration_initial_eps: initial probability of a random action
    :param exploration_final_eps: final probability of a random action
    :param td_loss: "mse" (eq. 6) or "huber" (the seed code's)
    :param eta: weight of the conservative term (eq. 7-8); 0 (the default, as the paper's code online) skips it
    :param max_grad_norm: maximum gradient norm (``None``: no clipping)
    :param reward_scale: factor on every reward in the targets (keeps Q-values in a range the network fits)
    :param mc_return_bound: clamp the targets from below by the discounted return the data obtained
        (Q-Transformer's Monte-Carlo lower bound; valid for non-negative rewards, such as MetaWorld's)
    :param compile_update: ``torch.compile`` the loss (the forward, the targets, the TD and conservative terms)
        and its backward, one static graph for the batch size (3-30 s on CPU); the optimizer step and the target
        update stay eager. ``True``: from the first update; ``"auto"`` (default): after ``COMPILE_UPDATE_AFTER``
        eager updates, for networks whose body runs in bf16 (in fp32 the compile measured no gain) and without
        dropout (whose masks would be drawn inside the graph); ``False``: never. After a failed compile it warns
        and trains eagerly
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
        action_noise: ActionNoise | None = None,
        replay_buffer_class: type[ReplayBuffer] | None = None,
        replay_buffer_kwargs: dict[str, Any] | None = None,
        optimize_memory_usage: bool = False,
        n_steps: int = 3,
        target_update_interval: int = 10,
        exploration_fraction: float = 0.1,
        exploration_initial_eps: float = 1.0,
        exploration_final_eps: float = 0.05,
        td_loss: str = "huber",
        eta: float = 0.0,
        max_grad_norm: float | None = 20.0,
        reward_scale: float = 0.1,
        mc_return_bound: bool = False,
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
        if not reward_scale > 0:
            raise ValueError(f"reward_scale must be > 0, got {reward_scale}")
        if eta < 0:
            raise ValueError(f"eta must be >= 0, got {eta}")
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
        self.action_repeat = int(action_repeat)
        self._repeated: RepeatedActions | None = None  # rollout state of action_repeat, not saved
        self.target_update_interval = target_update_interval
        self.td_loss = td_loss
        self.eta = eta
        self.max_grad_norm = max_grad_norm
        self.reward_scale = reward_scale
        self.mc_return_bound = mc_return_bound
        self.compile_update = compile_update
        self._compiled_losses: Any = None  # torch.compile of _losses (compile_update), made at the first update
        # "epsilon" of the epsilon-greedy exploration
        self.exploration_rate = 0.0

        if _init_setup_model:
            self._setup_model()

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
        # n-step or Monte-Carlo returns: one buffer for both, which also supports optimize_memory_usage
        if self.replay_buffer_class is None and (self.n_steps > 1 or self.mc_return_bound):
            self.replay_buffer_class = ReturnReplayBuffer
        if self.replay_buffer_class is not None and issubclass(self.replay_buffer_class, ReturnReplayBuffer):
            own = {"n_steps": self.n_steps, "gamma": self.gamma, "mc_returns": self.mc_return_bound}
            self.replay_buffer_kwargs = {**own, **self.replay_buffer_kwargs}
        if self.mc_return_bound and not (self.replay_buffer_kwargs or {}).get("mc_returns", False):
            raise ValueError(
                "mc_return_bound=True needs the returns a ReturnReplayBuffer stores (mc_returns=True); got "
                f"replay_buffer_class={self.replay_buffer_class}, replay_buffer_kwargs={self.replay_buffer_kwargs}. "
                "Leave replay_buffer_class=None to get one."
            )
        with warnings.catch_warnings():  # our buffer above is set up with n_steps
            warnings.filterwarnings("ignore", message="`n_steps=.*` is ignored because a custom")
            super()._setup_model()
        self._create_aliases()
        self.exploration_schedule = LinearSchedule(
            self.exploration_initial_eps, self.exploration_final_eps, self.exploration_fraction
        )

    def _create_aliases(self) -> None:
        self.q_net = self.policy.q_net
        self.q_net_target = self.policy.q_net_target
        self.n_bins = self.policy.n_bins

    def _on_step(self) -> None:
        """Update the exploration rate (eq. 2); called after each env step in ``collect_rollouts``."""
        self.exploration_rate = self.exploration_schedule(self._current_progress_remaining)
        self.logger.record("rollout/exploration_rate", self.exploration_rate)

    # --- learning (eq. 6-10) -----------------------------------------------------------------------
    def train(self, gradient_steps: int, batch_size: int = 256) -> None:
        if self.replay_buffer is not None and self.replay_buffer.size() == 0:
            return  # with action_repeat and learning_starts < action_repeat, no decision is complete yet
        self.policy.set_training_mode(True)
        self._update_learning_rate(self.policy.optimizer)

        losses, td_losses, conservative_losses, q_means = [], [], [], []
        for _ in range(gradient_steps):
            replay_data = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)  # type: ignore[union-attr]
            loss, td_loss, conservative_loss, q_taken = self._batch_losses(replay_data)

            self.policy.optimizer.zero_grad()
            loss.backward()
            if self.max_grad_norm is not None:
                th.nn.utils.clip_grad_norm_(self.q_net.parameters(), self.max_grad_norm)
            self.policy.optimizer.step()
            self._n_updates += 1
            if self._n_updates % self.target_update_interval == 0:
                self._update_target()  # eq. 10

            losses.append(loss.detach())
            td_losses.append(td_loss.detach())
            q_means.append(q_taken.detach().mean())
            if conservative_loss is not None:
                conservative_losses.append(conservative_loss.detach())

        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/loss", th.stack(losses).mean().item())
        self.logger.record("train/td_loss", th.stack(td_losses).mean().item())
        if conservative_losses:  # only computed when in the loss (eta > 0)
            self.logger.record("train/conservative_loss", th.stack(conservative_losses).mean().item())
        self.logger.record("train/q_mean", th.stack(q_means).mean().item())

    def _losses(self, replay_data: Any) -> tuple[th.Tensor, th.Tensor, th.Tensor | None, th.Tensor]:
        """One batch's loss, in the order of the paper: the targets of eq. 9, the TD loss of eq. 6, the
        conservative term of eq. 7 and their sum, eq. 8. Returns the loss, the TD loss, the conservative loss
        (``None`` when ``eta`` is 0) and the dataset bins' Q-values (B, N, H)."""
        action_bins = actions_to_bins(replay_data.actions.flatten(1), self.n_bins)  # (B, N)
        conservative = self.eta > 0  # a term over all bins, with gradients
        q_taken, q_values = self.q_net.taken_and_all_q_values(
            replay_data.observations, action_bins, grad_all_bins=conservative
        )  # Q(s, a^{1:i}) of the dataset's bins (B, N, H), and of every bin (B, N, H, K)

        # eq. 9 (n-step: the discount is gamma**n, shorter at an episode's end)
        discounts = replay_data.discounts if replay_data.discounts is not None else self.gamma
        targets = self.compute_targets(
            q_values.detach(),
            replay_data.next_observations,
            replay_data.rewards * self.reward_scale,
            replay_data.dones,
            discounts,
        )  # (B, N)
        if self.mc_return_bound:
            # Q(s, a^{1:i}) >= Q(s, a) >= the return the data obtained (Q-Transformer's lower bound)
            targets = targets.maximum(replay_data.mc_returns * self.reward_scale)
        targets = targets.unsqueeze(2).expand_as(q_taken)  # every twin head fits the same target

        # eq. 6, averaged over dimensions and heads
        td_loss = F.smooth_l1_loss(q_taken, targets) if self.td_loss == "huber" else F.mse_loss(q_taken, targets)
        if not conservative:
            return td_loss, td_loss, None, q_taken
        # eq. 7: logsumexp over a dimension's bins minus the dataset bin's Q; eq. 8: the weighted sum
        conservative_loss = (th.logsumexp(q_values, dim=-1) - q_taken).mean()
        return td_loss + self.eta * conservative_loss, td_loss, conservative_loss, q_taken

    def compute_targets(
        self,
        same_step_q: th.Tensor,
        next_observations: PyTorchObs,
        rewards: th.Tensor,
        dones: th.Tensor,
        discounts: th.Tensor | float,
    ) -> th.Tensor:
        """Targets of eq. 9, min over the twin Q-heads, shape (B, N).

        :param same_step_q: Q-values (B, N, H, K) of every bin given the dataset's previous dimensions (the
            online network's, detached): dimension i < N is bootstrapped from dimension i+1 of the same step,
            with no target lag between dimensions
        :param next_observations: s'; dimension N bootstraps from the target network's first dimension there
        """
        with th.no_grad():
            next_dim_q_max = state_value(same_step_q[:, 1:])  # (B, N-1)
            q_next_state = self.q_net_target.first_dim_q_values(next_observations)  # (B, H, K): state token only
            next_state_q_max = state_value(q_next_state).unsqueeze(1)  # (B, 1)
            return bellman_targets(next_dim_q_max, next_state_q_max, rewards, dones, discounts)

    @th.no_grad()
    def _update_target(self) -> None:
        """Eq. 10, theta' <- (1 - tau) theta' + tau theta, as one fused op over all tensors (SB3's
        ``polyak_update`` loops over them in Python: 3.5x the time)."""
        th._foreach_lerp_(list(self.q_net_target.parameters()), list(self.q_net.parameters()), self.tau)

    def _batch_losses(self, replay_data: Any) -> tuple[th.Tensor, th.Tensor, th.Tensor | None, th.Tensor]:
        """``_losses``, compiled as ``compile_update`` says (eagerly from a failed compile on)."""
        if self._compile_update_now():
            if self._compiled_losses is None:
                self._compiled_losses = th.compile(self._losses, dynamic=False)
            try:
                return self._compiled_losses(replay_data)
            except Exception as error:  # no C++ compiler, an op inductor cannot lower: train eagerly
                warnings.warn(
                    f"compile_update: torch.compile failed ({type(error).__name__}: {error}); training eagerly",
                    stacklevel=2,
                )
                self.compile_update = False
        return self._losses(replay_data)

    def _compile_update_now(self) -> bool:
        if self.compile_update != "auto":
            return bool(self.compile_update)
        # the count first: the first 10k updates of the training step skip the checks of the network
        return (
            self._n_updates >= COMPILE_UPDATE_AFTER
            and self.q_net.bf16()
            and not any(block.dropout > 0 for block in self.q_net.blocks)
        )

    # --- collecting experience (eq. 3-4), with action_repeat ------------------------------------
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

    def _sample_action(self, learning_starts: int, action_noise=None, n_envs: int = 1) -> tuple[np.ndarray, np.ndarray]:
        """SB3's, with ``action_repeat``: envs in the middle of a decision play its action again."""
        if self.action_repeat == 1:
            return super()._sample_action(learning_starts, action_noise, n_envs)
        repeated = self._repeated_actions(n_envs)
        choosing = repeated.choosing
        if not choosing.any():  # the common case: no forward pass
            assert repeated.action is not None and repeated.buffer_action is not None
            return repeated.action.copy(), repeated.buffer_action.copy()
        action, buffer_action = super()._sample_action(learning_starts, action_noise, n_envs)
        if not choosing.all():
            assert repeated.action is not None and repeated.buffer_action is not None
            action[~choosing], buffer_action[~choosing] = repeated.action[~choosing], repeated.buffer_action[~choosing]
        repeated.action, repeated.buffer_action = action.copy(), buffer_action.copy()
        return action, buffer_action

    def _repeated_actions(self, n_envs: int) -> RepeatedActions:
        if self._repeated is None or len(self._repeated.steps) != n_envs:
            self._repeated = RepeatedActions(self.replay_buffer, self.action_repeat, n_envs)  # type: ignore[arg-type]
        return self._repeated

    # --- acting (eq. 1-2) ---------------------------------------------------------------------------
    def predict(
        self,
        observation: np.ndarray | dict[str, np.ndarray],
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
        """Greedy autoregressive action (eq. 1); with probability ``exploration_rate`` (per env) a random one
        (eq. 2). Deterministic predictions never explore."""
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
        scaled = bins_to_actions(bins, self.n_bins).numpy().reshape((n, *self.action_space.shape))
        return self.policy.unscale_action(scaled).astype(self.action_space.dtype)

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

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "q_net", "q_net_target", "_repeated", "_compiled_losses"]

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        return ["policy", "policy.optimizer"], []
