"""SB3's own algorithm tests, from the sdist of the installed SB3 version, run against QTransformer.

``tests/sb3_suite/plugin.py`` puts QTransformer where SB3's tests import SAC and skips, with the reason, the
cases that test SAC's own parts. The sdist is downloaded with pip (the registry the install used), or read
from ``$SB3_SDIST`` (a path to ``stable_baselines3-<version>.tar.gz``) on a machine without one.
"""

import os
import re
import subprocess
import sys
import tarfile
from importlib.metadata import version
from pathlib import Path

import pytest

PLUGIN_DIR = Path(__file__).parent / "sb3_suite"
# SB3's test modules of algorithm behaviour (others test its envs, wrappers, Atari or its own utilities)
MODULES = [
    "test_save_load.py",
    "test_run.py",
    "test_predict.py",
    "test_deterministic.py",
    "test_train_eval_mode.py",
    "test_tensorboard.py",
    "test_n_step_replay.py",
    "test_callbacks.py",
    "test_custom_policy.py",
    "test_vec_normalize.py",
    "test_spaces.py",
]


@pytest.fixture(scope="module")
def sb3_sources(tmp_path_factory) -> Path:
    sb3_version = version("stable_baselines3")
    sdist = os.environ.get("SB3_SDIST")
    if sdist is None:
        download = tmp_path_factory.mktemp("sdist")
        command = [sys.executable, "-m", "pip", "download", f"stable-baselines3=={sb3_version}", "--no-deps"]
        subprocess.run([*command, "--no-binary", ":all:", "-d", str(download), "-q"], check=True, timeout=300)
        sdist = str(next(download.glob("stable_baselines3-*.tar.gz")))
    assert f"-{sb3_version}." in Path(sdist).name, f"{sdist} is not SB3 {sb3_version}'s sdist"
    root = tmp_path_factory.mktemp("sb3")
    with tarfile.open(sdist) as archive:
        members = [m for m in archive.getmembers() if re.match(r"[^/]+/(tests/|pyproject\.toml$)", m.name)]
        archive.extractall(root, members=members, filter="data")
    return next(root.iterdir())


def test_sb3s_algorithm_tests_pass_on_qtransformer(sb3_sources):
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(PLUGIN_DIR), os.environ.get("PYTHONPATH", "")])}
    paths = [f"tests/{module}" for module in MODULES]
    command = [sys.executable, "-m", "pytest", "-q", "-rs", "-p", "no:cacheprovider", "-p", "plugin", *paths]
    result = subprocess.run(command, cwd=sb3_sources, env=env, capture_output=True, text=True, timeout=1200)
    summary = result.stdout.strip().splitlines()[-1] if result.stdout.strip() else result.stderr[-2000:]
    assert result.returncode == 0, result.stdout[-6000:] + result.stderr[-2000:]
    passed = int(re.search(r"(\d+) passed", summary).group(1))
    assert passed >= 30, summary  # 32 with SB3 2.9.2: the plugin must not have filtered QTransformer out
    assert "SAC only" in result.stdout  # the skipped cases are listed with their reasons
