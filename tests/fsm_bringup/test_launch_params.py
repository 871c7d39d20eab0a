"""fsm-launch's reading of a user parameter file: typos are named, bad YAML is one line."""

from __future__ import annotations

from pathlib import Path

import pytest

from fsm_bringup.launch import params_warnings
from fsm_bringup.paramfile import read_ros_yaml


def test_a_misspelt_node_or_parameter_is_named(tmp_path: Path) -> None:
    path = tmp_path / 'p.yaml'
    path.write_text(
        '/fsm/controllr:\n  ros__parameters:\n    mode: arc\n'
        '/fsm/controller:\n  ros__parameters:\n    arc:\n      kk: 1.0\n      k: 0.5\n'
        '    use_sim_time: true\n'
        '/**:\n  ros__parameters:\n    anything: 1\n'
    )
    warnings = params_warnings(read_ros_yaml(path))
    assert len(warnings) == 2
    assert "no node 'controllr' in the graph" in warnings[0]
    assert "controller has no parameter 'arc.kk' (did you mean 'arc.k'?)" in warnings[1]


def test_every_documented_parameter_is_known(tmp_path: Path) -> None:
    path = tmp_path / 'p.yaml'
    path.write_text(
        '/fsm/plant_sim:\n  ros__parameters:\n    duration_s: 1.0\n    resonance_hz: [200.0]\n'
        '/fsm/vibration:\n  ros__parameters:\n    gain: 2.0\n'
        '/fsm/analysis:\n  ros__parameters:\n    output: x\n'
    )
    assert params_warnings(read_ros_yaml(path)) == []


def test_bad_yaml_is_one_line_with_the_place(tmp_path: Path) -> None:
    path = tmp_path / 'bad.yaml'
    path.write_text('a: [1\n')
    with pytest.raises(ValueError, match=r'bad.yaml: not valid YAML \(line 2, column 1\)') as exc:
        read_ros_yaml(path)
    assert '\n' not in str(exc.value)
