"""`fsm-analyze`: the paper's tables, spectra and plots from a recorded bag.

    fsm-analyze BAG [--out DIR] [--json PATH] [--settle S] [--namespace NS]
                    [--mode MODE] [--condition static|vibration] [--accel-threshold A]
                    [--no-plots] [--quiet]

The run is split into segments of constant control mode (controller/state, else
controller/mode, else /parameter_events) and condition (static where base_accel is ~0,
vibration otherwise; else /parameter_events of the vibration node's `enabled`). After the
start of the recording and after every switch, `--settle` seconds are discarded (default
1 s, the scenarios' settling time). Per condition and mode: MAX / MEAN / RMS of the measured
error in urad, printed beside the paper's Tables 2 and 3; cells fed by several segments are
pooled (said so). `--out DIR` writes figures and report.md, `--json PATH` the results in the
layout of `fsm-experiment --json` (`tables.<condition>.<mode>.<max|mean|rms>`).

Exit status 0; 1 on a bad bag or nothing to analyze (one line on stderr, never a
traceback); 2 on usage errors; 3 on an unexpected internal error (FSM_DEBUG=1 shows it).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from fsm_analysis.errors import AnalysisError
from fsm_bag.errors import BagError
from fsm_msgs_py.commandline import (
    EXIT_OK,
    Parser,
    run_main,
)

PROG = 'fsm-analyze'


def _parser() -> Parser:
    p = Parser(
        prog=PROG,
        description="The paper's tables, spectra and plots from a recorded bag (docs/analysis.md).",
    )
    p.add_argument('bag', metavar='BAG', help='bag directory or .mcap file')
    p.add_argument('--out', metavar='DIR', help='write figures (PNG) and report.md here')
    p.add_argument('--json', metavar='PATH', help='write the results as JSON')
    p.add_argument(
        '--settle',
        type=float,
        default=1.0,
        metavar='S',
        help='seconds discarded after the start and after every mode/condition switch (default 1)',
    )
    p.add_argument('--namespace', default='/fsm', help="the suite's namespace (default /fsm)")
    p.add_argument('--mode', help='control mode to assume when the bag has no mode information')
    p.add_argument(
        '--condition',
        choices=('static', 'vibration'),
        help='condition to assume when the bag has neither base_accel nor vibration events',
    )
    p.add_argument(
        '--accel-threshold',
        type=float,
        default=1e-6,
        metavar='A',
        help='base acceleration [m/s^2] at or below which a sample is static (default 1e-6)',
    )
    p.add_argument('--no-plots', action='store_true', help='with --out: the report only')
    p.add_argument('--quiet', action='store_true', help='print the tables only')
    return p


def _run(args: argparse.Namespace) -> int:
    from fsm_analysis.bag_analysis import (
        AnalysisOptions,
        analyze_bag,
        result_document,
        text_cases,
        text_segments,
        write_outputs,
    )
    from fsm_analysis.report import text_tables

    if not Path(args.bag).exists():
        msg = f'no such bag: {args.bag}'
        raise AnalysisError(msg)
    t0 = time.perf_counter()
    options = AnalysisOptions(
        namespace='/' + args.namespace.strip('/') if args.namespace.strip('/') else '',
        settle_s=args.settle,
        accel_threshold=args.accel_threshold,
        mode=args.mode,
        condition=args.condition,
    )
    result = analyze_bag(args.bag, options)
    files: dict[str, str] = {}
    if args.out:
        files = write_outputs(result, Path(args.out), plots=not args.no_plots)
    if not args.quiet:
        print(text_segments(result))
        print()
    print(text_tables(result.tables()))
    if not args.quiet:
        print(text_cases(result))
        if files:
            print(f'\nReport and figures: {args.out}/')
        print(f'({time.perf_counter() - t0:.2f} s)')
    if args.json:
        doc = result_document(result, files)
        doc['wall_time_s'] = time.perf_counter() - t0
        path = Path(args.json)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(doc, indent=2) + '\n')
    return EXIT_OK


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of `fsm-analyze`; returns the exit status."""
    return run_main(PROG, _parser, _run, argv, errors=(AnalysisError, BagError))


if __name__ == '__main__':
    sys.exit(main())
