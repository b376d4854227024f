"""Learning diagnostics of one QTransformer run: Q-value scale against the rewards, TD error, and the
greedy action's spread over bins, next to a short deterministic evaluation.

Every ``--every`` env steps it prints: eval reward and success (``--episodes`` episodes), ``train/q_mean``
and ``train/td_loss``, the mean reward the agent collected so far and over the last ``--every`` steps,
and how many distinct greedy bins each action dimension takes over the last 500 visited states
(1 everywhere = the greedy policy ignores the state), the fraction of those greedy bins at either end of
the range, and the greedy first-dimension Q-value there (against ``q_mean``, the dataset bins' Q) with
its spread over bins (max - min: the scale of the action gap the argmax has to resolve).

    python benchmarks/diagnose.py --task reach-v3 --steps 20000 --seed 0 --name default
    python benchmarks/diagnose.py --task reach-v3 --steps 20000 --kwargs '{"eta": 0.1}' --name eta01
    python benchmarks/diagnose.py --kwargs '{"policy_kwargs": {"bin_basis": null}}' --name per-bin
    python benchmarks/diagnose.py --action-noise 0.1 --name gauss01   # TD3-style noise on top of epsilon
    python benchmarks/diagnose.py --task hammer-v3 --protocol paper-small --steps 200000 --every 10000

With ``--protocol``, the env and hyperparameters are the protocol's and ``--steps`` / ``--every`` count its x-axis
(raw env steps of one agent). Each line then also gives ``q_data``, the mean Q-value of the dataset's actions over
the last 2,000 stored decisions, and ``mc_return``, the discounted return the data obtained from those states to the
end of their episode (both in the learner's reward scale; an episode cut by the time limit counts as ended, so
``mc_return`` is a lower bound there): ``q_data`` far above ``mc_return`` is overestimation.

With ``--run DIR``, it trains nothing: it reads a run folder's last checkpoint (``model.zip``) and replay buffer
(``replay.npz``) and prints what the data holds, every 10k env steps (the episodes' mean and best return), and for
three sets of stored episodes (the 10 best, 10 around the median, the last 10) the Q-value of the stored actions
and of the greedy ones against the discounted return the data obtained, at every step and at the episodes' first
steps, and how far the greedy bins lie from the stored ones (mean over dimensions, in bins):

    python benchmarks/diagnose.py --run benchmarks/results/four_tasks/runs/algo-qtransformer__task-hammer-v3/seed0
"""

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch as th
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.noise import NormalActionNoise

from sb3_qtransformer import QTransformer
from sb3_qtransformer.agents import make_agents
from sb3_qtransformer.protocols import get_protocol
from sb3_qtransformer.qtransformer.bins import actions_to_bins
from sb3_qtransformer.qtransformer.buffers import load_replay


class Diagnostics(BaseCallback):
    def __init__(self, eval_env, every: int, episodes: int, name: str, x_per_timestep: float = 1.0):
        super().__init__()
        self.eval_env, self.every, self.episodes, self.name = eval_env, every, episodes, name
        self.x_per_timestep = x_per_timestep
        self.start = time.perf_counter()

    def _on_step(self) -> bool:
        if self.num_timesteps % self.every:
            return True
        successes: list[float] = []

        def record(locals_: dict, _globals: dict) -> None:
            if locals_["dones"][0]:
                successes.append(float(locals_["infos"][0].get("is_success", 0.0)))

        reward, _ = evaluate_policy(self.model, self.eval_env, self.episodes, callback=record)
        logged = self.model.logger.name_to_value
        buffer = self.model.replay_buffer
        seen = buffer.rewards[: self.num_timesteps, 0]
        recent = th.as_tensor(buffer.observations[max(0, self.num_timesteps - 500) : self.num_timesteps, 0]).float()
        bins = self.model.q_net.greedy_bins(recent)
        spread = [len(np.unique(bins[:, dim].numpy())) for dim in range(bins.shape[1])]
        edge = ((bins == 0) | (bins == self.model.n_bins - 1)).float().mean(dim=0)  # saturated greedy dims
        with th.no_grad():
            q_first = self.model.q_net.first_dim_q_values(recent).amin(dim=1)  # (500, K)
            q_greedy = q_first.amax(dim=1).mean()
            q_spread = (q_first.amax(dim=1) - q_first.amin(dim=1)).mean()  # the action gap's scale
        q_data, mc_return = self.data_q_and_returns(2_000)
        print(
            f"{self.name} t={self.num_timesteps * self.x_per_timestep:.0f} eval_reward={reward:.0f} "
            f"success={np.mean(successes):.2f} "
            f"q_mean={logged.get('train/q_mean', 0.0):.1f} td_loss={logged.get('train/td_loss', 0.0):.2f} "
            f"reward_so_far={seen.mean():.2f} recent_reward={seen[-self.every :].mean():.2f} "
            f"greedy_bins_per_dim={spread} greedy_at_edge={[round(float(e), 2) for e in edge]} "
            f"q_greedy_dim1={float(q_greedy):.1f} q_spread_dim1={float(q_spread):.2f} "
            f"q_data={q_data:.1f} mc_return={mc_return:.1f} {time.perf_counter() - self.start:.0f}s",
            flush=True,
        )
        return True

    def data_q_and_returns(self, window: int) -> tuple[float, float]:
        """Mean Q of the stored actions over the last ``window`` decisions, and the discounted return from each
        of those states to its episode's end, both in the learner's reward scale."""
        model, buffer = self.model, self.model.replay_buffer
        start = max(0, buffer.size() - window)
        returns, ends = discounted_returns(model, start, buffer.size())
        complete = np.flatnonzero(ends)  # states after the last episode end have no complete return yet
        if not len(complete):
            return float("nan"), float("nan")
        rows = np.arange(start, start + complete[-1] + 1)
        return float(q_of_actions(model, rows)[0].mean()), float(returns[: len(rows)].mean())


def discounted_returns(model: QTransformer, start: int, end: int) -> tuple[np.ndarray, np.ndarray]:
    """The discounted return from each stored decision in ``[start, end)`` of env 0 to its episode's end (a time
    limit counts as an end), in the learner's reward scale, and where the episodes end."""
    buffer = model.replay_buffer
    rewards = buffer.rewards[start:end, 0] * model.reward_scale
    ends = np.logical_or(buffer.dones[start:end, 0], buffer.timeouts[start:end, 0])
    returns, running = np.zeros_like(rewards), 0.0
    for index in range(len(rewards) - 1, -1, -1):
        running = rewards[index] + model.gamma * running * (1.0 - float(ends[index]))
        returns[index] = running
    return returns, ends


def q_of_actions(model: QTransformer, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """At the stored states ``rows`` of env 0: Q (min over heads, last dimension) of the stored actions and of
    the greedy ones, and the mean distance in bins between the two over action dimensions."""
    buffer = model.replay_buffer
    obs = th.as_tensor(buffer.observations[rows, 0]).float()
    stored = actions_to_bins(th.as_tensor(buffer.actions[rows, 0]).float(), model.n_bins)
    with th.no_grad():
        greedy = model.q_net.greedy_bins(obs)
        q_stored = model.q_net.taken_and_all_q_values(obs, stored)[0][:, -1].amin(dim=-1)
        q_greedy = model.q_net.taken_and_all_q_values(obs, greedy)[0][:, -1].amin(dim=-1)
    distance = (greedy - stored).abs().float().mean(dim=1)
    return q_stored.numpy(), q_greedy.numpy(), distance.numpy()


def inspect_run(run: Path, per: int = 10_000) -> None:
    """What a run's replay buffer holds and how its last Q-function values it (``--run``, module docstring)."""
    config = json.loads((run / "config.json").read_text())["config"]
    protocol = get_protocol(config["protocol"])
    model = QTransformer.load(run / "model.zip", device="cpu")
    if not load_replay(model.replay_buffer, run / "replay.npz", model.num_timesteps):
        raise SystemExit(f"{run}: replay.npz is not from the checkpoint's step {model.num_timesteps}")
    returns, ends = discounted_returns(model, 0, model.replay_buffer.size())
    last_rows = np.flatnonzero(ends)
    first_rows = np.r_[0, last_rows[:-1] + 1]
    episode_return = np.array([returns[first] for first in first_rows])  # discounted, from the first state
    x_per_decision = protocol.x_per_timestep(1)
    print(f"{run}: {config['task']}, {len(first_rows)} stored episodes, checkpoint at {model.num_timesteps} decisions")
    per_episodes = max(1, round(per / x_per_decision / np.mean(last_rows - first_rows + 1)))
    for k in range(0, len(first_rows), per_episodes):
        chunk = episode_return[k : k + per_episodes]
        print(f"  from {first_rows[k] * x_per_decision / 1000:5.0f}k env steps: "
              f"episode return mean {chunk.mean():6.1f}, best {chunk.max():6.1f}")  # fmt: skip
    order = np.argsort(-episode_return)
    middle = len(order) // 2
    sets = {"best 10": order[:10], "median 10": order[middle - 5 : middle + 5], "last 10": np.arange(len(order))[-10:]}
    for name, episodes in sets.items():
        every = np.concatenate([np.arange(first_rows[e], last_rows[e] + 1) for e in episodes])
        for where, rows in (("every step", every), ("first steps", first_rows[episodes])):
            q_stored, q_greedy, distance = q_of_actions(model, rows)
            print(f"  {name:9s} {where:11s}: Q(stored) {q_stored.mean():6.1f}  Q(greedy) {q_greedy.mean():6.1f}  "
                  f"return {returns[rows].mean():6.1f}  greedy - stored: {distance.mean():5.1f} bins")  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", default="reach-v3")
    parser.add_argument("--steps", type=int, default=20_000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--every", type=int, default=2_500)
    parser.add_argument("--episodes", type=int, default=5)
    parser.add_argument("--kwargs", default="{}", help="QTransformer kwargs as JSON")
    parser.add_argument("--action-noise", type=float, default=0.0, help="sigma of Gaussian action noise (0: none)")
    parser.add_argument("--name", default="run")
    parser.add_argument("--protocol", default=None, help="a training protocol (sb3_qtransformer.protocols)")
    parser.add_argument("--run", type=Path, default=None, help="inspect this run folder's checkpoint; train nothing")
    args = parser.parse_args()
    th.set_num_threads(1)
    if args.run is not None:
        inspect_run(args.run)
        return
    protocol = get_protocol(args.protocol or "default")
    env_kwargs = protocol.env_kwargs()
    env = make_agents(args.task, 1, seed=args.seed, env_kwargs=env_kwargs)
    eval_env = make_agents(args.task, 1, seed=10_000 + args.seed, env_kwargs=env_kwargs)
    kwargs = {**protocol.algo_kwargs(1), **json.loads(args.kwargs)}
    if args.action_noise > 0:
        dims = env.action_space.shape[0]
        kwargs["action_noise"] = NormalActionNoise(np.zeros(dims), args.action_noise * np.ones(dims))
    model = QTransformer("MlpPolicy", env, seed=args.seed, **kwargs)
    diagnostics = Diagnostics(
        eval_env, protocol.sb3_timesteps(args.every, 1), args.episodes, args.name, protocol.x_per_timestep(1)
    )
    model.learn(protocol.sb3_timesteps(args.steps, 1), callback=diagnostics)


if __name__ == "__main__":
    main()
