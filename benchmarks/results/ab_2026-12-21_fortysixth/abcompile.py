"""A/B in one process: the defaults' eager update against the same update with its loss (forward, targets,
Huber) compiled by ``torch.compile``, the backward and the Adam step as before.

    python abcompile.py BATCH UPDATES_PER_ROUND ROUNDS [MODE]   # MODE: torch.compile's mode (default: None)
"""

import statistics
import sys
import time

import torch as th
import torch.nn.functional as F

from sb3_qtransformer import QTransformer
from sb3_qtransformer.envs import make_agents
from sb3_qtransformer.qtransformer.policies import actions_to_bins

th.set_num_threads(1)
batch, updates, rounds = int(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3])
mode = sys.argv[4] if len(sys.argv) > 4 else None
model = QTransformer("MlpPolicy", make_agents("door-unlock-v3", 1, seed=0), seed=0, learning_starts=0)
model.learn(1000)
q_net = model.q_net


def loss_fn(obs, action_bins, next_obs, rewards, dones, discounts):
    q_taken, q_values = q_net.taken_and_all_q_values(obs, action_bins)  # (B, N, H), (B, N, H, K)
    targets = model.compute_targets(
        obs, action_bins, next_obs, rewards * model.reward_scale, dones, discounts, same_step_q=q_values.detach()
    )  # (B, N)
    return F.smooth_l1_loss(q_taken, targets.unsqueeze(2).expand_as(q_taken))


compiled_loss = th.compile(loss_fn, dynamic=False, mode=mode)


def compiled_train(steps: int) -> None:
    """``QTransformer.train`` for the defaults, with the compiled loss."""
    model.policy.set_training_mode(True)
    losses = []
    for _ in range(steps):
        data = model.replay_buffer.sample(batch)
        bins = actions_to_bins(data.actions.flatten(1), model.n_bins)
        loss = compiled_loss(data.observations, bins, data.next_observations, data.rewards, data.dones, data.discounts)
        model.policy.optimizer.zero_grad()
        loss.backward()
        th.nn.utils.clip_grad_norm_(q_net.parameters(), model.max_grad_norm)
        model.policy.optimizer.step()
        model._n_updates += 1
        if model._n_updates % model.target_update_interval == 0:
            model._update_target()
        losses.append(loss.detach())
    th.stack(losses).mean().item()


start = time.perf_counter()
compiled_train(3)
print(f"compile {time.perf_counter() - start:.1f} s")
model.train(3, batch)
times: dict[str, list[float]] = {"eager": [], "compiled": []}
for _ in range(rounds):
    for name, run in (("eager", lambda: model.train(updates, batch)), ("compiled", lambda: compiled_train(updates))):
        start = time.perf_counter()
        run()
        times[name].append((time.perf_counter() - start) / updates * 1e3)
for name, values in times.items():
    print(name, " ".join(f"{x:.1f}" for x in values), f"median {statistics.median(values):.1f}")
print("ratio eager/compiled per round", " ".join(f"{a / b:.2f}" for a, b in zip(*times.values(), strict=True)))
