"""Write the study notebooks (one per study config). Run: python notebooks/make_notebooks.py"""

from pathlib import Path

import nbformat
from nbformat.v4 import new_code_cell, new_markdown_cell, new_notebook

STUDIES = {
    "fig2_lr_schedules_agents": ("lr_schedules_agents", "Fig. 2: learning-rate schedules x number of agents (DQT)"),
    "fig4_noise_fixed_mean": ("noise_fixed_mean", "Fig. 4 (a, c): reward noise with mean 0, growing sigma"),
    "fig4_noise_fixed_sigma": ("noise_fixed_sigma", "Fig. 4 (b, d): sigma 1, growing mean, three reward arms"),
    "fig5_auc_tasks": ("auc_tasks", "Fig. 5: AUC of success on four tasks, plain / median / median+debias reward"),
}

SETUP = """import os
from pathlib import Path

from IPython.display import Image, Markdown, display

from sb3_qtransformer.experiments import load_results, load_study, report, run_study

CONFIG = Path("../zoo_configs/{config}.yml")
BUDGET = os.environ.get("STUDY_BUDGET", "smoke")  # smoke (minutes), reduced (about an hour), paper
# A results folder of `sb3-qtransformer study run` to load; if unset, the study runs here at BUDGET.
RESULTS = os.environ.get("STUDY_RESULTS")
if RESULTS is None:
    RESULTS = Path("../studies") / f"{{load_study(CONFIG).name}}-{{BUDGET}}"
    run_study(CONFIG, BUDGET, RESULTS, progress=True)  # resumes; does nothing if already finished
RESULTS = Path(RESULTS)"""

FIGURES = """written = report(RESULTS)
display(Image(filename=str(written["curves"])))
if "auc_png" in written:
    display(Image(filename=str(written["auc_png"])))
display(Markdown(written["auc_md"].read_text()))"""

FINAL = """results = load_results(RESULTS)
last = results.sort_values("step").groupby("run_id").tail(1)  # the final evaluation of each run
measured = ("run_id", "seed", "step", "mean_reward", "std_reward", "success_rate", "wall_time_s")
grid_axes = [column for column in results.columns if column not in measured]
last.groupby(grid_axes)[["step", "mean_reward", "success_rate"]].mean()"""


def main() -> None:
    here = Path(__file__).resolve().parent
    for name, (config, title) in STUDIES.items():
        notebook = new_notebook(
            cells=[
                new_markdown_cell(
                    f"# {title}\n\nRuns the study `zoo_configs/{config}.yml` at the `smoke` budget (or the budget in "
                    "`STUDY_BUDGET`), or loads a results folder given in `STUDY_RESULTS`, then draws its figures "
                    "(mean and standard error over seeds) and the AUC table. Numbers for the reduced budget that "
                    "this machine can run are in `docs/results.md`."
                ),
                new_code_cell(SETUP.format(config=config)),
                new_markdown_cell("## Reward and success vs step"),
                new_code_cell(FIGURES),
                new_markdown_cell("## Final evaluation of each grid point (mean over seeds)"),
                new_code_cell(FINAL),
            ],
            metadata={"kernelspec": {"name": "python3", "display_name": "Python 3", "language": "python"}},
        )
        nbformat.write(notebook, here / f"{name}.ipynb")


if __name__ == "__main__":
    main()
