"""The optional dependencies (extras) and the message of a missing one."""

# top-level module -> the extra that installs it
EXTRAS = {
    "rl_zoo3": "zoo",
    "optuna": "zoo",
    "sb3_contrib": "zoo",
    "ray": "ray",
    "pandas": "plots",
    "matplotlib": "plots",
    "rliable": "plots",
    "tabulate": "plots",
}


def missing_extra_message(error: ModuleNotFoundError) -> str | None:
    """What to install for a ``ModuleNotFoundError`` of an optional dependency; ``None`` for any other module."""
    module = (error.name or "").split(".")[0]
    if module not in EXTRAS:
        return None
    extra = EXTRAS[module]
    return f"this needs {module!r}, an optional dependency: pip install 'sb3-qtransformer[{extra}]'"
