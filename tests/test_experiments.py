"""Studies: grid expansion, AUC, report on hand-made results, resume, a failing cell, a real smoke study."""

import json
from pathlib import Path

import numpy as np
import optuna
import pandas as pd
import pytest
import yaml

from sb3_qtransformer.cli import main
from sb3_qtransformer.experiments import auc, load_study, report, run_study
from sb3_qtransformer.experiments.report import load_results

CONFIGS = Path(__file__).resolve().parent.parent / "zoo_configs"
TINY_HYPERPARAMS = {
    "learning_starts": 50,
    "batch_size": 16,
    "policy_kwargs": {"n_bins": 8, "d_model": 16, "n_heads": 2},
}


def write_config(path, grid, **extra):
    config = {
        "name": "tiny",
        "base": {"task": "reach-v3", "hyperparams": TINY_HYPERPARAMS},
        "grid": grid,
        "budgets": {"smoke": {"timesteps": 200, "seeds": 1, "eval_freq": 200, "eval_episodes": 1}},
        **extra,
    }
    path.write_text(yaml.safe_dump(config, sort_keys=False))
    return path


@pytest.mark.parametrize(
    ("name", "cells", "paper_cells"),
    [
        ("lr_schedules_agents", 16, 96),
        ("noise_fixed_mean", 8, 48),
        ("noise_fixed_sigma", 21, 126),
        ("auc_tasks", 40, 240),
    ],
)
def test_paper_study_grids(name, cells, paper_cells):
    study = load_study(CONFIGS / f"{name}.yml")
    smoke, paper = study.expand("smoke"), study.expand("paper")
    assert len(smoke) == cells and len(paper) == paper_cells
    assert len({c.run_id for c in paper}) == paper_cells
    assert {c.seed for c in paper} == set(range(6))
    steps = 300_000 if name == "lr_schedules_agents" else 600_000  # section 5: T = 300k; section 6: 600k
    assert all(c.config.timesteps == steps for c in paper)
    assert all(c.config.protocol == "paper" for c in smoke + paper)  # x-axes in env steps of one agent


def test_fig5_cpu_budget_is_paper_small_six_arms_two_seeds():
    cells = load_study(CONFIGS / "auc_tasks.yml").expand("cpu")
    assert len(cells) == 4 * 6 * 2
    assert all(c.config.protocol == "paper-small" and c.config.timesteps == 200_000 for c in cells)
    mu20 = {dict(c.params)["arm"]: c.config for c in cells if dict(c.params)["task"] == "hammer-v3" and c.seed == 0}
    assert (mu20["mu20-median+debias"].noise_mean, mu20["mu20-median+debias"].robust) == (20.0, True)
    assert mu20["mu20-median+debias"].debias and not mu20["mu20-median"].debias
    noise_free = mu20["noise-free"]  # the same run as four_tasks' QTransformer cell, so it is reused
    four_tasks = load_study(CONFIGS / "four_tasks.yml").expand("cpu")
    cell = {"algo": "qtransformer", "task": "hammer-v3"}
    same = next(c.config for c in four_tasks if dict(c.params) == cell and c.seed == 0)
    assert noise_free == same


def test_only_leaves_the_budgets_own_sub_grid_whole():
    # another invocation's retry may name any cell, so a selection must not narrow the budget for later calls
    study = load_study(CONFIGS / "auc_tasks.yml")
    assert len(study.expand("cpu", study.select({"arm": ["mu20-plain"]}))) == 4 * 2
    assert len(study.expand("cpu")) == 4 * 6 * 2


def test_expansion_values_and_budget_merge():
    study = load_study(CONFIGS / "lr_schedules_agents.yml")
    cells = study.expand("smoke")
    assert {(c.config.lr_schedule, c.config.agents) for c in cells} == {
        (s, n) for s in ["linear", "log_curve", "linear_log_n", "linear_n"] for n in [1, 4, 7, 11]
    }
    assert cells[0].key == "lr_schedule-linear__agents-1" and cells[0].run_id.endswith("/seed0")
    assert cells[0].config.hyperparams["batch_size"] == 32  # the smoke budget's hyperparams
    fig4 = load_study(CONFIGS / "noise_fixed_sigma.yml").expand("paper")
    assert {c.config.noise_std for c in fig4} == {1.0}
    assert {c.config.noise_mean for c in fig4} == {1, 10, 14, 18, 20, 50, 100}
    arms = {dict(c.params)["reward"]: (c.config.robust, c.config.debias) for c in fig4}
    assert arms == {"plain": (False, False), "median": (True, False), "median+debias": (True, True)}
    assert fig4[-1].key == "reward-median+debias__noise_mean-100.0"
    small = load_study(CONFIGS / "noise_fixed_sigma.yml").expand("small")
    assert {c.config.protocol for c in small} == {"paper-small"} and {c.seed for c in small} == {0, 1, 2}
    fig2 = load_study(CONFIGS / "lr_schedules_agents.yml").expand("learning")  # a budget's sub-grid
    assert [c.key for c in fig2] == [f"lr_schedule-{s}__agents-{n}" for s in ("linear", "log_curve") for n in (1, 4)]
    assert {c.config.protocol for c in fig2} == {"paper-small"}
    noise = load_study(CONFIGS / "noise_fixed_mean.yml").expand("learning")
    arms = {(c.config.robust, c.config.noise_std) for c in noise}
    assert arms == {(r, s) for r in (False, True) for s in (1.0, 10.0)}


def test_variant_axis(tmp_path):
    variants = {"plain": {"robust": False}, "both": {"robust": True, "debias": True}}
    cells = load_study(write_config(tmp_path / "v.yml", {"reward": variants, "agents": [1, 2]})).expand("smoke")
    assert [c.key for c in cells] == [
        "reward-plain__agents-1",
        "reward-plain__agents-2",
        "reward-both__agents-1",
        "reward-both__agents-2",
    ]
    assert [(c.config.robust, c.config.debias, c.config.agents) for c in cells][2] == (True, True, 1)
    with pytest.raises(ValueError, match="may not be named like a RunConfig field"):
        load_study(write_config(tmp_path / "a.yml", {"robust": {"x": {"robust": True}}}))
    with pytest.raises(ValueError, match="variant 'x' of 'arm' needs a mapping of RunConfig fields"):
        load_study(write_config(tmp_path / "b.yml", {"arm": {"x": {"lr": 1}}}))
    with pytest.raises(ValueError, match="may not hold '__'"):
        load_study(write_config(tmp_path / "c.yml", {"arm": {"a__b": {"robust": True}}}))
    budgets = {"smoke": {"timesteps": 200, "debias": True}}
    with pytest.raises(ValueError, match=r"may not set grid axes \['debias'\]"):
        load_study(write_config(tmp_path / "d.yml", {"reward": variants}, budgets=budgets))


def test_bad_study_configs(tmp_path):
    with pytest.raises(ValueError, match="unknown grid axis 'lr'"):
        load_study(write_config(tmp_path / "a.yml", {"lr": [1]}))
    with pytest.raises(ValueError, match="unknown budget 'huge'"):
        load_study(write_config(tmp_path / "b.yml", {"agents": [1]})).expand("huge")
    with pytest.raises(ValueError, match="noise_std"):
        load_study(write_config(tmp_path / "c.yml", {"noise_std": [1.0, -1.0]})).expand("smoke")
    sub = {"smoke": {"timesteps": 200, "grid": {"agents": [3]}}}
    with pytest.raises(ValueError, match=r"grid axis 'agents' needs a non-empty list of values among \[1, 2\]"):
        load_study(write_config(tmp_path / "d.yml", {"agents": [1, 2]}, budgets=sub))
    sub = {"smoke": {"timesteps": 200, "grid": {"robust": [True]}}}
    with pytest.raises(ValueError, match=r"grid axis 'robust' unknown; choose among \['agents'\]"):
        load_study(write_config(tmp_path / "e.yml", {"agents": [1, 2]}, budgets=sub))


def test_auc_of_hand_made_curves():
    assert auc([0, 50, 100], [0.0, 1.0, 1.0]) == pytest.approx(0.75)
    assert auc([100, 0, 50], [1.0, 0.0, 1.0]) == pytest.approx(0.75)  # order does not matter
    assert auc([0, 100], [0.2, 0.2]) == pytest.approx(0.2)
    assert auc([300], [0.4]) == pytest.approx(0.4)
    assert 0.0 <= auc(np.arange(10), np.random.default_rng(0).random(10)) <= 1.0


def hand_made_results(out: Path) -> None:
    """Two grid points x two seeds, with known curves; a variant axis of one variant beside them."""
    grid = {"robust": [False, True], "arm": {"one": {"debias": False}}}
    study = {"name": "hand", "grid": grid, "budgets": {}, "figure": {"panels": "robust", "lines": "robust"}}
    (out / "study.yml").parent.mkdir(parents=True, exist_ok=True)
    (out / "study.yml").write_text(yaml.safe_dump({"config": "x.yml", "budget": "smoke", "study": study}))
    curves = {
        (False, 0): [0.0, 0.0, 0.5],
        (False, 1): [0.0, 0.5, 0.5],
        (True, 0): [0.0, 1.0, 1.0],
        (True, 1): [1, 1, 1],
    }
    for (robust, seed), success in curves.items():
        run = out / "runs" / f"robust-{robust}__arm-one" / f"seed{seed}"
        run.mkdir(parents=True)
        pd.DataFrame({"step": [0, 50, 100], "mean_reward": [1.0, 2.0, 3.0], "success_rate": success}).to_csv(
            run / "eval.csv", index=False
        )
        (run / "config.json").write_text(json.dumps({"config": {"robust": robust, "seed": seed}}))


def test_report_on_hand_made_results(tmp_path):
    hand_made_results(tmp_path)
    written = report(tmp_path)
    table = pd.read_csv(written["auc_csv"]).set_index("robust")
    # AUCs: plain 0.125 and 0.375 -> mean 0.25, sem 0.125; robust 0.75 and 1.0 -> mean 0.875, sem 0.125
    assert table.loc[False, "auc_mean"] == pytest.approx(0.25) and table.loc[False, "auc_sem"] == pytest.approx(0.125)
    assert table.loc[True, "auc_mean"] == pytest.approx(0.875) and table.loc[True, "seeds"] == 2
    assert "0.875 ± 0.125" in written["auc_md"].read_text()
    assert written["curves"].stat().st_size > 10_000
    assert len(load_results(tmp_path)) == 12 and set(load_results(tmp_path)["arm"]) == {"one"}


def test_auc_figure_kind(tmp_path):
    hand_made_results(tmp_path)
    record = yaml.safe_load((tmp_path / "study.yml").read_text())
    record["study"]["figure"] = {"kind": "auc", "groups": "robust", "bars": "robust"}
    (tmp_path / "study.yml").write_text(yaml.safe_dump(record))
    assert report(tmp_path)["auc_png"].exists()


def test_resume_and_a_failing_cell(tmp_path):
    config = write_config(tmp_path / "tiny.yml", {"device": ["cpu", "no-such-device"]})
    out = tmp_path / "out"
    result = run_study(config, "smoke", out, progress=False)
    assert result["done"] == ["device-cpu/seed0"] and result["failed"] == ["device-no-such-device/seed0"]
    assert "no-such-device" in (out / "runs" / "device-no-such-device" / "seed0" / "error.txt").read_text()
    storage = optuna.storages.JournalStorage(optuna.storages.journal.JournalFileBackend(str(out / "study.log")))
    states = sorted(t.state.name for t in optuna.load_study(study_name="tiny-smoke", storage=storage).trials)
    assert states == ["COMPLETE", "FAIL"]
    done_model = out / "runs" / "device-cpu" / "seed0" / "model.zip"
    mtime = done_model.stat().st_mtime

    again = run_study(config, "smoke", out, progress=False)  # the failed run is retried, the done one kept
    assert again["ran"] == [] and again["failed"] == ["device-no-such-device/seed0"]
    assert done_model.stat().st_mtime == mtime
    states = sorted(t.state.name for t in optuna.load_study(study_name="tiny-smoke", storage=storage).trials)
    assert states == ["COMPLETE", "FAIL", "FAIL"]

    with pytest.raises(ValueError, match="another --out"):
        run_study(write_config(tmp_path / "other.yml", {"agents": [1]}, name="other"), "smoke", out, progress=False)


def test_a_study_that_gains_seeds_goes_on(tmp_path):
    config = write_config(tmp_path / "tiny.yml", {"agents": [1, 2]})
    out = tmp_path / "out"
    assert run_study(config, "smoke", out, progress=False)["ran"] == ["agents-1/seed0", "agents-2/seed0"]
    mtime = (out / "runs" / "agents-1" / "seed0" / "model.zip").stat().st_mtime
    record = yaml.safe_load(config.read_text())
    record["budgets"]["smoke"]["seeds"] = 2
    config.write_text(yaml.safe_dump(record))
    again = run_study(config, "smoke", out, progress=False)  # only the new seed runs; the done ones are kept
    assert again["ran"] == ["agents-1/seed1", "agents-2/seed1"] and again["pending"] == again["failed"] == []
    assert (out / "runs" / "agents-1" / "seed0" / "model.zip").stat().st_mtime == mtime
    storage = optuna.storages.JournalStorage(optuna.storages.journal.JournalFileBackend(str(out / "study.log")))
    taken = [t.user_attrs["run_id"] for t in optuna.load_study(study_name="tiny-smoke", storage=storage).trials]
    assert taken == ["agents-1/seed0", "agents-2/seed0", "agents-1/seed1", "agents-2/seed1"]  # seed by seed


def test_real_smoke_study_end_to_end(tmp_path, capsys):
    out = tmp_path / "noise"
    args = ["study", "run", str(CONFIGS / "noise_fixed_mean.yml"), "--budget", "smoke", "--out", str(out)]
    assert main([*args, "--workers", "2"]) == 0
    assert "8 runs done (8 now), 0 failed, 0 pending" in capsys.readouterr().out
    for run in (out / "runs").glob("*/seed0"):
        assert {"eval.csv", "config.json", "summary.json", "model.zip"} <= {p.name for p in run.iterdir()}
        versions = json.loads((run / "config.json").read_text())["versions"]
        assert "stable-baselines3" in versions and json.loads((run / "summary.json").read_text())["wall_time_s"] > 0
    assert main(args) == 0
    assert "all 8 runs already done" in capsys.readouterr().out
    assert main(["study", "report", str(out)]) == 0
    assert (out / "curves.png").exists() and len(pd.read_csv(out / "auc.csv")) == 8


def test_a_second_invocation_leaves_a_live_workers_run_alone(tmp_path):
    import os
    import socket
    import subprocess
    import sys

    from sb3_qtransformer.experiments.runner import _Study

    config = load_study(write_config(tmp_path / "tiny.yml", {"agents": [1, 2]}))
    out = tmp_path / "out"
    out.mkdir()
    study = _Study(config, "smoke", out, storage=None)
    ended = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    for run_id, pid in (("agents-1/seed0", os.getpid()), ("agents-2/seed0", int(ended.stdout))):
        trial = study.study.ask()  # a RUNNING trial, as a worker leaves it while it trains
        trial.set_user_attr("run_id", run_id)
        trial.set_user_attr("worker", f"{socket.gethostname()}:{pid}")
    # this process is alive: its run is not retried; the ended process's run is
    assert _Study(config, "smoke", out, storage=None).enqueue_retries(stale_running=True) == ["agents-2/seed0"]


def test_only_runs_part_of_a_grid_and_the_rest_goes_on(tmp_path, capsys):
    config = write_config(tmp_path / "tiny.yml", {"agents": [1, 2], "lr_schedule": ["linear", "log_curve"]})
    out = tmp_path / "out"
    part = run_study(config, "smoke", out, progress=False, only={"agents": ["2"], "lr_schedule": ["linear"]})
    assert part["ran"] == ["agents-2__lr_schedule-linear/seed0"] and part["pending"] == []
    rest = run_study(config, "smoke", out, progress=False)  # the whole grid: only the other three run
    assert len(rest["done"]) == 4 and "agents-2__lr_schedule-linear/seed0" not in rest["ran"]

    other = tmp_path / "other"
    args = ["study", "run", str(config), "--out", str(other)]
    assert main([*args, "--only", "agents=3"]) == 2
    assert "--only agents=3: choose values among ['1', '2']" in capsys.readouterr().err
    assert main([*args, "--only", "task"]) == 2
    assert "write AXIS=VALUE" in capsys.readouterr().err
    assert main([*args, "--only", "seed=0"]) == 2
    assert "--only axis 'seed' unknown; choose among ['agents', 'lr_schedule']" in capsys.readouterr().err
    assert main([*args, "--budget", "huge"]) == 2
    assert "unknown budget 'huge'; choose one of ['smoke']" in capsys.readouterr().err
    assert not other.exists()  # refused before anything was written
