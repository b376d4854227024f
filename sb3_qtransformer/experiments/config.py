"""Study config files (``zoo_configs/*.yml``) and their expansion into cells.

A study config::

    name: lr_schedules_agents
    description: Fig. 2 ...
    base: {task: door-unlock-v3, hyperparams: {...}}   # RunConfig fields shared by all cells
    grid: {lr_schedule: [linear, log_curve], agents: [1, 4]}   # RunConfig fields to cross
    budgets:
      smoke: {timesteps: 400, seeds: 1, eval_freq: 200, eval_episodes: 1, hyperparams: {...}}
      paper: {timesteps: 300000, seeds: 6, eval_freq: 10000, eval_episodes: 10}
      learning: {timesteps: 100000, seeds: 1, grid: {agents: [4]}}   # a budget may run a sub-grid
    figure: {kind: curves, panels: lr_schedule, lines: agents}

A grid axis may also be a mapping of named variants, each setting several RunConfig fields, e.g.
``reward: {plain: {robust: false}, median: {robust: true}, median+debias: {robust: true, debias: true}}``;
the cell then carries the variant's name (``reward-median+debias``).

``hyperparams`` are QTransformer keyword arguments, the keys of ``hyperparams/qtransformer.yml``;
a budget's ``hyperparams`` are merged over the base ones, and a budget's ``grid`` (optional) keeps only
some values of each axis it names, e.g. ``learning: {..., grid: {lr_schedule: [linear, log_curve], agents: [1, 4]}}``.
"""

import dataclasses
import itertools
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from sb3_qtransformer.training import RunConfig

RUN_FIELDS = {f.name for f in dataclasses.fields(RunConfig)}
BUDGET_KEYS = (RUN_FIELDS - {"seed"}) | {"seeds", "grid"}  # steps, seeds, eval settings, a sub-grid; may move the task
FIGURE_KINDS = ("curves", "auc")


@dataclass(frozen=True)
class Cell:
    """One run of a study: a grid point and a seed."""

    params: tuple[tuple[str, Any], ...]  # the grid values, in grid order
    seed: int
    config: RunConfig = field(compare=False, hash=False)

    @property
    def key(self) -> str:
        """Folder-safe name of the grid point, e.g. ``lr_schedule-linear__agents-4``."""
        return "__".join(f"{name}-{value}" for name, value in self.params)

    @property
    def run_id(self) -> str:
        return f"{self.key}/seed{self.seed}"


@dataclass
class StudyConfig:
    name: str
    grid: dict[str, list[Any]]
    budgets: dict[str, dict[str, Any]]
    base: dict[str, Any] = field(default_factory=dict)
    figure: dict[str, Any] = field(default_factory=dict)
    description: str = ""
    path: Path | None = None

    def __post_init__(self) -> None:
        for name, values in self.grid.items():
            if isinstance(values, dict):
                self._check_variants(name, values)
                continue
            if name not in RUN_FIELDS or name in ("seed", "hyperparams"):
                raise ValueError(f"{self.name}: unknown grid axis {name!r}; choose among {sorted(RUN_FIELDS)}")
            if not isinstance(values, list) or not values:
                raise ValueError(f"{self.name}: grid axis {name!r} needs a non-empty list of values")
        unknown = set(self.base) - RUN_FIELDS
        if unknown:
            raise ValueError(f"{self.name}: unknown base keys {sorted(unknown)}; choose among {sorted(RUN_FIELDS)}")
        for budget, values in self.budgets.items():
            if set(values) & self.grid_fields:
                raise ValueError(
                    f"{self.name}: budget {budget!r} may not set grid axes {sorted(set(values) & self.grid_fields)}"
                )
            if set(values) - BUDGET_KEYS:
                raise ValueError(f"{self.name}: budget {budget!r} has unknown keys {sorted(set(values) - BUDGET_KEYS)}")
            self._check_subgrid(budget, values.get("grid", {}))
        kind = self.figure.get("kind", "curves")
        if kind not in FIGURE_KINDS:
            raise ValueError(f"{self.name}: figure kind {kind!r} unknown; choose one of {FIGURE_KINDS}")

    def _check_variants(self, name: str, variants: dict[str, Any]) -> None:
        if name in RUN_FIELDS:
            raise ValueError(f"{self.name}: variant axis {name!r} may not be named like a RunConfig field")
        if not variants:
            raise ValueError(f"{self.name}: variant axis {name!r} needs at least one variant")
        for label, fields in variants.items():
            if "__" in str(label) or "/" in str(label):
                raise ValueError(f"{self.name}: variant name {label!r} of {name!r} may not hold '__' or '/'")
            if not isinstance(fields, dict) or not fields or set(fields) - (RUN_FIELDS - {"seed", "hyperparams"}):
                raise ValueError(
                    f"{self.name}: variant {label!r} of {name!r} needs a mapping of RunConfig fields, "
                    f"got {fields!r}; choose among {sorted(RUN_FIELDS - {'seed', 'hyperparams'})}"
                )

    def _check_subgrid(self, budget: str, subgrid: dict[str, Any]) -> None:
        """A budget's ``grid`` keeps, per axis, some of the config's values (or variant names)."""
        if not isinstance(subgrid, dict):
            raise ValueError(f"{self.name}: budget {budget!r} grid must map axes to lists of values, got {subgrid!r}")
        for name, kept in subgrid.items():
            if name not in self.grid:
                raise ValueError(
                    f"{self.name}: budget {budget!r} grid axis {name!r} unknown; choose among {list(self.grid)}"
                )
            allowed = [label for label, _ in self.axis_values(name)]
            if not isinstance(kept, list) or not kept or any(value not in allowed for value in kept):
                raise ValueError(
                    f"{self.name}: budget {budget!r} grid axis {name!r} needs a non-empty list of values among "
                    f"{allowed}, got {kept!r}"
                )

    @property
    def grid_fields(self) -> set[str]:
        """The RunConfig fields the grid sets (an axis's own name, or the fields of its variants)."""
        fields: set[str] = set()
        for name, values in self.grid.items():
            fields |= {key for variant in values.values() for key in variant} if isinstance(values, dict) else {name}
        return fields

    def axis_values(self, name: str, keep: list[Any] | None = None) -> list[tuple[Any, dict[str, Any]]]:
        """An axis as (value or variant name, RunConfig fields it sets) pairs, only those in ``keep`` if given."""
        values = self.grid[name]
        pairs = list(values.items()) if isinstance(values, dict) else [(value, {name: value}) for value in values]
        return pairs if keep is None else [(label, fields) for label, fields in pairs if label in keep]

    def select(self, only: dict[str, list[str]]) -> dict[str, list[Any]]:
        """The grid values named by ``only`` (axis -> values as text, e.g. from ``--only task=hammer-v3``).

        :raises ValueError: for an axis or a value the grid does not have, listing the valid ones
        """
        selected = {}
        for name, texts in only.items():
            if name not in self.grid:
                raise ValueError(f"{self.name}: --only axis {name!r} unknown; choose among {list(self.grid)}")
            labels = {str(label): label for label, _ in self.axis_values(name)}
            unknown = [text for text in texts if text not in labels]
            if unknown or not texts:
                raise ValueError(f"{self.name}: --only {name}={','.join(texts)}: choose values among {list(labels)}")
            selected[name] = [labels[text] for text in texts]
        return selected

    def expand(self, budget: str, only: dict[str, list[Any]] | None = None) -> list[Cell]:
        """Every grid point x seed at ``budget`` (``smoke``, ``paper``, ...), as validated RunConfigs.

        :param only: keep only these values of some axes (:meth:`select`), within the budget's own sub-grid
        """
        if budget not in self.budgets:
            raise ValueError(f"{self.name}: unknown budget {budget!r}; choose one of {sorted(self.budgets)}")
        scale = dict(self.budgets[budget])
        seeds = int(scale.pop("seeds", 1))
        hyperparams = {**self.base.get("hyperparams", {}), **scale.pop("hyperparams", {})}
        subgrid = dict(scale.pop("grid", {}))  # a copy: `only` must not narrow the budget itself
        for name, kept in (only or {}).items():
            subgrid[name] = [label for label in subgrid.get(name, kept) if label in kept]
        names = list(self.grid)
        cells = []
        for values in itertools.product(*(self.axis_values(name, subgrid.get(name)) for name in names)):
            params = tuple((name, label) for name, (label, _) in zip(names, values, strict=True))
            fields = {key: value for _, variant in values for key, value in variant.items()}
            for seed in range(seeds):
                config = RunConfig(**{**self.base, **scale, **fields, "seed": seed, "hyperparams": hyperparams})
                cells.append(Cell(params, seed, config))
        return cells


def load_study(path: str | Path) -> StudyConfig:
    """Read a study config file."""
    path = Path(path)
    with path.open() as f:
        data = yaml.safe_load(f)
    if not isinstance(data, dict) or "grid" not in data or "budgets" not in data:
        raise ValueError(f"{path}: a study config needs at least `grid` and `budgets`")
    data.setdefault("name", path.stem)
    return StudyConfig(**data, path=path)
