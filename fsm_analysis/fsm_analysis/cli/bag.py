"""`fsm-bag`: inspect and repair rosbag2 MCAP bags.

    fsm-bag info BAG [--json]
    fsm-bag recover BAG [--out DIR] [--discard-damaged] [--no-salvage]

BAG is a bag directory (metadata.yaml and/or .mcap files) or a single .mcap file. Errors are
one line on stderr, `fsm-bag: error: ...`, with exit status 1 (2 for usage errors).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Sequence
from typing import NoReturn

from fsm_analysis.bag.info import bag_info, format_info, info_dict
from fsm_analysis.bag.recover import RecoveryReport, recover
from fsm_analysis.errors import AnalysisError

PROG = 'fsm-bag'
EXIT_OK = 0
EXIT_ERROR = 1
EXIT_USAGE = 2
EXIT_INTERNAL = 3


class _UsageError(Exception):
    pass


class _Parser(argparse.ArgumentParser):
    """argparse, but usage errors are one line and raise instead of exiting."""

    def error(self, message: str) -> NoReturn:
        raise _UsageError(message)


def _parser() -> _Parser:
    parser = _Parser(
        prog=PROG,
        description='Inspect and repair rosbag2 MCAP bags (ROS 2 Jazzy, metadata version 9).',
    )
    sub = parser.add_subparsers(dest='command', metavar='COMMAND', parser_class=_Parser)
    info = sub.add_parser('info', help='topics, types, counts, rates, times, files, size')
    info.add_argument('bag', metavar='BAG', help='bag directory or .mcap file')
    info.add_argument('--json', action='store_true', help='print JSON instead of text')
    rec = sub.add_parser(
        'recover', help='rebuild summary, footer and metadata.yaml of a killed recording'
    )
    rec.add_argument('bag', metavar='BAG', help='bag directory (or a file in it)')
    rec.add_argument('--out', metavar='DIR', help='write the recovered bag here (new directory)')
    rec.add_argument(
        '--discard-damaged',
        action='store_true',
        help='in place: delete damaged originals instead of keeping them as *.damaged',
    )
    rec.add_argument(
        '--no-salvage',
        action='store_true',
        help='drop a chunk cut off mid-write instead of keeping its complete records',
    )
    return parser


def _print_recovery(report: RecoveryReport) -> None:
    for f in report.files:
        line = f'{f.source.name}: {f.status}, {f.message_count} messages'
        details = []
        if f.problem:
            details.append(f.problem)
        if f.partial_chunk_messages:
            details.append(f'{f.partial_chunk_messages} from a cut-off chunk')
        if f.dropped_chunks:
            details.append(f'{f.dropped_chunks} corrupt chunks dropped')
        if f.orphan_messages:
            details.append(f'{f.orphan_messages} messages without channel dropped')
        if f.lost_bytes:
            details.append(f'{f.lost_bytes} trailing bytes unusable')
        if details:
            line += ' (' + '; '.join(details) + ')'
        print(line)
    for note in report.notes:
        print(f'note: {note}')
    verb = 'recovered' if report.changed else 'already complete'
    print(f'{report.output}: {verb}, {report.message_count} messages in {len(report.files)} files')


def _run(args: argparse.Namespace) -> int:
    if args.command == 'info':
        info = bag_info(args.bag)
        if args.json:
            print(json.dumps(info_dict(info), indent=2))
        else:
            print(format_info(info))
        return EXIT_OK
    if args.command == 'recover':
        report = recover(
            args.bag,
            args.out,
            keep_damaged=not args.discard_damaged,
            salvage_partial=not args.no_salvage,
        )
        _print_recovery(report)
        return EXIT_OK
    raise _UsageError('a command is required (info, recover)')


def _error(message: str) -> None:
    text = ' '.join(str(message).split())
    print(f'{PROG}: error: {text}', file=sys.stderr)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of `fsm-bag`; returns the exit status."""
    parser = _parser()
    try:
        args = parser.parse_args(argv)
        return _run(args)
    except _UsageError as exc:
        _error(f'{exc} (see {PROG} --help)')
        return EXIT_USAGE
    except AnalysisError as exc:
        _error(str(exc))
        return EXIT_ERROR
    except OSError as exc:
        where = f' {exc.filename}' if exc.filename else ''
        _error(f'{exc.strerror or exc}{where}')
        return EXIT_ERROR
    except KeyboardInterrupt:
        _error('interrupted')
        return 130
    except Exception as exc:
        if os.environ.get('FSM_DEBUG'):
            raise
        _error(f'unexpected {type(exc).__name__}: {exc} (set FSM_DEBUG=1 for a traceback)')
        return EXIT_INTERNAL


if __name__ == '__main__':
    sys.exit(main())
