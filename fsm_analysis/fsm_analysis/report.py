"""Tables, ratios and findings as terminal text, Markdown and JSON.

The JSON layout is shared by `fsm-experiment`, `fsm-analyze` and `fsm-demo`:
`tables.<condition>.<mode>.<max|mean|rms>` in urad, `paper` with the published values in the
same layout, `ratios`, and `findings`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

from fsm_analysis import paper
from fsm_analysis.replication import Finding

Tables = Mapping[str, Mapping[str, Mapping[str, float]]]
TITLES = {'static': 'Table 2: static conditions', 'vibration': 'Table 3: vibration conditions'}
LABELS = {'pid': 'PID', 'dob': 'PID+DOB', 'arc': 'PID+ARC'}


def label(mode: str) -> str:
    """The table label of a mode, or of <mode>+<feedforward> (e.g. 'PID+ARC, FF adaptive')."""
    law, _, ff = mode.partition('+')
    base = LABELS.get(law, law)
    return f'{base}, FF {ff}' if ff else base


def ratios(tables: Tables) -> dict[str, dict[str, float]]:
    """RMS ratios PID/ARC, DOB/ARC, PID/DOB per condition (where the modes exist)."""
    out: dict[str, dict[str, float]] = {}
    for cond, rows in tables.items():
        r: dict[str, float] = {}
        for a, b in (('pid', 'arc'), ('dob', 'arc'), ('pid', 'dob')):
            if a in rows and b in rows and rows[b]['rms'] > 0:
                r[f'{a}_over_{b}'] = rows[a]['rms'] / rows[b]['rms']
        out[cond] = r
    return out


def _order(tables: Tables) -> list[str]:
    """Paper conditions first, then any other key (scenario names) in given order."""
    return [c for c in paper.CONDITIONS if c in tables] + [
        c for c in tables if c not in paper.CONDITIONS
    ]


def _reference(cond: str) -> Mapping[str, Mapping[str, float]]:
    """Published rows to compare with: the paper's condition, or Table 3 for other vibration runs."""
    return paper.TABLES.get(cond, paper.TABLES['vibration'] if cond != 'static' else {})


def _fmt(v: float) -> str:
    return f'{v:9.3f}' if abs(v) < 1000 else f'{v:9.1f}'


def text_tables(tables: Tables) -> str:
    """Side-by-side tables for the terminal (model | paper, urad)."""
    lines = []
    # one label column for every table: a feedforward row's label is longer than the paper's
    width = max([8, *(len(label(mode)) for rows in tables.values() for mode in rows)])
    for cond in _order(tables):
        lines.append(f'{TITLES.get(cond, cond)} (urad; model | paper)')
        lines.append(f'  {"":{width}s}' + ''.join(f'{m.upper():>22s}' for m in paper.METRICS))
        for mode, row in tables[cond].items():
            pub = _reference(cond).get(mode)
            cells = ''
            for m in paper.METRICS:
                ref = f'{pub[m]:9.3f}' if pub else f'{"-":>9s}'
                cells += f'  {_fmt(row[m])} | {ref}'
            lines.append(f'  {label(mode):{width}s}{cells}')
        r = ratios({cond: tables[cond]})[cond]
        pr = ratios({cond: _reference(cond)})[cond]
        if r:
            lines.append(
                '  RMS ratios: '
                + ', '.join(
                    f'{k.replace("_over_", "/").upper()} {v:.2f} (paper {pr.get(k, math.nan):.2f})'
                    for k, v in r.items()
                )
            )
        lines.append('')
    return '\n'.join(lines)


def markdown_tables(tables: Tables) -> str:
    """The same tables as Markdown."""
    out = []
    for cond in _order(tables):
        out.append(f'### {TITLES.get(cond, cond)}\n')
        out.append(
            '| control | MAX model | MAX paper | MEAN model | MEAN paper | RMS model | RMS paper |'
        )
        out.append('|---|---:|---:|---:|---:|---:|---:|')
        for mode, row in tables[cond].items():
            pub = _reference(cond).get(mode, {})
            cells = ' | '.join(f'{row[m]:.3f} | {pub.get(m, math.nan):.3f}' for m in paper.METRICS)
            out.append(f'| {label(mode)} | {cells} |')
        r = ratios({cond: tables[cond]})[cond]
        pr = ratios({cond: _reference(cond)})[cond]
        if r:
            out.append('')
            out.append(
                'RMS ratios: '
                + ', '.join(
                    f'{k.replace("_over_", "/").upper()} **{v:.2f}** (paper {pr.get(k, math.nan):.2f})'
                    for k, v in r.items()
                )
            )
        out.append('')
    return '\n'.join(out)


def markdown_findings(found: Sequence[Finding]) -> str:
    """Claims checked, with the reasons where the model does not reach the paper."""
    out = ['| claim | paper | model | reached |', '|---|---|---|---|']
    for f in found:
        out.append(f'| {f.claim} | {f.paper} | {f.model} | {"yes" if f.reached else "**no**"} |')
    reasons = [f for f in found if f.reason]
    if reasons:
        out.append('')
        out.append('Why the model differs:')
        out.append('')
        for f in reasons:
            out.append(f'- **{f.claim}**: {f.reason}')
    return '\n'.join(out) + '\n'


def text_findings(found: Sequence[Finding]) -> str:
    """Findings for the terminal."""
    lines = ['Replication checks:']
    for f in found:
        lines.append(
            f'  [{"ok" if f.reached else "--"}] {f.claim}: model {f.model}, paper {f.paper}'
        )
        if f.reason and not f.reached:
            lines.append(f'       why: {f.reason}')
    return '\n'.join(lines)


def result_json(
    tables: Tables, *, found: Sequence[Finding] = (), extra: Mapping[str, Any] | None = None
) -> dict[str, Any]:
    """The JSON document (see module docstring)."""
    doc: dict[str, Any] = {
        'units': 'urad',
        'tables': {c: {m: dict(v) for m, v in rows.items()} for c, rows in tables.items()},
        'paper': paper.TABLES,
        'ratios': ratios(tables),
        'paper_ratios': ratios(paper.TABLES),
        'findings': [f.as_dict() for f in found],
    }
    if extra:
        doc.update(extra)
    return doc
