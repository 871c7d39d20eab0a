"""The demo's analysis: the bag's tables, the offline replica of the same run, the paper.

Two comparisons with the offline engine, because they answer different questions:

- **Replica (same scenario, same schedule).** The schedule the graph really ran -- the mode
  of every sample from `controller/state`, the base acceleration of every sample from the
  bag -- is re-run by `fsm_analysis.engine.simulate` with the scenario's seeds. Lock-step
  makes the graph deterministic, so the two error series must agree to ~1e-9 rad and their
  tables exactly: this checks the whole ROS pipeline (nodes, DDS, recorder, analysis).
- **fsm-experiment paper.** Independent runs from rest (3 seeds, 10 s each). The demo's
  segments are short parts of one continuous run, started after a switch, so their numbers
  differ from these by the statistical scatter of short records (the vibration error is
  narrow-band around 22 Hz); the demo prints the deviation next to that expectation.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from fsm_analysis import paper
from fsm_analysis.bag_analysis import BagAnalysis, analyze_bag, result_document, write_outputs
from fsm_analysis.engine import BaseMotion, simulate
from fsm_analysis.errors import AnalysisError
from fsm_analysis.metrics import mean_metrics
from fsm_analysis.report import markdown_tables, ratios, text_tables
from fsm_analysis.scenario import load_scenario
from fsm_bag import open_bag, read_accel, read_controller_state

URAD = 1e6


def _schedule(
    bag_path: Path, stamps: np.ndarray, rate: float
) -> tuple[list[tuple[int, str]], str, np.ndarray]:
    """(sample, mode) switches, the initial mode, and the base acceleration per sample."""
    n = len(stamps)
    k_of = np.round(stamps * rate * 1e-9).astype(np.int64)
    with open_bag(bag_path) as bag:
        state = read_controller_state(bag, '/fsm/controller/state')
        accel = read_accel(bag, '/fsm/base_accel')
    order = np.argsort(state.stamp_ns, kind='stable')
    s_k = np.round(state.stamp_ns[order] * rate * 1e-9).astype(np.int64)
    s_mode = [state.modes[i] for i in state.mode_index[order]]
    by_k: dict[int, str] = {}
    for k, m in zip(s_k.tolist(), s_mode, strict=True):
        by_k.setdefault(k, m)
    first = by_k.get(int(k_of[0]), 'pid')
    switches = []
    current = first
    for k in k_of.tolist():
        m = by_k.get(k, current)
        if m != current:
            switches.append((int(k - k_of[0]), m))
            current = m
    a = np.zeros((n, 2))
    a_k = np.round(accel.stamp_ns * rate * 1e-9).astype(np.int64)
    pos = {k: i for i, k in enumerate(a_k.tolist())}
    for j, k in enumerate(k_of.tolist()):
        i = pos.get(k)
        if i is not None:
            a[j] = accel.linear[i, :2]
    return switches, first, a


def _updates(label: str) -> dict[str, Any]:
    """The controller parameters of a state label: <mode> or <mode>+<feedforward>."""
    law, _, ff = label.partition('+')
    return {'mode': law, 'feedforward.mode': ff or 'none'}


def replica(result: BagAnalysis, bag_path: Path) -> dict[str, Any]:
    """Re-run the recorded schedule offline; compare series and tables."""
    sc = load_scenario('paper-vibration')
    rate = 1.0 / sc.dt
    stamps = result.stamps_ns
    k0 = round(stamps[0] * rate * 1e-9)
    contiguous = bool(np.all(np.diff(np.round(stamps * rate * 1e-9)) == 1)) and k0 == 0
    if not contiguous:
        return {'ok': False, 'reason': 'the recorded samples do not start at 0 or have gaps'}
    switches, first, a = _schedule(bag_path, stamps, rate)
    n = len(stamps)
    # the base motion, so that the plant's accelerometer reads what the graph's read
    trace = simulate(
        controller=sc.controller.with_updates(_updates(first)),
        plant=sc.plant,
        n_steps=n,
        seeds=(int(sc.seeds[0]),),
        base=BaseMotion(linear=a[:, None, :]),
        schedule=[(k, _updates(label)) for k, label in switches],
    )
    err = trace.error[:, 0, :]
    series_diff = float(np.max(np.abs(err - result.error)))
    tables: dict[str, dict[str, dict[str, float]]] = {}
    groups: dict[tuple[str, str], list[Any]] = {}
    for s in result.segments:
        if not s.excluded:
            groups.setdefault(s.key, []).append(s)
    worst = 0.0
    for (cond, mode), segs in groups.items():
        records = [np.concatenate([err[s.first : s.stop, ax] for s in segs]) for ax in range(2)]
        m = mean_metrics(records).scaled(URAD).as_dict()
        tables.setdefault(cond, {})[mode] = m
        graph = result.case(cond, mode).metrics.as_dict()
        for key in ('max', 'mean', 'rms'):
            worst = max(worst, abs(m[key] - graph[key]) / max(abs(graph[key]), 1e-300))
    return {
        'ok': series_diff <= 1e-9,
        'max_error_difference_rad': series_diff,
        'max_table_relative_deviation': worst,
        'switches': [{'sample': k, 'mode': m} for k, m in switches],
        'tables': tables,
    }


def experiment_comparison(result: BagAnalysis, segment_s: float, *, quick: bool) -> dict[str, Any]:
    """`fsm-experiment paper` (3 seeds x 10 s; --quick: 1 seed x 3 s) beside the demo's tables."""
    from fsm_analysis.experiment import run_experiment

    scs = [load_scenario('paper-static'), load_scenario('paper-vibration')]
    res = run_experiment(scs, seeds=(0,), duration_s=3.0) if quick else run_experiment(scs)
    ref = res.tables()
    dev: dict[str, dict[str, float]] = {}
    for c in result.cases:
        if c.condition in ref and c.mode in ref[c.condition]:
            dev.setdefault(c.condition, {})[c.mode] = (
                c.metrics.rms / ref[c.condition][c.mode]['rms'] - 1.0
            )
    # The scatter to expect: RMS over windows of the demo's analyzed length, cut from the
    # long offline records (relative standard deviation across the windows).
    expected: dict[str, float] = {}
    for case in res.cases:
        n = max(16, round(segment_s / case.dt))
        x = case.example
        windows = [float(np.sqrt(np.mean(x[i : i + n] ** 2))) for i in range(0, len(x) - n + 1, n)]
        if len(windows) >= 2:
            spread = float(np.std(windows) / np.mean(windows))
            expected[case.condition] = max(expected.get(case.condition, 0.0), spread)
    runs = '1 seed x 3 s' if quick else '3 seeds x 10 s'
    return {
        'tables': ref,
        'rms_relative_deviation': dev,
        'expected_scatter': expected,
        'runs': runs,
    }


def report(out: Path, plan: Any, run: dict[str, Any]) -> dict[str, Any]:
    """Analyse the demo's bag, print and write everything; returns the JSON document."""
    bag = out / 'bag'
    try:
        result = analyze_bag(bag, settle_s=plan.settle_s)
    except AnalysisError as exc:
        print(f'fsm-demo: the bag could not be analysed: {exc}')
        return {'bag': str(bag), 'error': str(exc), 'run': run}
    files = write_outputs(result, out)
    tables = result.tables()
    print()
    print(text_tables(tables))
    rep = replica(result, bag)
    exp = experiment_comparison(result, plan.segment_s - plan.settle_s, quick=plan.segment_s < 1.0)
    if rep.get('ok') is not None and 'max_error_difference_rad' in rep:
        print(
            f'Offline replica of this run (same schedule, recorded base acceleration, seed 0): '
            f'max |error difference| {rep["max_error_difference_rad"]:.2e} rad, '
            f'largest table deviation {100 * rep["max_table_relative_deviation"]:.2e} %'
        )
    else:
        print(f'Offline replica skipped: {rep.get("reason")}')
    dev = exp['rms_relative_deviation']
    print(
        f'Against fsm-experiment paper ({exp["runs"]}, from rest): RMS deviation '
        + ', '.join(f'{c}/{m} {100 * v:+.1f} %' for c, row in dev.items() for m, v in row.items())
        + f' (expected scatter of {plan.segment_s - plan.settle_s:g}-s segments: ~'
        + f'{100 * exp["expected_scatter"]["vibration"]:.0f} % under vibration, '
        + f'{100 * exp["expected_scatter"]["static"]:.1f} % static)'
    )
    r = ratios(tables)
    pr = ratios(paper.TABLES)
    lines = [
        '',
        '## The demo run',
        '',
        f'{run["samples"]} samples through the ROS 2 graph in lock-step; segments of {plan.segment_s:g} s, '
        f'the first {plan.settle_s:g} s after each switch discarded. Mode switches through the '
        "controller's parameter service, as `ros2 param set /fsm/controller mode ...` does.",
        '',
        markdown_tables(tables),
        '## Agreement with the offline engine',
        '',
        f'- Replica of this run (same schedule and recorded base acceleration): max |error '
        f'difference| {rep.get("max_error_difference_rad", float("nan")):.2e} rad, largest table deviation '
        f'{100 * rep.get("max_table_relative_deviation", float("nan")):.2e} %.',
        f'- `fsm-experiment paper` (independent runs from rest, {exp["runs"]}): RMS deviation '
        + ', '.join(f'{c}/{m} {100 * v:+.1f} %' for c, row in dev.items() for m, v in row.items())
        + ". The demo's segments are short pieces of one run, so they scatter around the long-run"
        ' values by about '
        + f'{100 * exp["expected_scatter"]["vibration"]:.0f} % under vibration.',
        '',
        'Vibration RMS ratios: '
        + ', '.join(
            f'{k.replace("_over_", "/").upper()} {v:.2f} (paper {pr["vibration"].get(k, math.nan):.2f})'
            for k, v in r.get('vibration', {}).items()
        ),
    ]
    report_md = out / 'report.md'
    report_md.write_text(report_md.read_text() + '\n'.join(lines) + '\n')
    doc = result_document(result, files)
    doc['bag'] = str(bag)
    doc['run'] = run
    doc['replica'] = rep
    doc['experiment'] = exp
    return doc
