"""`fsm-bag info` / `fsm-bag recover`: output on good bags, one-line errors on bad input."""

from __future__ import annotations

import json
import sqlite3
import subprocess
import sys
from pathlib import Path

import pytest

from fsm_bag import BagWriterOptions
from fsm_bag.cli import main

FSM_BAG = Path(sys.executable).with_name('fsm-bag')


def _run(capsys, *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def _assert_one_line_error(code: int, err: str, pattern: str) -> None:
    assert code != 0
    assert 'Traceback' not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith('fsm-bag: error: '), err
    assert pattern in lines[0], err


@pytest.fixture(scope='module')
def good_bag(tmp_path_factory, kit):
    path = tmp_path_factory.mktemp('cli') / 'run'
    kit.write_bag(path, kit.make_stream(250), BagWriterOptions(max_file_duration_s=0.025))
    return path


def test_info_prints_topics_counts_rates_and_files(capsys, good_bag, kit):
    code, out, err = _run(capsys, 'info', str(good_bag))
    assert code == 0
    assert err == ''
    assert 'Files:             run_0.mcap' in out
    assert 'run_1.mcap' in out
    assert 'Storage id:        mcap' in out
    assert 'ROS Distro:        jazzy' in out
    assert 'Compression:       zstd (MCAP chunks)' in out
    assert 'Duration:          0.049' in out
    assert 'Messages:' in out
    assert 'Bag size:' in out
    assert 'Start:' in out
    assert 'End:' in out
    for topic, msgtype in kit.TYPES.items():
        assert f'Topic: {topic} | Type: {msgtype} | Count: ' in out
    assert 'Topic: /fsm/measured | Type: geometry_msgs/msg/Vector3Stamped | Count: 250 | ' in out
    assert 'Rate: 5000.0 Hz' in out


def test_info_json(capsys, good_bag, kit):
    code, out, _ = _run(capsys, 'info', '--json', str(good_bag))
    assert code == 0
    doc = json.loads(out)
    assert doc['message_count'] == sum(t['count'] for t in doc['topics'])
    assert [Path(f['path']).name for f in doc['files']] == ['run_0.mcap', 'run_1.mcap']
    assert {t['name']: t['type'] for t in doc['topics']} == kit.TYPES
    assert doc['chunk_compression'] == ['zstd']


def test_info_on_a_single_mcap_file(capsys, good_bag):
    code, out, _ = _run(capsys, 'info', str(good_bag / 'run_0.mcap'))
    assert code == 0
    assert 'Metadata:          none (bare MCAP)' in out


def test_recover_then_info(capsys, tmp_path, good_bag):
    bag = tmp_path / 'cut'
    bag.mkdir()
    for f in good_bag.iterdir():
        (bag / f.name).write_bytes(f.read_bytes())
    last = bag / 'run_1.mcap'
    last.write_bytes(last.read_bytes()[:-3000])
    code, _, err = _run(capsys, 'info', str(bag))
    _assert_one_line_error(
        code,
        err,
        "is truncated: no MCAP footer/summary (the recorder was killed, or is still writing); 'fsm-bag recover' rebuilds the bag",
    )
    code, out, err = _run(capsys, 'recover', str(bag), '--out', str(tmp_path / 'fixed'))
    assert code == 0
    assert err == ''
    assert 'run_0.mcap: complete' in out
    assert 'run_1.mcap: rebuilt' in out
    assert 'recovered' in out
    code, out, _ = _run(capsys, 'info', str(tmp_path / 'fixed'))
    assert code == 0
    assert 'run_1.mcap' in out
    code, out, _ = _run(capsys, 'recover', str(tmp_path / 'fixed'))
    assert code == 0
    assert 'already complete' in out


def _bad_inputs(tmp_path: Path) -> dict[str, tuple[Path, str]]:
    """One bad input per directory: (path to pass, what the error must say)."""

    def place(name: str) -> Path:
        directory = tmp_path / name.replace(' ', '_')
        directory.mkdir()
        return directory

    text = place('text file') / 'notes.txt'
    text.write_text('hello\n')
    ros1 = place('ros1 bag') / 'old.bag'
    ros1.write_bytes(b'#ROSBAG V2.0\nE\x00\x00\x00' + bytes(100))
    zero_dir = place('zero')
    (zero_dir / 'zero_0.mcap').write_bytes(b'')
    db3 = place('db') / 'db_0.db3'
    sqlite3.connect(db3).execute('create table t(x)').connection.close()
    bad_yaml = place('bad yaml')
    (bad_yaml / 'metadata.yaml').write_text('rosbag2_bagfile_information: [unclosed\n')
    not_meta = place('not meta')
    (not_meta / 'metadata.yaml').write_text('just: a mapping\n')
    sqlite_meta = place('sqlite meta')
    (sqlite_meta / 'metadata.yaml').write_text(
        'rosbag2_bagfile_information:\n  version: 9\n  storage_identifier: sqlite3\n'
        '  duration: {nanoseconds: 0}\n  starting_time: {nanoseconds_since_epoch: 0}\n'
        '  message_count: 0\n  relative_file_paths: [x_0.db3]\n'
    )
    short = place('short') / 'short.mcap'
    short.write_bytes(b'\x89MCA')
    foreign = place('foreign')
    (foreign / 'x.mcap').write_text('not an mcap\n')
    return {
        'missing': (tmp_path / 'nope', 'no such file or directory'),
        'empty dir': (place('empty dir'), 'not a rosbag2 MCAP bag'),
        'text file': (text, 'not an MCAP file'),
        'ros1 bag': (ros1, 'ROS 1 bag'),
        'zero-byte mcap': (zero_dir, 'empty (0 bytes)'),
        'sqlite file': (db3, 'SQLite3'),
        'bad yaml': (bad_yaml, 'not valid YAML'),
        'not metadata': (not_meta, 'not rosbag2 metadata'),
        'sqlite bag': (sqlite_meta, "storage 'sqlite3' is not supported"),
        'truncated header': (short, 'truncated'),
        'foreign mcap': (foreign, 'not an MCAP file'),
    }


def test_bad_inputs_give_one_line_errors(capsys, tmp_path):
    for name, (path, pattern) in _bad_inputs(tmp_path).items():
        code, out, err = _run(capsys, 'info', str(path))
        _assert_one_line_error(code, err, pattern)
        assert out == '', name


def test_recover_bad_inputs_give_one_line_errors(capsys, tmp_path):
    cases = _bad_inputs(tmp_path)
    expect = {
        'missing': 'no such file',
        'empty dir': 'no .mcap files',
        'text file': 'no .mcap files',  # its directory holds no bag
        'zero-byte mcap': 'nothing to recover',
        'foreign mcap': 'not an MCAP file',
    }
    for name, pattern in expect.items():
        code, _, err = _run(capsys, 'recover', str(cases[name][0]))
        _assert_one_line_error(code, err, pattern)


def test_usage_errors(capsys):
    for argv in ([], ['info'], ['frobnicate', 'x'], ['info', 'a', '--bogus']):
        code, _, err = _run(capsys, *argv)
        assert code == 2
        _assert_one_line_error(code, err, 'see fsm-bag --help')
    with pytest.raises(SystemExit) as exc:
        main(['--help'])
    assert exc.value.code == 0
    assert 'recover' in capsys.readouterr().out


def test_console_script_never_prints_a_traceback(tmp_path, good_bag):
    assert FSM_BAG.is_file()
    ok = subprocess.run([str(FSM_BAG), 'info', str(good_bag)], capture_output=True, text=True)
    assert ok.returncode == 0
    assert 'Topic information:' in ok.stdout
    for path, pattern in _bad_inputs(tmp_path).values():
        bad = subprocess.run([str(FSM_BAG), 'info', str(path)], capture_output=True, text=True)
        assert bad.returncode == 1
        assert 'Traceback' not in bad.stderr
        assert bad.stderr.count('\n') == 1
        assert pattern in bad.stderr
