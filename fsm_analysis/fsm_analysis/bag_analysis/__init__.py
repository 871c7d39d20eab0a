"""Analysis of a recorded run: segments by mode and condition, the paper's tables, spectra.

    result = analyze_bag('runs/demo_bag', settle_s=1.0)
    result.tables()            # tables[condition][mode][max|mean|rms] in urad
    write_outputs(result, Path('runs/demo_report'))   # PNG figures + report.md
    result_document(result)    # the shared JSON layout (fsm-experiment's keys)

The error is the *measured* error e = reference - measured per axis (the reference held at
each measured stamp; 0 without a reference topic), exactly what fsm-experiment tabulates.
Samples are ordered by their header stamp (sample time), repeated stamps (lock-step re-sends)
count once. Modes come from `controller/state` (per sample), else `controller/mode`, else
`/parameter_events` of the controller's `mode`; the condition from `base_accel` (static where
it is ~0), else `/parameter_events` of the vibration node's `enabled`. After each switch, and
at the start of the recording, `settle_s` is discarded (see `fsm_analysis.segments`).

Per (condition, mode) the metrics are those of fsm-experiment: MAX, MEAN (of |e|), RMS per
axis, averaged over the two axes (each axis is one realization). A cell that several
segments feed is pooled: the segments' analyzed samples are concatenated per axis (so
segments weigh by their length) before the metrics and spectra.

Modules: `results` (the types), `labels` (mode, condition and reference of each sample),
`analysis` (`analyze`, `analyze_bag`), `outputs` (JSON, text, figures).
"""

from __future__ import annotations

from fsm_analysis.bag_analysis.analysis import analyze, analyze_bag
from fsm_analysis.bag_analysis.labels import parameter_changes
from fsm_analysis.bag_analysis.outputs import (
    overview_figure,
    result_document,
    text_cases,
    text_segments,
    write_outputs,
)
from fsm_analysis.bag_analysis.results import AnalysisOptions, BagAnalysis, CaseResult

__all__ = [
    'AnalysisOptions',
    'BagAnalysis',
    'CaseResult',
    'analyze',
    'analyze_bag',
    'overview_figure',
    'parameter_changes',
    'result_document',
    'text_cases',
    'text_segments',
    'write_outputs',
]
