"""Packaging promises: colcon builds every ament_python package, each has its ament files."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = (
    'fsm_msgs_py',
    'fsm_runtime',
    'fsm_bag',
    'fsm_control',
    'fsm_plant_sim',
    'fsm_vibration',
    'fsm_analysis',
    'fsm_bringup',
)
EXECUTABLES = {
    'fsm_msgs_py': (),
    'fsm_runtime': (),
    'fsm_bag': ('bag',),
    'fsm_control': ('controller',),
    'fsm_plant_sim': ('plant_sim',),
    'fsm_vibration': ('vibration_source',),
    'fsm_analysis': ('analysis', 'replay', 'experiment', 'analyze', 'sysid'),
    'fsm_bringup': ('launch', 'ctl', 'demo', 'foxglove_bridge'),
}


@pytest.mark.slow
def test_colcon_build_installs_every_package(tmp_path: Path) -> None:
    colcon = Path(sys.executable).parent / 'colcon'
    assert colcon.exists(), 'colcon-core is a dev dependency'
    src = tmp_path / 'ws' / 'src'
    src.mkdir(parents=True)
    for pkg in PACKAGES:
        shutil.copytree(
            ROOT / pkg,
            src / pkg,
            ignore=shutil.ignore_patterns('__pycache__', '*.egg-info', 'build'),
        )
    env = {k: v for k, v in os.environ.items() if not k.startswith(('AMENT_', 'COLCON_'))}
    proc = subprocess.run(
        [str(colcon), 'build'],
        cwd=tmp_path / 'ws',
        capture_output=True,
        text=True,
        timeout=600,
        env=env,
        check=False,
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    install = tmp_path / 'ws' / 'install'
    for pkg in PACKAGES:
        assert (install / pkg / 'share' / pkg / 'package.xml').is_file()
        assert (
            install / pkg / 'share' / 'ament_index' / 'resource_index' / 'packages' / pkg
        ).is_file()
        for exe in EXECUTABLES[pkg]:
            path = install / pkg / 'lib' / pkg / exe
            assert path.is_file(), f'ros2 run {pkg} {exe} would not find {path}'
            assert os.access(path, os.X_OK)
    assert list(
        (install / 'fsm_analysis' / 'share' / 'fsm_analysis' / 'scenarios').glob('paper-*.yaml')
    )
    # an installed entry point really runs from the install space
    site = sorted(str(p) for p in install.glob('*/lib/python3*/site-packages'))
    run = subprocess.run(
        [str(install / 'fsm_bringup' / 'lib' / 'fsm_bringup' / 'ctl'), '--help'],
        capture_output=True,
        text=True,
        timeout=60,
        env={**env, 'PYTHONPATH': os.pathsep.join(site)},
        check=False,
    )
    assert run.returncode == 0, run.stderr
    assert 'fsm-ctl' in run.stdout or 'usage' in run.stdout.lower()


def test_every_package_has_the_ament_files() -> None:
    for pkg in PACKAGES:
        base = ROOT / pkg
        for rel in (
            'package.xml',
            'setup.py',
            'setup.cfg',
            f'resource/{pkg}',
            f'{pkg}/__init__.py',
            f'{pkg}/py.typed',
        ):
            assert (base / rel).exists(), f'{pkg}/{rel} missing'
        cfg = (base / 'setup.cfg').read_text()
        assert f'install_scripts=$base/lib/{pkg}' in cfg
    for forbidden in ('setup.py', 'setup.cfg', 'package.xml'):
        assert not (ROOT / forbidden).exists(), (
            f'no {forbidden} at the root: pyproject.toml installs everything'
        )


def test_parameter_reference_is_current() -> None:
    """docs/parameters.md is what `python -m fsm_bringup.paramdoc` prints now."""
    from fsm_bringup.paramdoc import render

    assert (ROOT / 'docs' / 'parameters.md').read_text() == render(), (
        'regenerate: python -m fsm_bringup.paramdoc > docs/parameters.md'
    )


def test_readme_topic_table_is_current() -> None:
    """The README's topic table (names, types, publishers, QoS) is the contract's today."""
    from fsm_bringup.paramdoc import with_readme_table
    from fsm_msgs_py import topics

    text = (ROOT / 'README.md').read_text()
    assert with_readme_table(text) == text, (
        'regenerate: python -m fsm_bringup.paramdoc --readme README.md'
    )
    for spec in topics.ALL_TOPICS:
        assert f'| `{spec.name}` | ' in text


def _console_scripts() -> list[str]:
    import tomllib

    return sorted(tomllib.loads((ROOT / 'pyproject.toml').read_text())['project']['scripts'])


@pytest.mark.slow
@pytest.mark.parametrize('script', _console_scripts())
def test_every_executable_answers_help(script: str) -> None:
    # a node too: it takes only ROS arguments, and --help must not start it
    proc = subprocess.run(
        [str(Path(sys.executable).parent / script), '--help'],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert 'usage:' in proc.stdout
    assert 'ready:' not in proc.stdout + proc.stderr  # no node was started


def test_constraints_pin_every_requirement_within_its_range() -> None:
    """`make` installs with constraints.txt: each of pyproject's requirements is pinned there,
    to a version its range admits (a requirement added without `make lock` fails here)."""
    import tomllib

    from packaging.requirements import Requirement
    from packaging.utils import canonicalize_name

    pins: dict[str, str] = {}
    for line in (ROOT / 'constraints.txt').read_text().splitlines():
        if line and not line.startswith('#'):
            name, _, version = line.partition('==')
            assert version, f'constraints.txt: {line!r} is not an exact pin'
            pins[canonicalize_name(name)] = version
    project = tomllib.loads((ROOT / 'pyproject.toml').read_text())['project']
    wanted = [*project['dependencies'], *project['optional-dependencies']['dev']]
    for text in wanted:
        req = Requirement(text)
        name = canonicalize_name(req.name)
        assert name in pins, f'constraints.txt does not pin {req.name} (run make lock)'
        assert req.specifier.contains(pins[name], prereleases=True), (
            f'constraints.txt pins {req.name}=={pins[name]} outside {req.specifier}'
        )
