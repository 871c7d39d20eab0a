"""fsm-demo refuses an output directory that holds an earlier run, before writing anything."""

from __future__ import annotations

from pathlib import Path

import pytest

from fsm_bringup.demo import main


@pytest.mark.parametrize('existing', ['bag', 'logs', 'report.md'])
def test_an_earlier_run_is_not_overwritten(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], existing: str
) -> None:
    earlier = tmp_path / existing
    if existing.endswith('.md'):
        earlier.write_text('earlier report')
    else:
        earlier.mkdir()
        (earlier / 'keep.txt').write_text('earlier')
    before = sorted(p.relative_to(tmp_path) for p in tmp_path.rglob('*'))
    assert main(['--quick', '--out', str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert 'already holds a run' in err
    assert existing in err
    assert sorted(p.relative_to(tmp_path) for p in tmp_path.rglob('*')) == before
