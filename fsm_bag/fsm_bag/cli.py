"""`fsm-bag`: inspect and repair rosbag2 MCAP bags.

    fsm-bag info BAG [--json]
    fsm-bag recover BAG [--out DIR] [--discard-damaged] [--no-salvage]

BAG is a bag directory (metadata.yaml and/or .mcap files) or a single .mcap file. Errors are
one line on stderr, `fsm-bag: error: ...`, with exit status 1 (2 for usage errors).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence

from fsm_bag.errors import BagError
from fsm_bag.info import bag_info, format_info, info_dict
from fsm_bag.recover import RecoveryReport, recover
from fsm_msgs_py.commandline import (
    EXIT_OK,
    Parser,
    UsageError,
    run_main,
)

PROG = 'fsm-bag'


def _parser() -> Parser:
    parser = Parser(
        prog=PROG,
        description='Inspect and repair rosbag2 MCAP bags (ROS 2 Jazzy, metadata version 9).',
    )
    sub = parser.add_subparsers(dest='command', metavar='COMMAND', parser_class=Parser)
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
    raise UsageError('a command is required (info, recover)')


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of `fsm-bag`; returns the exit status."""
    return run_main(PROG, _parser, _run, argv, errors=(BagError,))


if __name__ == '__main__':
    sys.exit(main())
