"""Scenario files: every parameter of an experiment, and the rule that set it, in one YAML.

Sections use the nodes' parameter names (`controller`, `plant`, `vibration`), so a scenario
is also what the launcher turns into a ROS parameter file. `base: <name>` starts from another
scenario and overrides it (e.g. `paper-static` is `paper-vibration` without vibration).
`rules` says for each parameter which design rule or measurement set it; `calibration`
names the two values fixed by a PID figure of the paper.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path
from typing import Any, Literal

import yaml

from fsm_analysis.errors import ScenarioError
from fsm_control import ConfigError, ControllerConfig
from fsm_control.parameters import config_from_params
from fsm_plant_sim import PlantConfig, PlantError
from fsm_plant_sim.parameters import plant_config_from_params
from fsm_vibration import VibrationConfig, VibrationError
from fsm_vibration.parameters import vibration_config_from_params

Condition = Literal['static', 'vibration']


@dataclass(frozen=True, kw_only=True)
class Scenario:
    """A complete, validated experiment definition."""

    name: str
    description: str = ''
    condition: Condition = 'vibration'
    duration_s: float = 10.0
    settle_s: float = 1.0
    seeds: tuple[int, ...] = (0, 1, 2)
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    plant: PlantConfig = field(default_factory=PlantConfig)
    vibration: VibrationConfig | None = None
    rules: Mapping[str, str] = field(default_factory=dict)
    calibration: Mapping[str, Any] = field(default_factory=dict)
    #: The flat sections as written (after `base` merging), for parameter files.
    params: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    path: str = ''

    def __post_init__(self) -> None:
        if self.condition not in ('static', 'vibration'):
            msg = f"condition must be 'static' or 'vibration', got {self.condition!r}"
            raise ScenarioError(msg)
        if not (math.isfinite(self.duration_s) and self.duration_s > 0):
            msg = f'duration_s must be > 0, got {self.duration_s}'
            raise ScenarioError(msg)
        if not (math.isfinite(self.settle_s) and 0 <= self.settle_s < self.duration_s):
            msg = f'settle_s must be in [0, duration_s), got {self.settle_s}'
            raise ScenarioError(msg)
        if not self.seeds:
            msg = 'a scenario needs at least one seed'
            raise ScenarioError(msg)
        if self.condition == 'vibration' and self.vibration is None:
            msg = f'scenario {self.name!r}: condition vibration needs a vibration section'
            raise ScenarioError(msg)

    @property
    def dt(self) -> float:
        """Control period [s]."""
        return self.controller.loop.dt

    @property
    def n_steps(self) -> int:
        """Samples in the run."""
        return round(self.duration_s / self.dt)

    @property
    def n_settle(self) -> int:
        """Samples discarded before the metrics."""
        return round(self.settle_s / self.dt)

    def with_(self, **changes: Any) -> Scenario:
        """A modified copy (validated)."""
        return replace(self, **changes)


def scenario_dir() -> Path:
    """Folder of the bundled scenarios."""
    return Path(str(resources.files('fsm_analysis') / 'scenarios'))


def list_scenarios() -> list[str]:
    """Names of the bundled scenarios."""
    return sorted(p.stem for p in scenario_dir().glob('*.yaml'))


def read_mapping(path: Path, what: str) -> dict[str, Any]:
    """The YAML mapping in `path` (`what` names it in the errors, e.g. 'a scenario')."""
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        msg = f'{path}: not valid YAML: {exc}'
        raise ScenarioError(msg) from exc
    if not isinstance(data, dict):
        msg = f'{path}: {what} is a mapping, got {type(data).__name__}'
        raise ScenarioError(msg)
    return data


def _read(name_or_path: str | Path, seen: tuple[str, ...] = ()) -> dict[str, Any]:
    path = Path(name_or_path)
    if not path.suffix:
        path = scenario_dir() / f'{name_or_path}.yaml'
    if not path.is_file():
        msg = f'no scenario {str(name_or_path)!r} (bundled: {", ".join(list_scenarios())})'
        raise ScenarioError(msg)
    data = read_mapping(path, 'a scenario')
    data['path'] = str(path)
    base = data.pop('base', None)
    if base is None:
        return data
    if str(base) in seen:
        msg = f'{path}: circular base {base!r}'
        raise ScenarioError(msg)
    merged = _read(base if Path(str(base)).suffix else str(base), (*seen, str(base)))
    for key, value in data.items():
        if isinstance(value, dict) and isinstance(merged.get(key), dict):
            merged[key] = {**merged[key], **value}
        else:
            merged[key] = value
    return merged


def load_scenario(name_or_path: str | Path) -> Scenario:
    """Load and validate a bundled scenario (by name) or a scenario file."""
    data = _read(name_or_path)
    known = {
        'name',
        'description',
        'condition',
        'duration_s',
        'settle_s',
        'seeds',
        'controller',
        'plant',
        'vibration',
        'rules',
        'calibration',
        'path',
    }
    unknown = set(data) - known
    if unknown:
        msg = f'{data["path"]}: unknown key(s) {", ".join(sorted(unknown))}'
        raise ScenarioError(msg)
    ctl = dict(data.get('controller') or {})
    plant = dict(data.get('plant') or {})
    vib = data.get('vibration')
    try:
        controller = config_from_params(ctl)
        plant_cfg = plant_config_from_params(plant)
        vibration = None if vib is None else vibration_config_from_params(dict(vib))
        return Scenario(
            name=str(data.get('name', Path(data['path']).stem)),
            description=str(data.get('description', '')).strip(),
            condition=data.get('condition', 'vibration'),
            duration_s=float(data.get('duration_s', 10.0)),
            settle_s=float(data.get('settle_s', 1.0)),
            seeds=tuple(int(s) for s in data.get('seeds', (0, 1, 2))),
            controller=controller,
            plant=plant_cfg,
            vibration=vibration,
            rules=dict(data.get('rules') or {}),
            calibration=dict(data.get('calibration') or {}),
            params={'controller': ctl, 'plant': plant, 'vibration': dict(vib or {})},
            path=data['path'],
        )
    except (ConfigError, PlantError, VibrationError) as exc:
        msg = f'{data["path"]}: {exc}'
        raise ScenarioError(msg) from exc
