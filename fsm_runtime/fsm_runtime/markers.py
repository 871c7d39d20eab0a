"""The log lines a launcher watches a node for (plain text, so a human reads the same).

Every node logs `<what> ready: <summary>` once it is built (parameters valid, topics created)
and the plant logs `RUN_STARTED` when it publishes its first sample (lock-step) or starts its
timer (real time): `fsm-launch --duration` counts from there. During its final drain the
recorder logs `DRAINED` with the count of messages written, so the launcher can tell a
recorder that still makes progress from a stuck one. Standard library only.
"""

from __future__ import annotations

import re
from typing import Final

READY: Final = re.compile(r'\bready: ')
RUN_STARTED: Final = 'graph complete: starting'
#: The plant's stop line: `plant stopped at sample <n> (<t> s[, <m> cycles missed])`, n the
#: samples it made; in real time m is the periods of the wall clock it made no tick in, so a
#: launcher takes neither for samples lost.
PLANT_STOPPED: Final = re.compile(r'\bplant stopped at sample (\d+) ')
MISSED_CYCLES: Final = re.compile(r'\b(\d+) cycles missed\b')
#: `drained <n> messages` (n = messages written to the bag so far).
DRAINED: Final = re.compile(r'\bdrained (\d+) messages')
