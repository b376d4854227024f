"""The README's two commands stay true: CI runs the README's test command, the main job is `train`."""

import re
from pathlib import Path

from sb3_qtransformer.cli import build_parser

ROOT = Path(__file__).resolve().parent.parent


def readme_commands() -> list[str]:
    return re.findall(r"```bash\n(.+?)\n```", (ROOT / "README.md").read_text(), flags=re.S)


def test_ci_runs_the_readme_test_command():
    ci_lines = [line for line in (ROOT / ".ci" / "run").read_text().splitlines() if "python -m pytest" in line]
    assert len(ci_lines) == 1
    assert ci_lines[0].strip() in readme_commands()


def test_readme_main_job_parses_with_defaults():
    (main_job,) = [block for block in readme_commands() if "sb3-qtransformer train --task door-unlock-v3" in block]
    assert main_job.startswith("python3 -m venv") and "pip install" in main_job  # a fresh machine: one line does all
    args = build_parser().parse_args(main_job.split("sb3-qtransformer ", 1)[1].split())
    assert args.task == "door-unlock-v3" and args.agents == 1 and not args.no_progress
    assert args.protocol == "paper-small"  # the setting measured in docs/results.md
