import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from sb3_qtransformer import QTransformer
from sb3_qtransformer.agents import make_agents
from sb3_qtransformer.cli import main
from sb3_qtransformer.protocols import get_protocol
from sb3_qtransformer.qtransformer.buffers import load_replay
from sb3_qtransformer.training import save_checkpoint
from tests.conftest import SMALL_POLICY

TINY = [
    "--eval-episodes",
    "1",
    "--no-progress",
    "--hyperparams",
    "learning_starts=100",
    "batch_size=32",
    "policy_kwargs={n_bins: 16, d_model: 16, n_heads: 2, net_arch: [32]}",
]


def test_train_end_to_end_then_resume(tmp_path, capsys):
    out = tmp_path / "run"
    args = ["train", "--task", "door-unlock-v3", "--timesteps", "300", "--eval-freq", "150", "--out", str(out)]
    assert main(args + TINY) == 0
    line = capsys.readouterr().out.strip().splitlines()[-1]
    assert line.startswith("door-unlock-v3 | 1 agent(s) | 300 steps") and "final success rate" in line
    evals = pd.read_csv(out / "eval.csv")
    assert evals["step"].tolist() == [150, 300]
    assert set(evals.columns) >= {"step", "mean_reward", "success_rate"}
    assert evals["success_rate"].between(0, 1).all()
    config = json.loads((out / "config.json").read_text())
    assert config["config"]["task"] == "door-unlock-v3" and "torch" in config["versions"]
    assert config["versions"]["mujoco"] != "not installed" and config["versions"]["cpu"]  # runs differ across hosts
    assert config["versions"]["cpu_bf16"] in ("true", "false")
    head = subprocess.run(
        ["git", "rev-parse", "--short=12", "HEAD"], capture_output=True, text=True, cwd=Path(__file__).parent
    )
    if head.returncode == 0 and "site-packages" not in Path(sys.modules["sb3_qtransformer"].__file__).parts:
        assert config["versions"]["commit"].startswith(head.stdout.strip())  # the code that ran, from its checkout
    assert QTransformer.load(out / "model.zip").num_timesteps == 300

    # a finished run is left alone
    mtime = (out / "model.zip").stat().st_mtime
    assert main(args + TINY) == 0
    assert (out / "model.zip").stat().st_mtime == mtime

    # an interrupted run goes on from its checkpoint, with the replay buffer it had (150 decisions: repeat 2)
    assert (out / "replay.npz").exists()
    (out / "summary.json").unlink()
    args[args.index("300")] = "450"
    assert main(args + TINY) == 0
    printed = capsys.readouterr().out
    assert "from step 300 (150 transitions in the replay buffer)" in printed
    assert "| 450 steps (resumed at 300) in " in printed  # the wall time and speed are this invocation's
    assert pd.read_csv(out / "eval.csv")["step"].tolist() == [150, 300, 450]
    with np.load(out / "evaluations.npz") as saved:  # SB3's file keeps the first invocation's evaluations too
        assert saved["timesteps"].tolist() == [150, 300, 450] and saved["results"].shape[0] == 3
    summary = json.loads((out / "summary.json").read_text())
    assert summary["steps"] == 450 and summary["resumed_from_step"] == 300
    assert summary["steps_per_s"] == pytest.approx(150 / summary["wall_time_s"], rel=0.05, abs=0.2)

    # a finished run asked for more steps is extended
    args[args.index("450")] = "600"
    assert main(args + TINY) == 0
    assert pd.read_csv(out / "eval.csv")["step"].tolist() == [150, 300, 450, 600]

    # other settings in the same folder: an error, nothing overwritten
    assert main([*args, "--seed", "9", *TINY]) == 2
    assert "seed differ" in capsys.readouterr().err
    assert QTransformer.load(out / "model.zip").num_timesteps == 600


def test_train_agents_schedule_noise_robust(tmp_path):
    out = tmp_path / "dqt"
    args = ["train", "--agents", "2", "--lr-schedule", "log_curve", "--noise-std", "1", "--robust"]
    args += ["--timesteps", "300", "--eval-freq", "300", "--out", str(out)]
    assert main(args + TINY) == 0
    config = json.loads((out / "config.json").read_text())["config"]
    assert config["agents"] == 2 and config["robust"] and config["lr_schedule"] == "log_curve"
    model = QTransformer.load(out / "model.zip")
    # the saved optimizer ends at the log_curve rate for n = 2 at t = T (the last update's progress)
    final_lr = model.policy.optimizer.param_groups[0]["lr"]
    assert final_lr == pytest.approx(3e-4 / (1 + math.log(2)), rel=1e-6)
    shutil.rmtree(out)


def test_train_repeat2_protocol_counts_raw_env_steps(tmp_path, capsys, monkeypatch):
    out = tmp_path / "repeat2"
    args = ["train", "--task", "reach-v3", "--protocol", "repeat2", "--timesteps", "400", "--eval-freq", "200"]
    assert main([*args, "--out", str(out), *TINY]) == 0
    assert "repeat2 protocol | 400 " in capsys.readouterr().out.strip().splitlines()[-1]
    assert pd.read_csv(out / "eval.csv")["step"].tolist() == [200, 400]  # raw env steps
    model = QTransformer.load(out / "model.zip")
    assert model.num_timesteps == 200 and model.gradient_steps == 2  # 200 decisions of 2 raw steps, 2 updates each

    # `evaluate` builds the run's own env (the repeat), unless --protocol says otherwise
    made = []

    def recording_make_agents(*args, env_kwargs=None, **kwargs):
        made.append(env_kwargs)
        return make_agents(*args, env_kwargs=env_kwargs, **kwargs)

    monkeypatch.setattr("sb3_qtransformer.agents.make_agents", recording_make_agents)
    assert main(["evaluate", str(out), "--episodes", "1"]) == 0
    assert "reach-v3 (repeat2 protocol): success rate" in capsys.readouterr().out
    assert main(["evaluate", str(out / "model.zip"), "--episodes", "1", "--protocol", "default"]) == 0
    assert made == [get_protocol("repeat2").env_kwargs(), None]


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--task", "door-unlok-v3"], "door-unlock-v3"),
        (["--agents", "0"], "agents"),
        (["--noise-std", "-1"], "noise_std"),
    ],
)
def test_train_bad_arguments(args, message, capsys):
    assert main(["train", *args]) == 2
    assert message in capsys.readouterr().err


def test_console_script_installed():
    result = subprocess.run(["sb3-qtransformer", "train", "--help"], capture_output=True, text=True, check=True)
    assert "--lr-schedule" in result.stdout and "linear_log_n" in result.stdout


def test_checkpoint_survives_a_write_that_dies(tmp_path, monkeypatch):
    import stable_baselines3.common.base_class as base_class

    model = QTransformer("MlpPolicy", "Pendulum-v1", learning_starts=10, batch_size=8, policy_kwargs=SMALL_POLICY)
    model.learn(40)
    path = tmp_path / "model.zip"
    save_checkpoint(model, path)
    model.learn(20, reset_num_timesteps=False)

    def dies_mid_write(save_path, **_):
        with open(save_path, "wb") as f:
            f.write(b"PK\x03\x04 torn")
        raise OSError("no space left on device")

    monkeypatch.setattr(base_class, "save_to_zip_file", dies_mid_write)
    with pytest.raises(OSError, match="no space"):
        save_checkpoint(model, path)
    assert QTransformer.load(path).num_timesteps == 40  # the previous checkpoint, whole

    def dies_mid_replay(*_, **__):
        raise OSError("no space left on device")

    monkeypatch.undo()
    monkeypatch.setattr(np, "savez_compressed", dies_mid_replay)
    with pytest.raises(OSError, match="no space"):
        save_checkpoint(model, path)
    resumed = QTransformer.load(path)
    assert resumed.num_timesteps == 40  # the model and its buffer stay at one step
    assert load_replay(resumed.replay_buffer, tmp_path / "replay.npz", resumed.num_timesteps)


def test_a_missing_extra_is_named(monkeypatch, capsys):
    import builtins

    real_import = builtins.__import__

    def without_optuna(name, *args, **kwargs):
        if name == "optuna" or name.startswith("optuna."):
            raise ModuleNotFoundError(f"No module named {name!r}", name=name)
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", without_optuna)
    for module in [m for m in sys.modules if m.startswith(("sb3_qtransformer.experiments", "optuna"))]:
        monkeypatch.delitem(sys.modules, module)
    config = Path(__file__).resolve().parent.parent / "zoo_configs" / "four_tasks.yml"
    assert main(["study", "run", str(config)]) == 2
    assert "pip install 'sb3-qtransformer[zoo]'" in capsys.readouterr().err


def test_unknown_hyperparameter_fails_before_writing(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["train", "--out", str(out), "--hyperparams", "batchsize=3"]) == 2
    error = capsys.readouterr().err
    assert "Unknown hyperparameter 'batchsize'" in error and "batch_size" in error
    assert not out.exists()
    assert main(["train", "--out", str(out), "--hyperparams", "policy_kwargs={d_modle: 8}"]) == 2
    assert "d_model" in capsys.readouterr().err and not out.exists()
