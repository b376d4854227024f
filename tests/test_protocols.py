"""The paper's protocol: episode length, action repeat, last-step success, step counting, batch and LR."""

import dataclasses

import gymnasium as gym
import numpy as np
import pandas as pd
import pytest

from sb3_qtransformer import QTransformer
from sb3_qtransformer.agents import make_agents
from sb3_qtransformer.protocols import PROTOCOLS, get_protocol
from sb3_qtransformer.training import RunConfig, train_run
from sb3_qtransformer.wrappers import EpisodeSuccess
from tests.conftest import SMALL_POLICY, ConstantReward

PAPER = get_protocol("paper")


def test_paper_episode_is_100_decisions_of_2_raw_steps():
    env = gym.make("MetaWorld/door-unlock-v3", **PAPER.env_kwargs())
    env.reset(seed=0)
    for decision in range(1, 201):  # noqa: B007 (checked after the loop)
        *_, terminated, truncated, info = env.step(np.zeros(4))
        if terminated or truncated:
            break
    assert decision == 100 and truncated and "is_success" in info
    assert env.unwrapped.curr_path_length == 200
    env.close()
    agents = make_agents("door-unlock-v3", 1, seed=0, env_kwargs=PAPER.env_kwargs())  # the same through SB3
    agents.reset()
    dones = [agents.step(np.zeros((1, 4)))[2][0] for _ in range(100)]
    assert dones[-1] and not any(dones[:-1])
    agents.close()


def test_action_repeat_sums_the_raw_rewards():
    repeated = gym.make("MetaWorld/reach-v3", seed=0, **PAPER.env_kwargs())
    plain = gym.make("MetaWorld/reach-v3", seed=0, episode_steps=200)
    repeated.reset(seed=3)
    plain.reset(seed=3)
    action = np.full(4, 0.3)
    _, reward, *_ = repeated.step(action)
    raw = [plain.step(action)[1] for _ in range(2)]
    assert reward == pytest.approx(sum(raw))


@pytest.mark.parametrize(("rule", "expected"), [("any", True), ("last", False)])
def test_success_rule(rule, expected):
    env = EpisodeSuccess(ConstantReward(success_at=1, length=3), success=rule)
    env.reset()
    infos = [env.step(np.zeros(1))[-1] for _ in range(3)]
    assert "is_success" not in infos[0] and infos[-1]["is_success"] is expected


def test_bad_success_rule_and_repeat():
    with pytest.raises(ValueError, match="any"):
        EpisodeSuccess(ConstantReward(success_at=1, length=3), success="first")
    with pytest.raises(ValueError, match="action_repeat"):
        gym.make("MetaWorld/reach-v3", action_repeat=0)


@pytest.mark.parametrize("n_agents", [1, 4, 7, 11])
def test_paper_budget_batch_and_lr_per_agent_count(n_agents):
    assert PAPER.sb3_timesteps(200_000, n_agents) == 100_000 * n_agents  # decisions of all agents
    assert PAPER.x_per_timestep(n_agents) * PAPER.sb3_timesteps(200_000, n_agents) == 200_000
    kwargs = PAPER.algo_kwargs(n_agents)
    assert kwargs["batch_size"] == 512 * n_agents
    assert kwargs["learning_starts"] == 2000 * n_agents
    assert kwargs["learning_rate"] == pytest.approx(3e-4)  # not divided by n (the seed code's choice)
    assert kwargs["train_freq"] == 1 and kwargs["gradient_steps"] == 1  # one update per decision of each agent
    # user hyperparameters go on top, and per-agent quantities stay per agent
    kwargs = PAPER.algo_kwargs(n_agents, {"batch_size": 64, "learning_rate": 1e-3, "gamma": 0.9})
    assert kwargs["batch_size"] == 64 * n_agents and kwargs["gamma"] == 0.9
    assert kwargs["learning_rate"] == pytest.approx(1e-3)
    assert kwargs["reward_scale"] == 0.5 and PAPER.algo_kwargs(n_agents, {"reward_scale": 1.0})["reward_scale"] == 1.0
    # the seed code's division by n, as a protocol option
    divided = dataclasses.replace(PAPER, lr_divided_by_agents=True)
    assert divided.algo_kwargs(n_agents)["learning_rate"] == pytest.approx(3e-4 / n_agents)
    assert divided.algo_kwargs(n_agents, {"learning_rate": 1e-3})["learning_rate"] == pytest.approx(1e-3 / n_agents)


def test_default_protocol_changes_nothing():
    default = get_protocol("default")
    assert default.algo_kwargs(4) == {} and default.env_kwargs() == {"action_repeat": 1, "success": "any"}
    assert default.sb3_timesteps(20_000, 4) == 20_000 and default.x_per_timestep(4) == 1.0


def test_unknown_protocol_lists_the_known_ones():
    with pytest.raises(ValueError, match="paper"):
        get_protocol("papers")
    with pytest.raises(ValueError, match="default"):
        RunConfig(protocol="seed-code")
    assert set(PROTOCOLS) == {"default", "paper", "paper-small", "repeat2"}


def test_paper_small_is_the_paper_protocol_with_the_small_network():
    small = {"batch_size": 256, "policy_kwargs": {"d_model": 64, "n_layers": 1, "n_heads": 2, "dropout": 0.0}}
    for n_agents in (1, 4):
        assert get_protocol("paper-small").algo_kwargs(n_agents) == PAPER.algo_kwargs(n_agents, small)
    assert get_protocol("paper-small").env_kwargs() == PAPER.env_kwargs()


def test_repeat2_holds_each_action_2_raw_steps_of_a_500_step_episode():
    repeat2 = get_protocol("repeat2")
    assert repeat2.env_kwargs() == {"action_repeat": 2, "success": "any"}
    agents = make_agents("reach-v3", 1, seed=0, env_kwargs=repeat2.env_kwargs())
    agents.reset()
    dones = [agents.step(np.zeros((1, 4)))[2][0] for _ in range(250)]  # 250 decisions = 500 raw steps
    assert dones[-1] and not any(dones[:-1])
    agents.close()
    # budgets in raw env steps of one agent; 2 updates per decision = one per raw step; the rest QTransformer's
    assert repeat2.sb3_timesteps(20_000, 1) == 10_000 and repeat2.sb3_timesteps(20_000, 4) == 40_000
    assert repeat2.x_per_timestep(1) == 2.0
    # the env repeats, so QTransformer must not repeat again (unless asked to)
    # (and it keeps the reward scale it was measured with; the defaults' is 0.1)
    assert repeat2.algo_kwargs(4) == {"action_repeat": 1, "gradient_steps": 2, "reward_scale": 1.0}
    asked = {"gradient_steps": 1, "action_repeat": 3, "reward_scale": 0.1}
    assert repeat2.algo_kwargs(1, asked) == asked
    assert PAPER.algo_kwargs(1)["action_repeat"] == 1


def test_the_defaults_repeat_stores_what_repeat2s_env_repeat_stores():
    """Before learning starts (same seed, 2 env steps per decision), both buffers hold the same decisions."""
    decisions = 300  # more than one 250-decision episode, all random
    inside = QTransformer(
        "MlpPolicy", make_agents("reach-v3", 1, seed=0), seed=0, buffer_size=decisions, learning_starts=2 * decisions
    )
    inside.learn(2 * decisions)
    repeat2 = get_protocol("repeat2")
    env = make_agents("reach-v3", 1, seed=0, env_kwargs=repeat2.env_kwargs())
    in_env = QTransformer(
        "MlpPolicy", env, seed=0, buffer_size=decisions, learning_starts=decisions, **repeat2.algo_kwargs(1)
    )
    in_env.learn(decisions)
    assert inside.replay_buffer.size() == in_env.replay_buffer.size() == decisions
    for name in ("observations", "next_observations", "actions", "rewards", "dones", "timeouts"):
        inside_rows, in_env_rows = getattr(inside.replay_buffer, name), getattr(in_env.replay_buffer, name)
        np.testing.assert_allclose(inside_rows, in_env_rows, rtol=1e-6, err_msg=name)  # rewards: float sums


def test_paper_protocol_builds_the_paper_network():
    env = make_agents("reach-v3", 1, seed=0, env_kwargs=PAPER.env_kwargs())
    model = QTransformer("MlpPolicy", env, **PAPER.algo_kwargs(1))
    net = model.q_net
    assert len(net.blocks) == 2 and net.blocks[0].attn.n_heads == 8 and net.position_embedding.shape[1] == 128
    assert model.gamma == 0.98 and model.n_steps == 3 and model.td_loss == "huber" and model.eta == 0.0
    assert model.reward_scale == 0.5 and model.target_update_interval == 10 and model.max_grad_norm == 20.0
    assert model.policy.optimizer.defaults["eps"] == 1e-5 and model.policy.optimizer.defaults["weight_decay"] == 1e-6
    env.close()


def test_paper_run_counts_per_agent_env_steps(tmp_path):
    config = RunConfig(
        task="reach-v3",
        protocol="paper",
        agents=4,
        timesteps=400,  # raw env steps of each agent: 200 decisions each, 800 SB3 timesteps in all
        eval_freq=200,
        eval_episodes=1,
        hyperparams={"learning_starts": 50, "batch_size": 8, "policy_kwargs": SMALL_POLICY},
    )
    summary = train_run(config, tmp_path / "run")
    evals = pd.read_csv(tmp_path / "run" / "eval.csv")
    assert evals["step"].tolist() == [200, 400] and evals["timesteps"].tolist() == [400, 800]
    assert summary["steps"] == 400 and summary["timesteps"] == 800 and summary["protocol"] == "paper"
    model = QTransformer.load(tmp_path / "run" / "model.zip")
    assert model.batch_size == 32 and model.learning_starts == 200 and model.n_envs == 4


@pytest.mark.parametrize("schedule_timesteps, final_multiplier", [(None, 0.0), (1200, 2 / 3)])
def test_schedule_timesteps_count_per_agent_env_steps(tmp_path, schedule_timesteps, final_multiplier):
    """400 env steps of a linear schedule laid out for 1,200 end at 2/3 of the base rate, not at 0."""
    config = RunConfig(
        task="reach-v3",
        protocol="paper",
        agents=2,
        lr_schedule="linear",
        timesteps=400,
        schedule_timesteps=schedule_timesteps,
        eval_freq=400,
        eval_episodes=1,
        hyperparams={"learning_starts": 50, "batch_size": 8, "policy_kwargs": SMALL_POLICY},
    )
    train_run(config, tmp_path / "run")
    model = QTransformer.load(tmp_path / "run" / "model.zip")
    base = PAPER.algo_kwargs(2)["learning_rate"]  # the protocol's base rate for 2 agents
    assert model.policy.optimizer.param_groups[0]["lr"] == pytest.approx(base * final_multiplier, abs=base * 0.02)


def test_schedule_timesteps_shorter_than_the_run_are_refused():
    with pytest.raises(ValueError, match="schedule_timesteps"):
        RunConfig(timesteps=1000, schedule_timesteps=500)
