"""`fsm-experiment paper-fit`: what the paper's Tables 2 and 3 imply (`fsm_analysis.paper_fit`)."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

from fsm_msgs_py.commandline import integer, positive


def add_parser(sub: Any) -> argparse.ArgumentParser:
    """The `paper-fit` subcommand on `sub` (the subparsers of fsm-experiment)."""
    p: argparse.ArgumentParser = sub.add_parser(
        'paper-fit',
        help="fit the unpublished gains, noise and coupling to the paper's six RMS cells",
    )
    p.add_argument(
        '--starts', type=integer(1), default=6, help='least-squares starts per fit (default 6)'
    )
    p.add_argument('--seed', type=integer(0), default=0, help='seed of the start points')
    p.add_argument(
        '--ms-max', type=positive, default=2.0, help='Ms bound of the robust fit (default 2)'
    )
    p.add_argument(
        '--max-nfev',
        type=integer(1),
        default=60,
        help='residual evaluations per start (default 60)',
    )
    p.add_argument(
        '--verify-seeds',
        type=integer(0),
        default=3,
        help='engine seeds of the time-domain check (0: skip it; default 3)',
    )
    p.add_argument(
        '--duration', type=positive, default=5.0, help='seconds per engine run (default 5)'
    )
    p.add_argument('--json', default=None, help='write the result as JSON')
    p.add_argument('--quiet', action='store_true', help='no progress on stderr')
    return p


def run(args: argparse.Namespace) -> int:
    """Both fits, the report on stdout, the JSON on request."""
    from fsm_analysis import paper_fit

    if args.ms_max <= 1.0:
        print(f'fsm-experiment: --ms-max must be > 1, got {args.ms_max:g}', file=sys.stderr)
        return 2
    t0 = time.perf_counter()

    def progress(msg: str) -> None:
        if not args.quiet:
            print(f'  [{time.perf_counter() - t0:6.1f} s] {msg}', file=sys.stderr, flush=True)

    result = paper_fit.run(
        starts=args.starts,
        seed=args.seed,
        ms_max=args.ms_max,
        verify_seeds=tuple(range(args.verify_seeds)),
        duration_s=args.duration,
        max_nfev=args.max_nfev,
        progress=progress,
    )
    wall = time.perf_counter() - t0
    print(paper_fit.text_report(result))
    print(f'\n(total {wall:.0f} s)')
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        doc = result.as_dict() | {'wall_time_s': wall}
        Path(args.json).write_text(json.dumps(doc, indent=2) + '\n')
    return 0
