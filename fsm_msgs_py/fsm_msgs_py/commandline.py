"""The command-line contract every tool of the suite keeps: one-line errors, exit codes.

Bad input is never a traceback: usage errors, the tool's own errors (the error classes it
names, plus the contract's `ContractError`) and OS errors each become one line on stderr and
a documented exit code: 0 done, 1 error, 2 usage, 3 internal, 130 interrupted
(`FSM_DEBUG=1` re-raises the unexpected).
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from collections.abc import Callable, Sequence
from typing import NoReturn

from fsm_msgs_py.errors import ContractError

EXIT_OK = 0
EXIT_ERROR = 1
EXIT_USAGE = 2
EXIT_INTERNAL = 3
EXIT_INTERRUPTED = 130


class UsageError(Exception):
    """Bad command-line arguments."""


class Parser(argparse.ArgumentParser):
    """argparse, but usage errors are one line and raise instead of exiting."""

    def error(self, message: str) -> NoReturn:
        raise UsageError(message)


#: BLAS/OpenMP thread pools the numerical libraries would start (one per core).
BLAS_THREADS_ENV = ('OPENBLAS_NUM_THREADS', 'OMP_NUM_THREADS', 'MKL_NUM_THREADS')


def one_blas_thread() -> None:
    """One BLAS thread unless the user chose otherwise; call before numpy is imported.

    The suite's matrices are small (a loop's state space, a lane's plant): threads never pay,
    and idle pool threads that spin compete with the control loop on a busy computer. Measured
    on this 2-core machine: `prediction.predict` 49 ms with one thread, 125 ms with the
    default pool.
    """
    for name in BLAS_THREADS_ENV:
        os.environ.setdefault(name, '1')


def integer(minimum: int) -> Callable[[str], int]:
    """argparse type: an integer >= `minimum` (a bad value is a usage error naming the bound)."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            msg = f'expected an integer, got {text!r}'
            raise argparse.ArgumentTypeError(msg) from None
        if value < minimum:
            msg = f'must be >= {minimum}, got {value}'
            raise argparse.ArgumentTypeError(msg)
        return value

    return parse


def _finite(text: str, ok: Callable[[float], bool], bound: str) -> float:
    try:
        value = float(text)
    except ValueError:
        msg = f'expected a number, got {text!r}'
        raise argparse.ArgumentTypeError(msg) from None
    if not (math.isfinite(value) and ok(value)):
        msg = f'must be a finite number {bound}, got {text}'
        raise argparse.ArgumentTypeError(msg)
    return value


def positive(text: str) -> float:
    """argparse type: a finite number > 0."""
    return _finite(text, lambda v: v > 0, '> 0')


def non_negative(text: str) -> float:
    """argparse type: a finite number >= 0 (a duration or a timeout that may be 0)."""
    return _finite(text, lambda v: v >= 0, '>= 0')


def error(prog: str, message: str) -> None:
    """One line on stderr."""
    text = ' '.join(str(message).split())
    print(f'{prog}: error: {text}', file=sys.stderr)


def run_main(
    prog: str,
    parser: Callable[[], argparse.ArgumentParser],
    run: Callable[[argparse.Namespace], int],
    argv: Sequence[str] | None,
    *,
    errors: tuple[type[Exception], ...] = (),
) -> int:
    """Parse and run; map every failure to one line and an exit code."""
    handled: tuple[type[Exception], ...] = (ContractError, *errors)
    try:
        return run(parser().parse_args(argv))
    except UsageError as exc:
        error(prog, f'{exc} (see {prog} --help)')
        return EXIT_USAGE
    except handled as exc:
        error(prog, str(exc))
        return EXIT_ERROR
    except BrokenPipeError:
        # The reader left (`fsm-bag info BAG | head`): not a failure. Point stdout at
        # /dev/null so the interpreter's final flush does not complain either.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_OK
    except OSError as exc:
        where = f' {exc.filename}' if exc.filename else ''
        error(prog, f'{exc.strerror or exc}{where}')
        return EXIT_ERROR
    except KeyboardInterrupt:
        error(prog, 'interrupted')
        return EXIT_INTERRUPTED
    except Exception as exc:
        if os.environ.get('FSM_DEBUG'):
            raise
        error(prog, f'unexpected {type(exc).__name__}: {exc} (set FSM_DEBUG=1 for a traceback)')
        return EXIT_INTERNAL
