"""The documentation: it builds with warnings as errors, its tables equal what the committed data gives, and it
speaks of the project alone (dates and versions, not the development log)."""

import importlib.util
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
ORDINAL = (
    r"(first|second|third|fourth|fifth|sixth|seventh|eighth|ninth|tenth|eleventh|twelfth|thirteenth|fourteenth|"
    r"fifteenth|sixteenth|seventeenth|eighteenth|nineteenth|twentieth|(twenty|thirty|forty|fifty)-?\w*)"
)
LOG_WORDS = re.compile(rf"\b{ORDINAL}[ _-]session|\bsession\b|\bissue[ _-]?\d+|not drawn", re.I)


def figures():
    spec = importlib.util.spec_from_file_location("figures", ROOT / "benchmarks" / "figures.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def product_files() -> list[Path]:
    tracked = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True).stdout
    return [ROOT / name for name in tracked.split() if (ROOT / name).is_file()]


def test_docs_build_with_warnings_as_errors(tmp_path):
    pytest.importorskip("sphinx")
    command = [sys.executable, "-m", "sphinx", "-W", "-q", "-b", "html", str(ROOT / "docs"), str(tmp_path)]
    result = subprocess.run(command, capture_output=True, text=True)
    assert result.returncode == 0, result.stdout + result.stderr
    assert (tmp_path / "algorithm.html").is_file() and (tmp_path / "api.html").is_file()


TABLES = [
    "headline",
    "four_tasks",
    "four_tasks_provenance",
    "hammer_options",
    "noise",
    "tried",
    "options",
    "fig5",
    "fig5_claims",
    "fig5_provenance",
]


def test_every_table_is_checked():
    pytest.importorskip("rliable")
    assert sorted(figures().TABLES) == sorted(TABLES)


@pytest.mark.parametrize("name", TABLES)
def test_docs_tables_equal_what_the_data_gives(name):
    pytest.importorskip("rliable")
    module = figures()
    table = module.TABLES[name]()
    pages = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
    found = [page for page in pages if f"<!-- table: {name} -->" in page.read_text()]
    assert found, f"no page shows the {name} table"
    for page in found:
        text = page.read_text()
        assert module.fill_tables(text, {name: table}) == text, f"{page.name}: the {name} table drifted from the data"


def test_fig5_noise_free_runs_are_the_four_task_runs():
    """Fig. 5's noise-free cells are copies of the four-task grid's QTransformer runs (same config, same seeds)."""
    results = ROOT / "benchmarks" / "results"
    copies = sorted(results.glob("auc_tasks/runs/task-*__arm-noise-free/seed*"))
    assert copies, "no noise-free Fig. 5 run"
    for copy in copies:
        task = copy.parent.name.removeprefix("task-").removesuffix("__arm-noise-free")
        original = results / "four_tasks" / "runs" / f"algo-qtransformer__task-{task}" / copy.name
        for name in ("eval.csv", "config.json", "summary.json"):
            assert (copy / name).read_bytes() == (original / name).read_bytes(), f"{copy}/{name}"


def test_fill_tables_replaces_only_between_its_markers():
    module = figures()
    text = "a\n<!-- table: x -->\nold\n<!-- /table -->\nb\n<!-- table: y -->\n<!-- /table -->\n"
    filled = module.fill_tables(text, {"x": "new", "y": "Y1\nY2"})
    assert filled == "a\n<!-- table: x -->\nnew\n<!-- /table -->\nb\n<!-- table: y -->\nY1\nY2\n<!-- /table -->\n"
    assert module.fill_tables(filled, {"x": "new", "y": "Y1\nY2"}) == filled


def test_a_resumed_run_counts_the_wall_time_of_every_invocation():
    pd = pytest.importorskip("pandas")
    module = figures()
    once = pd.DataFrame({"wall_time_s": [10.0, 20.0, 30.0]})
    resumed = pd.DataFrame({"wall_time_s": [10.0, 20.0, 5.0, 15.0]})  # the clock restarts where the run resumed
    assert module.run_wall_time(once) == 30.0
    assert module.run_wall_time(resumed) == 35.0


def test_the_product_speaks_of_the_project_alone():
    offenders = []
    for path in product_files():
        relative = path.relative_to(ROOT)
        if LOG_WORDS.search(str(relative)):
            offenders.append(f"{relative} (name)")
        if path.suffix in (".md", ".py", ".yml", ".toml", ".txt", ".ipynb", ".sh", ".cfg") or path.name == "run":
            if path.name == "test_docs.py":
                continue
            for number, line in enumerate(path.read_text(errors="ignore").splitlines(), 1):
                if LOG_WORDS.search(line):
                    offenders.append(f"{relative}:{number}: {line.strip()[:80]}")
    assert not offenders, "\n".join(offenders[:20])


def test_every_file_the_product_names_exists():
    named = re.compile(
        r"\b(?:benchmarks|sb3_qtransformer|tests|notebooks|zoo_configs|docs)/[\w/.-]*\.(?:py|sh|ipynb|yml|md)\b"
    )
    missing = []
    for path in product_files():
        relative = path.relative_to(ROOT)
        if relative.parts[:2] == ("benchmarks", "results") or path.suffix not in (".md", ".py", ".yml", ".toml"):
            continue
        for number, line in enumerate(path.read_text(errors="ignore").splitlines(), 1):
            missing += [f"{relative}:{number}: {name}" for name in named.findall(line) if not (ROOT / name).exists()]
    assert not missing, "\n".join(missing[:20])
