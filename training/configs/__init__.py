"""The scenario configs shipped with the package, loadable by name: `--config circle`.

Each `<name>.yaml` here has the sections `scenario`, `env` (`curve_env.config.EnvConfig` keys),
`adapter` (`training.vec_env.AdapterOptions`), `train` (`training.train.Args`) and per-algorithm
hyperparameters (`ppo`, `sac`, `rllib`). They are package data (pyproject's
`[tool.setuptools.package-data]`), so the names work outside a checkout too.

    from training.configs import available, load_config
    load_config("circle")                      # the packaged circle.yaml
    load_config("my_runs/circle_fast.yaml")    # any file path
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path
from typing import Any

from curve_env.cli import read_mapping

SUFFIX = ".yaml"


def available() -> list[str]:
    """Names of the packaged configs, sorted."""
    return sorted(p.name.removesuffix(SUFFIX) for p in resources.files(__name__).iterdir()
                  if p.name.endswith(SUFFIX))


def load_config(spec: str, flag: str = "--config") -> dict[str, Any]:
    """The config `spec` names: a path to an existing file wins, else a packaged name
    (`circle` or `circle.yaml`). Raises ValueError (naming `flag`) when it is neither, or
    when the file is not a YAML or JSON mapping."""
    path = Path(spec)
    if path.exists():
        return read_mapping(path, f"{flag} {spec!r}")
    name = spec.removesuffix(SUFFIX)
    if name in available():
        with resources.as_file(resources.files(__name__) / f"{name}{SUFFIX}") as packaged:
            return read_mapping(packaged, f"{flag} {spec!r}")
    raise ValueError(f"{flag} {spec!r} is neither a file nor a packaged config "
                     f"({', '.join(available())})")
