"""The built distribution works without the source tree: the wheel's entry points, its package data, its metadata."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def dist(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("dist")
    subprocess.run(
        [sys.executable, "-m", "build", "--no-isolation", "--sdist", "--wheel", "--outdir", str(out), str(ROOT)],
        check=True,
        capture_output=True,
    )
    return out


@pytest.fixture(scope="module")
def installed(dist, tmp_path_factory) -> dict[str, str]:
    """The wheel installed (not editable) into its own folder, first on the path: the source tree is not used."""
    target = tmp_path_factory.mktemp("site")
    (wheel,) = dist.glob("*.whl")
    pip = [sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--target", str(target), str(wheel)]
    subprocess.run(pip, check=True, capture_output=True)
    return {**os.environ, "PYTHONPATH": str(target), "PATH": f"{target / 'bin'}{os.pathsep}{os.environ['PATH']}"}


def test_twine_check_passes(dist):
    result = subprocess.run([sys.executable, "-m", "twine", "check", *map(str, dist.iterdir())], capture_output=True)
    assert result.returncode == 0, result.stdout.decode() + result.stderr.decode()


def test_wheel_holds_the_zoo_hyperparameters(installed, tmp_path):
    code = "import sb3_qtransformer, sb3_qtransformer.zoo as z; print(sb3_qtransformer.__file__, z.HYPERPARAMS_FILE)"
    result = subprocess.run([sys.executable, "-c", code], env=installed, cwd=tmp_path, capture_output=True, text=True)
    package, hyperparams = result.stdout.split()
    assert package.startswith(installed["PYTHONPATH"]) and Path(hyperparams).is_file()


def test_wheel_train_and_zoo_entry_points_run(installed, tmp_path):
    tiny = ["learning_starts=100", "batch_size=16", "policy_kwargs={n_bins: 16, d_model: 16}"]
    train = ["sb3-qtransformer", "train", "--timesteps", "400", "--eval-freq", "400", "--eval-episodes", "1"]
    train += ["--no-progress", "--out", "run", "--hyperparams", *tiny]
    subprocess.run(train, env=installed, cwd=tmp_path, check=True, capture_output=True)
    assert json.loads((tmp_path / "run" / "summary.json").read_text())["timesteps"] == 400
    zoo = ["sb3-qtransformer-zoo", "--algo", "qtransformer", "--env", "MetaWorld/door-unlock-v3", "-n", "300"]
    zoo += ["--gym-packages", "sb3_qtransformer.envs", "--eval-freq", "-1", "-f", "logs", "-params"]
    zoo += ["learning_starts:100", "batch_size:16", "policy_kwargs:dict(n_bins=16,d_model=16)"]
    subprocess.run(zoo, env=installed, cwd=tmp_path, check=True, capture_output=True)
    run = tmp_path / "logs" / "qtransformer" / "MetaWorld-door-unlock-v3_1"
    assert (run / "MetaWorld-door-unlock-v3.zip").is_file()
    assert "LRScheduleCallback" in (run / "MetaWorld-door-unlock-v3" / "config.yml").read_text()  # the default YAML
