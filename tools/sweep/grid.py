"""A sweep's grid: ``--set key.path=v1,v2`` over a scenario file, times seeds; one run per cell.

Each run is named by its parameter values and seed, so a finished run (its summary.json exists)
is found again and not rerun. The edited scenario is validated like any scenario file.
"""

from __future__ import annotations

import copy
import itertools
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from adacov.runtime.config import ConfigError, load_yaml
from adacov.tools.sim.scenario import load_scenario, scenario_path


@dataclass(frozen=True)
class RunSpec:
    """One cell of the grid: parameter values (key path -> value) and a seed."""

    values: tuple[tuple[str, Any], ...]
    seed: int

    @property
    def name(self) -> str:
        parts = [f"{key.split('.')[-1]}={_token(v)}" for key, v in self.values]
        return "_".join([*parts, f"seed={self.seed}"])


def _token(value: Any) -> str:
    return re.sub(r"[^A-Za-z0-9.+-]", "-", str(value))


def parse_set(text: str) -> tuple[str, list[Any]]:
    """``coverage.estimator.delta=1,0.1,0.01`` -> (path, [1, 0.1, 0.01]) (YAML scalars)."""
    key, sep, raw = text.partition("=")
    if not sep or not key.strip() or not raw.strip():
        raise ConfigError("--set", f"expected KEY.PATH=V1,V2,..., got {text!r}")
    values = [yaml.safe_load(v) for v in raw.split(",") if v.strip()]
    return key.strip(), values


def parse_seeds(text: str) -> list[int]:
    """``0-9`` or ``0,3,7`` -> the seeds."""
    try:
        if "-" in text.strip("-"):
            lo, hi = (int(x) for x in text.split("-", 1))
            return list(range(lo, hi + 1))
        return [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise ConfigError("--seeds", f"expected FIRST-LAST or a comma list, got {text!r}") from None


def grid(sets: list[tuple[str, list[Any]]], seeds: list[int]) -> list[RunSpec]:
    """Every combination of the parameter values, for every seed."""
    keys = [k for k, _ in sets]
    combos = itertools.product(*[vals for _, vals in sets]) if sets else [()]
    return [
        RunSpec(tuple(zip(keys, combo, strict=True)), seed) for combo in combos for seed in seeds
    ]


def edited(base: dict[str, Any], values: tuple[tuple[str, Any], ...]) -> dict[str, Any]:
    """The scenario document with each key path set (the path must exist up to its parent)."""
    doc = copy.deepcopy(base)
    for path, value in values:
        node = doc
        parts = path.split(".")
        for i, part in enumerate(parts[:-1]):
            if not isinstance(node.get(part), dict):
                raise ConfigError(".".join(parts[: i + 1]), "no such section in the scenario")
            node = node[part]
        node[parts[-1]] = value
    return doc


def write_scenario(scenario: str, spec: RunSpec, out: Path) -> Path:
    """DIR/<run>/scenario.yaml: the scenario with the run's values, checked by the loader."""
    doc = edited(load_yaml(scenario_path(scenario)), spec.values)
    path = out / spec.name / "scenario.yaml"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    load_scenario(str(path))  # a bad value is a config error before anything runs
    return path
