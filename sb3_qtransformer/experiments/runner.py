"""Run a study: every cell and seed, resumable, over K local processes or many machines.

The work queue is Optuna's: a study whose trials each take one run, seed by seed. Its storage is a
journal file in the output folder by default (K processes on one machine), or any Optuna storage URL
(PostgreSQL/MySQL with heartbeats, so a crashed machine's run is retried) shared by workers on many
machines, which then need the output folder on a shared file system. Each trial trains one run
with :func:`sb3_qtransformer.training.train_run` and returns the AUC of its success curve.

Resume: a run with a ``summary.json`` is done and never redone; a run with a checkpoint goes on from
it; a failed run (its traceback in ``error.txt``) is retried when the study is run again.
"""

import multiprocessing
import os
import socket
import time
import traceback
from pathlib import Path
from typing import Any

import optuna
import yaml
from tqdm.auto import tqdm

from sb3_qtransformer.experiments.config import Cell, StudyConfig, load_study
from sb3_qtransformer.experiments.report import auc_of_run
from sb3_qtransformer.training import train_run

RUNS = "runs"
RUN_ID = "run_id"
Only = dict[str, list[Any]] | None  # grid values to keep, per axis (StudyConfig.select)


def make_storage(storage: str | None, out: Path) -> optuna.storages.BaseStorage:
    """Optuna storage: a journal file by default, ``*.log`` journal files, or an RDB URL with heartbeats."""
    if storage is None or storage.endswith(".log"):
        path = out / "study.log" if storage is None else Path(storage)
        return optuna.storages.JournalStorage(optuna.storages.journal.JournalFileBackend(str(path)))
    if storage.startswith("redis://"):
        return optuna.storages.JournalStorage(optuna.storages.journal.JournalRedisBackend(storage))
    return optuna.storages.RDBStorage(
        storage,
        heartbeat_interval=60,
        grace_period=180,
        failed_trial_callback=optuna.storages.RetryFailedTrialCallback(max_retry=2),
    )


def _run_dir(out: Path, cell: Cell) -> Path:
    return out / RUNS / cell.run_id


def _worker_alive(trial: optuna.trial.FrozenTrial) -> bool:
    """Whether the process that took ``trial`` (its ``worker`` attribute, ``host:pid``) still runs.

    Only a process on this machine can be checked; one elsewhere counts as gone (a journal file is one
    machine's queue; studies across machines use an RDB storage, whose heartbeats find dead workers).
    """
    host, _, pid = str(trial.user_attrs.get("worker", "")).rpartition(":")
    if host != socket.gethostname() or not pid.isdigit():
        return False
    try:
        os.kill(int(pid), 0)  # signal 0: no signal, only the check that the process exists
    except ProcessLookupError:
        return False
    except PermissionError:  # it exists, under another user
        return True
    return True


def _run_of(trial: optuna.trial.FrozenTrial) -> str | None:
    """The run a trial took (a user attribute; a ``run_id`` parameter in studies begun before it was one)."""
    return trial.user_attrs.get(RUN_ID) or trial.params.get(RUN_ID)


class _Study:
    """The Optuna study of one (config, budget, output folder), and what remains to do in it.

    Each trial takes one run, seed by seed (seed 0 of every cell first) and records it in its user
    attributes, so a config that later gains seeds or cells goes on in the same study and folder. With
    ``only``, new runs are taken from that part of the grid; a retry queued by another invocation on the
    same folder is run by whichever worker is free.
    """

    def __init__(self, config: StudyConfig, budget: str, out: Path, storage: str | None, only: Only = None):
        self.config, self.budget, self.out = config, budget, out
        self.cells = {cell.run_id: cell for cell in config.expand(budget)}  # a queued retry may name any of them
        self.run_ids = [cell.run_id for cell in sorted(config.expand(budget, only), key=lambda cell: cell.seed)]
        self.study = optuna.create_study(
            study_name=f"{config.name}-{budget}",
            storage=make_storage(storage, out),
            direction="maximize",
            load_if_exists=True,
        )

    def trials_by_run(self) -> dict[str, list[optuna.trial.FrozenTrial]]:
        by_run: dict[str, list[optuna.trial.FrozenTrial]] = {run_id: [] for run_id in self.run_ids}
        for trial in self.study.get_trials(deepcopy=False):
            run_id = _run_of(trial)
            if run_id in by_run and trial.state != optuna.trial.TrialState.PRUNED:  # pruned: took no run
                by_run[run_id].append(trial)
        return by_run

    def untaken(self) -> list[str]:
        """Runs that no trial has taken and that are not done, seed by seed."""
        return [
            run_id
            for run_id, trials in self.trials_by_run().items()
            if not trials and not (self.out / RUNS / run_id / "summary.json").exists()
        ]

    def work_left(self) -> bool:
        """An untaken run or an enqueued retry remains."""
        waiting = self.study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.WAITING,))
        return bool(waiting) or bool(self.untaken())

    def take(self, trial: optuna.Trial) -> str | None:
        """Take the first untaken run for ``trial``; give it up to any other trial that took it too."""
        for run_id in self.untaken():
            trial.set_user_attr(RUN_ID, run_id)
            if all(other.number == trial.number for other in self.trials_by_run()[run_id]):
                return run_id
        return None

    def enqueue_retries(self, stale_running: bool) -> list[str]:
        """Enqueue runs that failed, or (``stale_running``, a private journal) were left running by a
        process that has ended; a run that a live process on this machine is training is left to it."""
        retried = []
        for run_id, trials in self.trials_by_run().items():
            if not trials or (self.out / RUNS / run_id / "summary.json").exists():
                continue
            states = {t.state for t in trials}
            if optuna.trial.TrialState.WAITING in states or optuna.trial.TrialState.COMPLETE in states:
                continue
            running = [t for t in trials if t.state == optuna.trial.TrialState.RUNNING]
            if running and not (stale_running and not any(_worker_alive(t) for t in running)):
                continue
            self.study.enqueue_trial({}, user_attrs={RUN_ID: run_id})
            retried.append(run_id)
        return retried

    def objective(self, trial: optuna.Trial) -> float:
        run_id = trial.user_attrs.get(RUN_ID) or self.take(trial)  # an enqueued retry names its run
        if run_id is None:
            raise optuna.TrialPruned("every run is taken")
        run_dir = _run_dir(self.out, self.cells[run_id])
        trial.set_user_attr("worker", f"{socket.gethostname()}:{os.getpid()}")
        try:
            train_run(self.cells[run_id].config, run_dir)
        except Exception as error:
            run_dir.mkdir(parents=True, exist_ok=True)
            (run_dir / "error.txt").write_text(traceback.format_exc())
            trial.set_user_attr("error", f"{type(error).__name__}: {error}")
            raise
        (run_dir / "error.txt").unlink(missing_ok=True)
        return auc_of_run(run_dir)

    def work(self, on_trial_end=None) -> None:
        """Take runs from the study until none is left (the loop of one worker)."""
        callbacks = [on_trial_end] if on_trial_end else None
        while self.work_left():
            self.study.optimize(self.objective, n_trials=1, catch=(Exception,), callbacks=callbacks)


def _worker(config_path: str, budget: str, out: str, storage: str | None, threads: int, only: Only) -> None:
    import torch

    torch.set_num_threads(threads)
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    _Study(load_study(config_path), budget, Path(out), storage, only).work()


def _record_study(config: StudyConfig, budget: str, out: Path) -> None:
    """Keep the config and budget beside the results; refuse to mix two studies in one folder."""
    record = {"config": str(config.path), "budget": budget, "study": yaml.safe_load(Path(config.path).read_text())}
    path = out / "study.yml"
    if path.exists():
        old = yaml.safe_load(path.read_text())
        if old.get("budget") != budget or old.get("study", {}).get("name") != record["study"].get("name", config.name):
            raise ValueError(
                f"{out} holds study {old.get('study', {}).get('name')!r} at budget {old.get('budget')!r}; "
                "use another --out for a different study or budget"
            )
    path.write_text(yaml.safe_dump(record, sort_keys=False))


def status(config: StudyConfig, budget: str, out: Path, only: Only = None) -> dict[str, list[str]]:
    """Runs done (summary.json), failed (error.txt) and pending (of the cells ``only`` keeps)."""
    done, failed, pending = [], [], []
    for cell in config.expand(budget, only):
        run_dir = _run_dir(out, cell)
        if (run_dir / "summary.json").exists():
            done.append(cell.run_id)
        elif (run_dir / "error.txt").exists():
            failed.append(cell.run_id)
        else:
            pending.append(cell.run_id)
    return {"done": done, "failed": failed, "pending": pending}


def run_study(
    config_path: str | Path,
    budget: str = "smoke",
    out: str | Path = "studies",
    workers: int = 1,
    storage: str | None = None,
    progress: bool = True,
    only: dict[str, list[str]] | None = None,
) -> dict[str, Any]:
    """Run every cell and seed of a study config at ``budget`` into ``out``; return done/failed/pending.

    :param config_path: study config (``zoo_configs/*.yml``)
    :param budget: ``smoke``, ``paper`` or another budget of the config
    :param out: output folder (``runs/<cell>/seed<k>/`` per run)
    :param workers: local worker processes
    :param storage: Optuna storage URL shared by workers on many machines (default: journal file in ``out``)
    :param progress: show a progress bar
    :param only: run only some values of some grid axes, as text (``{"task": ["hammer-v3"]}``); other
        invocations on the same folder may run the rest at the same time
    """
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    config = load_study(config_path)
    selected = config.select(only or {})
    config.expand(budget, selected)  # an unknown budget or a bad cell fails here, before anything is written
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    _record_study(config, budget, out)
    before = status(config, budget, out, selected)
    total = len(before["done"]) + len(before["failed"]) + len(before["pending"])
    if not before["failed"] and not before["pending"]:
        if progress:
            print(f"{config.name} ({budget}): all {total} runs already done in {out}")
        return before | {"ran": []}

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = _Study(config, budget, out, storage, selected)
    study.enqueue_retries(stale_running=storage is None)
    bar = tqdm(total=total, initial=len(before["done"]), desc=f"{config.name} ({budget})", disable=not progress)

    def count_done(*_) -> None:  # the bar moves only when a run finishes: a log file gets one line a run
        done = len(status(config, budget, out, selected)["done"])
        if done != bar.n:
            bar.update(done - bar.n)

    if workers == 1:
        study.work(on_trial_end=count_done)
    else:
        context = multiprocessing.get_context("spawn")
        threads = max(1, (os.cpu_count() or 1) // workers)
        processes = [
            context.Process(target=_worker, args=(str(config.path), budget, str(out), storage, threads, selected))
            for _ in range(workers)
        ]
        for process in processes:
            process.start()
        while any(process.is_alive() for process in processes):
            time.sleep(2.0)
            count_done()
        crashed = [p.pid for p in processes if p.exitcode != 0]
        if crashed:
            print(f"worker processes {crashed} exited abnormally; run the study again to finish their runs")
    after = status(config, budget, out, selected)
    count_done()
    bar.close()
    if after["failed"] and progress:
        print(f"{len(after['failed'])} run(s) failed, see error.txt in: " + ", ".join(after["failed"][:5]))
    return after | {"ran": sorted(set(after["done"]) - set(before["done"]))}
