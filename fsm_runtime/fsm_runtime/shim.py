"""The console-script shim of the nodes: SIGINT/SIGTERM are caught from the first line.

Importing a node (numpy, scipy, rclpy) takes about a second. A Ctrl-C in that window, which
a terminal sends to the launcher and every node alike, would otherwise be a KeyboardInterrupt
traceback and a non-zero exit. Here the import is abandoned and the process leaves with exit
code 0; a signal after the import but before the node's own handlers is remembered
(`fsm_runtime.spin.run` checks `stop_requested`). Only the standard library is imported before
the handlers are in place.

Each node package has its own console entry (`fsm_control.entry`, ...) that calls
`run_node('<package>.node:main')`: a package names its own node, nothing here names a package.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
from importlib import import_module
from typing import Any, NoReturn

_stopped = False
_importing = False


class _Stop(BaseException):
    """Raised by the handler while the node is still importing: nothing to clean up yet."""


def _remember(signum: int, frame: Any) -> None:
    global _stopped
    _stopped = True
    if _importing:  # leave at once: the launcher's stop budget is shorter than an import
        raise _Stop


def stop_requested() -> bool:
    """A SIGINT/SIGTERM arrived before the node's own handlers were installed."""
    return _stopped


def run_node(target: str) -> int:
    """Import `module:function` with the stop handlers in place and run it (its exit code)."""
    global _importing
    _importing = True
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, _remember)
    module, func = target.split(':')
    try:
        from fsm_msgs_py.commandline import one_blas_thread  # stdlib only, ~10 ms

        one_blas_thread()
        # fsm-launch starts its nodes with these blocked (see launch.Graph.start): what came
        # during the interpreter's start-up is delivered now, to the handler above.
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT, signal.SIGTERM})
        main = getattr(import_module(module), func)
    except BaseException:
        # _Stop itself, or what an extension module made of it (numpy turns it into an
        # ImportError): after a stop request any failure of the import is that request.
        if _stopped:
            return _leave()
        raise
    finally:
        _importing = False
    if _stopped:
        return _leave()
    return int(main())


def _leave() -> NoReturn:
    # Nothing was started, so there is nothing to clean up: leave without the interpreter's
    # finalization, which can hang on what the abandoned import left half-made (a CI run saw
    # a node killed after 1 s) and which resets handlers, so the launcher's repeated SIGINT
    # would kill the process (-2).
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, signal.SIG_IGN)
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):
            stream.flush()
    os._exit(0)
