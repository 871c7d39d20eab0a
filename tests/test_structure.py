"""The structure's promises (docs/architecture.md), checked on the code itself.

- every CDR byte rule is in `fsm_msgs_py.cdr`: no other module packs or unpacks bytes;
- one QoS table (`fsm_msgs_py.qos`): rclpy profiles are built only by its adapter;
- one parameter-spec type (`fsm_msgs_py.paramspec.ParamSpec`), used by every node;
- imports point down the layers, and no package imports another's private names;
- module names are unique, but for the few every package has with the same meaning;
- every `package.xml` declares what its package imports, and nothing it does not.
"""

from __future__ import annotations

import ast
import re
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: The layers, bottom first: a package may import only packages of its own or lower layers.
LAYERS = (
    ('fsm_msgs_py',),
    ('fsm_control', 'fsm_plant_sim', 'fsm_bag'),
    ('fsm_vibration',),  # the vibration node replays bags through fsm_bag
    ('fsm_analysis',),
    ('fsm_bringup',),
)
#: The node runtime sits between the contract and the nodes: only node modules import it.
RUNTIME = 'fsm_runtime'
PACKAGES = (*(p for layer in LAYERS for p in layer), RUNTIME)
#: Modules that talk ROS (rclpy, fsm_runtime); everything else is the pure core.
ROS_FACING = {'node.py', 'player_node.py', 'entry.py'}
#: The only homes of byte layouts: the CDR module, and the MCAP record framing of the bags.
BYTE_HOMES = {
    'fsm_msgs_py/fsm_msgs_py/cdr.py',
    'fsm_bag/fsm_bag/scanner.py',
    'fsm_bag/fsm_bag/bulk.py',
}
#: Module names every package may have, with one meaning each (`cli/` holds command verbs).
CONVENTIONAL = {'__init__', 'errors', 'entry', 'node', 'parameters', 'config'}


def _modules(*packages: str) -> list[Path]:
    return sorted(p for pkg in packages for p in (ROOT / pkg / pkg).rglob('*.py'))


def _rel(path: Path) -> str:
    return str(path.relative_to(ROOT))


def _tree(path: Path) -> ast.Module:
    return ast.parse(path.read_text(), filename=str(path))


def _imports(path: Path) -> list[tuple[str, list[str]]]:
    """(module, imported names) of every absolute import."""
    out = []
    for node in ast.walk(_tree(path)):
        if isinstance(node, ast.Import):
            out += [(a.name, []) for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.append((node.module, [a.name for a in node.names]))
    return out


def test_no_module_outside_the_cdr_module_packs_or_unpacks_bytes() -> None:
    # struct formats with a byte order, numpy dtypes with one ('<f8'): byte layouts
    layout = re.compile(r'^[<>!]\d*[xbBhHiIlLqQefd]+$|^[<>][iuf][1248]$')
    found = []
    for path in _modules(*PACKAGES):
        if _rel(path) in BYTE_HOMES:
            continue
        tree = _tree(path)
        specs = {
            id(n)
            for fv in ast.walk(tree)
            if isinstance(fv, ast.FormattedValue) and fv.format_spec is not None
            for n in ast.walk(fv.format_spec)
        }
        for node in ast.walk(tree):
            if id(node) in specs:
                continue
            if (
                isinstance(node, ast.Attribute)
                and isinstance(node.value, ast.Name)
                and node.value.id == 'struct'
                and node.attr != 'error'
            ):
                found.append(f'{_rel(path)}:{node.lineno} struct.{node.attr}')
            elif isinstance(node, ast.Attribute) and node.attr in ('frombuffer', 'tobytes'):
                found.append(f'{_rel(path)}:{node.lineno} .{node.attr}')
            elif (
                isinstance(node, ast.Constant)
                and isinstance(node.value, str)
                and layout.match(node.value)
            ):
                found.append(f'{_rel(path)}:{node.lineno} byte layout {node.value!r}')
    assert not found, 'byte layouts outside fsm_msgs_py/cdr.py:\n' + '\n'.join(found)


def _calls(path: Path, name: str) -> list[int]:
    return [
        node.lineno
        for node in ast.walk(_tree(path))
        if isinstance(node, ast.Call)
        and (
            (isinstance(node.func, ast.Name) and node.func.id == name)
            or (isinstance(node.func, ast.Attribute) and node.func.attr == name)
        )
    ]


def test_one_qos_table() -> None:
    rclpy_profiles = {
        _rel(p): lines for p in _modules(*PACKAGES) if (lines := _calls(p, 'QoSProfile'))
    }
    assert set(rclpy_profiles) == {'fsm_runtime/fsm_runtime/qos_profiles.py'}, rclpy_profiles
    rows = {_rel(p): lines for p in _modules(*PACKAGES) if (lines := _calls(p, 'QosPolicy'))}
    assert set(rows) <= {
        'fsm_msgs_py/fsm_msgs_py/qos.py',
        'fsm_runtime/fsm_runtime/qos_profiles.py',
    }
    for path in _modules(*PACKAGES):
        text = path.read_text()
        for policy in ('HistoryPolicy', 'ReliabilityPolicy', 'DurabilityPolicy'):
            if policy in text:
                assert _rel(path) == 'fsm_runtime/fsm_runtime/qos_profiles.py', (
                    f'{_rel(path)} names rclpy.{policy}: take the profile from fsm_runtime.qos_profiles'
                )
    # the rclpy profiles and the bag's are the same rows
    from fsm_bag.stored_qos import contract_qos, qos_from_rclpy
    from fsm_msgs_py.topics import ALL_TOPICS
    from fsm_runtime import qos_profiles

    for spec in ALL_TOPICS:
        assert qos_from_rclpy(qos_profiles.publisher_qos(spec)) == contract_qos(spec.qos)


def test_one_parameter_spec_type() -> None:
    from fsm_bringup.paramdoc import node_specs
    from fsm_msgs_py.paramspec import ParamSpec

    spec_like = []
    for path in _modules(*PACKAGES):
        for node in ast.walk(_tree(path)):
            if isinstance(node, ast.ClassDef):
                fields = {
                    s.target.id
                    for s in node.body
                    if isinstance(s, ast.AnnAssign) and isinstance(s.target, ast.Name)
                }
                if {'default', 'description'} <= fields or {'min', 'max', 'description'} <= fields:
                    spec_like.append(f'{_rel(path)}:{node.name}')
    assert spec_like == ['fsm_msgs_py/fsm_msgs_py/paramspec.py:ParamSpec'], spec_like
    for node, specs in node_specs().items():
        assert specs, node
        assert all(type(s) is ParamSpec for s in specs), node
        names = [s.name for s in specs]
        assert len(names) == len(set(names)), f'{node} declares a parameter twice'


def _layer(pkg: str) -> int:
    return next(i for i, layer in enumerate(LAYERS) if pkg in layer)


@pytest.mark.parametrize('pkg', PACKAGES)
def test_imports_point_down_and_never_at_private_names(pkg: str) -> None:
    bad = []
    for path in _modules(pkg):
        ros_facing = path.name in ROS_FACING or pkg in (RUNTIME, 'fsm_bringup')
        for module, names in _imports(path):
            top = module.split('.')[0]
            if not top.startswith('fsm_') or top == pkg:
                continue
            where = f'{_rel(path)} imports {module}'
            if top == RUNTIME:
                if not ros_facing:
                    bad.append(f'{where}: only nodes use the node runtime')
            elif pkg == RUNTIME:
                if top != 'fsm_msgs_py':
                    bad.append(f'{where}: the runtime sits on the contract only')
            elif _layer(top) > _layer(pkg):
                bad.append(f'{where}: an import up the layers')
            private = [n for n in names if n.startswith('_')]
            if private or any(part.startswith('_') for part in module.split('.')[1:]):
                bad.append(f'{where} {private}: a private name of another package')
    assert not bad, '\n'.join(bad)


@pytest.mark.parametrize('pkg', [p for p in PACKAGES if p not in (RUNTIME, 'fsm_bringup')])
def test_the_core_never_imports_rclpy(pkg: str) -> None:
    # message packages are fine in the contract's converters (fsm_msgs_py.convert) only
    ros = {'rclpy', 'rosgraph_msgs', 'diagnostic_msgs', 'rcl_interfaces', 'builtin_interfaces'}
    msgs = {'geometry_msgs', 'sensor_msgs', 'std_msgs'}
    for path in _modules(pkg):
        if path.name in ROS_FACING:
            continue
        tops = {m.split('.')[0] for m, _ in _imports(path)}
        allowed = (
            msgs | {'builtin_interfaces', 'rosgraph_msgs'} if path.name == 'convert.py' else ()
        )
        bad = {t for t in tops if (t in ros or t in msgs) and t not in allowed}
        assert not bad, f'{_rel(path)} imports {bad}: the core must stay ROS-free'


def test_module_names_are_unique() -> None:
    seen: dict[str, list[str]] = {}
    for path in _modules(*PACKAGES):
        if path.parent.name == 'cli' or path.stem in CONVENTIONAL:
            continue
        seen.setdefault(path.stem, []).append(_rel(path))
    for path in (ROOT / pkg / pkg for pkg in PACKAGES):
        for sub in path.rglob('*/'):
            if (sub / '__init__.py').exists() and sub.name != 'cli':
                seen.setdefault(sub.name, []).append(_rel(sub))
    twice = {name: where for name, where in seen.items() if len(where) > 1}
    assert not twice, twice


#: Import name -> the key a package.xml declares it by (rosdep keys; ROS packages as named).
ROSDEP = {
    'numpy': 'python3-numpy',
    'scipy': 'python3-scipy',
    'yaml': 'python3-yaml',
    'matplotlib': 'python3-matplotlib',
    'zstandard': 'python3-zstandard',
    'lz4': 'python3-lz4',
    'mcap': 'python3-mcap-pip',
    'rosbags': 'python3-rosbags-pip',
    'dask': 'python3-dask',
    'distributed': 'python3-distributed',
    'numba': 'python3-numba',
    'foxglove': 'python3-foxglove-sdk-pip',
}


def _declared(pkg: str) -> set[str]:
    root = ET.parse(ROOT / pkg / 'package.xml').getroot()
    assert root.findtext('name') == pkg
    return {e.text or '' for e in root.iter() if e.tag in ('exec_depend', 'depend')}


def _used(pkg: str) -> set[str]:
    stdlib = set(sys.stdlib_module_names) | {'__future__'}
    tops = {m.split('.')[0] for path in _modules(pkg) for m, _ in _imports(path)}
    return {ROSDEP.get(t, t) for t in tops if t not in stdlib and t != pkg}


@pytest.mark.parametrize('pkg', PACKAGES)
def test_package_xml_declares_what_the_package_imports(pkg: str) -> None:
    used = _used(pkg)
    declared = _declared(pkg)
    if pkg == 'fsm_msgs_py':
        # the converters import the contract's message types by name (convert.message_class)
        from fsm_msgs_py.topics import ALL_TOPICS

        used |= {spec.type.split('/')[0] for spec in ALL_TOPICS}
    assert used - declared == set(), f'{pkg}/package.xml misses {sorted(used - declared)}'
    assert declared - used == set(), f'{pkg}/package.xml declares unused {sorted(declared - used)}'


def test_pyproject_installs_every_package_and_dependency() -> None:
    import tomllib

    project = tomllib.loads((ROOT / 'pyproject.toml').read_text())
    where = project['tool']['setuptools']['packages']['find']['where']
    assert sorted(where) == sorted(PACKAGES)
    deps = ' '.join(project['project']['dependencies'])
    for name, key in ROSDEP.items():
        if any(key in _declared(pkg) for pkg in PACKAGES):
            pip = {'yaml': 'pyyaml'}.get(name, name)
            assert pip in deps, f'pyproject.toml does not install {pip}'
