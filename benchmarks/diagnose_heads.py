"""How alike a trained QTransformer's action dimensions are: along its own deterministic episodes, at each step,
the cosine between the body's outputs at consecutive positions (after the final layer norm, centred: what the
Q-head reads), the correlation of consecutive dimensions' Q-curves over the bins (min over the twin heads,
given the greedy prefix), and the fraction of steps whose action dims all lie within 0.1 of each other.

With a head shared by all positions (the default), parallel outputs give every dimension nearly the same
Q-curve, and so similar greedy actions; ``per_dim_heads=True`` gives each dimension its own head.

    python benchmarks/diagnose_heads.py \
        benchmarks/results/learning_door_unlock_same_host/qtransformer-rerun_seed{0,5}.zip
    python benchmarks/diagnose_heads.py --untrained 0 1      # fresh networks, for comparison
"""

import argparse
from pathlib import Path

import numpy as np
import torch as th

from sb3_qtransformer import QTransformer
from sb3_qtransformer.envs import make_metaworld_env
from sb3_qtransformer.qtransformer.policies import actions_to_bins


def step_stats(model: QTransformer, obs: np.ndarray, action: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Cosines of consecutive positions' centred head inputs, and correlations of consecutive Q-curves, (N-1,) each."""
    net = model.q_net
    with th.no_grad():
        obs_tensor = model.policy.obs_to_tensor(obs)[0]
        bins = actions_to_bins(th.as_tensor(model.policy.scale_action(action))[None], net.n_bins)  # (1, N)
        body = net._teacher_forced_hidden(obs_tensor, bins)  # (1, N, D), one forward pass for both figures
        q_curves = net.q_head(body).amin(dim=2)[0].numpy()  # (N, K)
        hidden = net.ln_final(body.float())[0]  # (N, D): what the head reads
        hidden = th.nn.functional.normalize(hidden - hidden.mean(dim=-1, keepdim=True), dim=-1)
    cosines = (hidden[:-1] * hidden[1:]).sum(dim=-1).numpy()
    correlations = np.array([np.corrcoef(q_curves[i], q_curves[i + 1])[0, 1] for i in range(len(q_curves) - 1)])
    return cosines, correlations


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("models", type=Path, nargs="*", help="ALGO_seedS.zip of learning.py")
    parser.add_argument("--untrained", type=int, nargs="*", default=[], help="also fresh networks of these seeds")
    parser.add_argument("--task", default="door-unlock-v3")
    parser.add_argument("--episodes", type=int, default=4)
    parser.add_argument("--steps", type=int, default=120, help="steps per episode")
    args = parser.parse_args()
    th.set_num_threads(1)
    runs = [(str(path), int(path.stem.rsplit("_seed", 1)[1])) for path in args.models]
    runs += [(f"untrained seed {seed}", seed) for seed in args.untrained]
    for name, seed in runs:
        env = make_metaworld_env(args.task, seed=seed)
        if name.startswith("untrained"):
            model = QTransformer("MlpPolicy", env, seed=seed, device="cpu")
        else:
            model = QTransformer.load(name, device="cpu")
        cosines, correlations, alike = [], [], []
        for reset_seed in range(1000, 1000 + args.episodes):
            obs, _ = env.reset(seed=reset_seed)
            for _ in range(args.steps):
                action, _ = model.predict(obs, deterministic=True)
                cosine, correlation = step_stats(model, obs, action)
                cosines.append(cosine)
                correlations.append(correlation)
                alike.append(np.ptp(action) < 0.1)
                obs, *_ = env.step(action)
        env.close()
        alike_steps = np.array(alike)
        cos, corr = np.array(cosines), np.array(correlations)
        print(
            f"{name} (per_dim_heads={model.q_net.per_dim_heads}): action dims alike at {alike_steps.mean():.2f} of "
            f"{len(alike)} steps; head-input cosine of consecutive positions {np.round(cos.mean(0), 3)}; "
            f"Q-curve correlation of consecutive dims {np.round(corr.mean(0), 2)} "
            f"(alike steps {np.round(corr[alike_steps].mean(0), 2) if alike_steps.any() else 'none'})"
        )


if __name__ == "__main__":
    main()
