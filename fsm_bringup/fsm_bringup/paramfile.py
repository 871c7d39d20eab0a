"""ROS 2 parameter files for the graph, from a scenario and/or a user file.

The files are standard `--ros-args --params-file` YAML: one key per fully qualified node
name (`/fsm/controller`), `ros__parameters` under it. A scenario's sections map directly
(controller -> controller, plant -> plant_sim, vibration -> vibration).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import yaml

from fsm_analysis.scenario import Scenario

NODES = ('plant_sim', 'vibration', 'controller', 'analysis')


#: Lock-step time stops whenever any process is descheduled, so the controller's watchdog
#: there guards against a dead plant, not a slow one (0.2 s, the node default, is for real
#: time and real mirrors).
LOCKSTEP_WATCHDOG_S = 2.0


def node_params(
    scenario: Scenario, *, mode: str | None = None, time_mode: str = 'lockstep'
) -> dict[str, dict[str, Any]]:
    """Parameters per node name for `scenario` (first seed)."""
    p = scenario.params
    seed = int(scenario.seeds[0])
    plant = {**dict(p.get('plant', {})), 'seed': seed}
    plant['rate_hz'] = float(p.get('controller', {}).get('rate_hz', 1.0 / scenario.dt))
    controller = dict(p.get('controller', {}))
    controller['mode'] = mode or scenario.controller.mode
    if time_mode == 'lockstep':
        controller.setdefault('watchdog_timeout', LOCKSTEP_WATCHDOG_S)
    vibration = dict(p.get('vibration', {}))
    vibration['rate_hz'] = plant['rate_hz']
    vibration['seed'] = seed
    if scenario.vibration is None:
        plant['disturbance'] = 'none'
        vibration['enabled'] = False
    return {'plant_sim': plant, 'vibration': vibration, 'controller': controller, 'analysis': {}}


def _clean(value: Any) -> Any:
    if isinstance(value, tuple):
        return [_clean(v) for v in value]
    if isinstance(value, list):
        return [
            float(v) if isinstance(v, int) and not isinstance(v, bool) else _clean(v) for v in value
        ]
    return value


def to_ros_yaml(per_node: Mapping[str, Mapping[str, Any]], namespace: str) -> str:
    """The `--params-file` text."""
    ns = '/' + namespace.strip('/') if namespace.strip('/') else ''
    doc = {
        f'{ns}/{node}': {'ros__parameters': {k: _clean(v) for k, v in params.items()}}
        for node, params in per_node.items()
        if params
    }
    return yaml.safe_dump(doc, sort_keys=False, default_flow_style=None)


def read_ros_yaml(path: Path) -> dict[str, dict[str, Any]]:
    """A user parameter file -> node name (last path element, or '*' for wildcards) -> params."""
    try:
        data = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as exc:
        mark = getattr(exc, 'problem_mark', None)
        where = f' (line {mark.line + 1}, column {mark.column + 1})' if mark else ''
        problem = getattr(exc, 'problem', None) or type(exc).__name__
        msg = f'{path}: not valid YAML{where}: {problem}'
        raise ValueError(msg) from None
    if not isinstance(data, dict):
        msg = f'{path}: a ROS parameter file is a mapping of node names'
        raise ValueError(msg)
    out: dict[str, dict[str, Any]] = {}
    for key, body in data.items():
        if not isinstance(body, dict) or 'ros__parameters' not in body:
            msg = f'{path}: {key!r} has no ros__parameters'
            raise ValueError(msg)
        name = str(key).rstrip('/').rsplit('/', 1)[-1]
        out.setdefault(name, {}).update(_flatten(body['ros__parameters']))
    return out


def _flatten(d: Mapping[str, Any], prefix: str = '') -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flatten(v, f'{prefix}{k}.'))
        else:
            out[f'{prefix}{k}'] = v
    return out


def merge(
    base: Mapping[str, Mapping[str, Any]], over: Mapping[str, Mapping[str, Any]]
) -> dict[str, dict[str, Any]]:
    """Node-wise merge; '**' / '*' entries apply to every node."""
    out = {k: dict(v) for k, v in base.items()}
    for node, params in over.items():
        targets = list(out) if node in ('*', '**') else [node]
        for t in targets:
            out.setdefault(t, {}).update(params)
    return out
