"""Acceleration PSD profiles: breakpoints in (Hz, g^2/Hz), log-log interpolated.

A profile is the usual test-specification form: straight lines on a log-log plot between
breakpoints, zero outside the first and last breakpoint. Each segment is a power law
`psd(f) = p1 * (f / f1) ** beta`, so mean squares are exact integrals, not quadrature.
Profiles come from the named registry (`get_profile('paper-table')`) or from a file
(CSV: two columns f, psd; YAML: `breakpoints: [[f, psd], ...]`).
"""

from __future__ import annotations

import itertools
import math
import os
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import Any, Final, overload

import numpy as np
import yaml
from numpy.typing import NDArray

from fsm_vibration.errors import ProfileError

#: Standard gravity [m/s^2] (CGPM 1901): converts g to SI.
G0: Final = 9.80665

Breakpoint = tuple[float, float]


def db_per_octave(level: float, db_oct: float, f_from: float, f_to: float) -> float:
    """The PSD level at `f_to` reached from `level` at `f_from` along a `db_oct` slope."""
    return level * math.pow(10.0, db_oct / 10.0 * math.log2(f_to / f_from))


@dataclass(frozen=True, kw_only=True)
class PsdProfile:
    """One-sided acceleration PSD in g^2/Hz, log-log interpolated between breakpoints."""

    breakpoints: tuple[Breakpoint, ...]
    name: str = 'custom'
    description: str = ''

    def __post_init__(self) -> None:
        object.__setattr__(self, 'breakpoints', _normalize(self.breakpoints, self.name))
        if not isinstance(self.name, str) or not self.name:
            msg = f'profile name must be a non-empty string, got {self.name!r}'
            raise ProfileError(msg)
        if not isinstance(self.description, str):
            msg = f'profile description must be a string, got {type(self.description).__name__}'
            raise ProfileError(msg)

    @property
    def f_min_hz(self) -> float:
        """Lowest frequency of the band [Hz]."""
        return self.breakpoints[0][0]

    @property
    def f_max_hz(self) -> float:
        """Highest frequency of the band [Hz]."""
        return self.breakpoints[-1][0]

    @property
    def slopes_db_per_octave(self) -> tuple[float, ...]:
        """Slope of each segment in dB/octave (10 log10 of the PSD ratio per octave)."""
        return tuple(
            10.0 * math.log10(p2 / p1) / math.log2(f2 / f1)
            for (f1, p1), (f2, p2) in itertools.pairwise(self.breakpoints)
        )

    @overload
    def psd(self, f: float) -> float: ...
    @overload
    def psd(self, f: NDArray[Any] | Sequence[float]) -> NDArray[np.float64]: ...
    def psd(self, f: float | NDArray[Any] | Sequence[float]) -> float | NDArray[np.float64]:
        """PSD [g^2/Hz] at `f` [Hz]: log-log interpolated inside the band, 0 outside."""
        freq = np.asarray(f, dtype=np.float64)
        fb = np.array([b[0] for b in self.breakpoints])
        pb = np.array([b[1] for b in self.breakpoints])
        out = np.zeros_like(freq)
        inside = (freq >= fb[0]) & (freq <= fb[-1])
        out[inside] = np.exp(np.interp(np.log(freq[inside]), np.log(fb), np.log(pb)))
        if np.ndim(f) == 0:
            return float(out)
        return out

    def mean_square_g2(self, f_lo_hz: float | None = None, f_hi_hz: float | None = None) -> float:
        """Exact integral of the PSD over [f_lo, f_hi] (default: the whole band) [g^2]."""
        lo = self.f_min_hz if f_lo_hz is None else max(float(f_lo_hz), self.f_min_hz)
        hi = self.f_max_hz if f_hi_hz is None else min(float(f_hi_hz), self.f_max_hz)
        total = 0.0
        for (f1, p1), (f2, p2) in itertools.pairwise(self.breakpoints):
            a, b = max(f1, lo), min(f2, hi)
            if b <= a:
                continue
            beta = math.log(p2 / p1) / math.log(f2 / f1)
            p_a = p1 * (a / f1) ** beta
            span = math.log(b / a)
            # integral of p_a (f/a)^beta over [a, b] = p_a a span expm1(x)/x, x = (beta+1) span;
            # the x -> 0 limit (slope -1, i.e. -3.01 dB/oct) is the pure log p_a a span.
            x = (beta + 1.0) * span
            total += p_a * a * span * (math.expm1(x) / x if x != 0.0 else 1.0)
        return total

    def rms_g(self) -> float:
        """Overall RMS acceleration [g] (square root of the exact band integral)."""
        return math.sqrt(self.mean_square_g2())

    def scaled_to(self, rms_g: float) -> PsdProfile:
        """The same shape with every level scaled so that the overall RMS is `rms_g` [g]."""
        if not math.isfinite(rms_g) or rms_g <= 0.0:
            msg = f'target RMS must be finite and > 0 g, got {rms_g!r}'
            raise ProfileError(msg)
        gain = (rms_g / self.rms_g()) ** 2
        return PsdProfile(
            breakpoints=tuple((f, p * gain) for f, p in self.breakpoints),
            name=self.name,
            description=self.description,
        )

    def truncated(self, f_max_hz: float) -> PsdProfile:
        """The profile cut at `f_max_hz` (e.g. a Nyquist frequency); energy above is dropped."""
        if not self.f_min_hz < f_max_hz:
            msg = f'cannot cut profile {self.name!r} at {f_max_hz} Hz: band starts at {self.f_min_hz} Hz'
            raise ProfileError(msg)
        if f_max_hz >= self.f_max_hz:
            return self
        kept = [bp for bp in self.breakpoints if bp[0] < f_max_hz]
        kept.append((float(f_max_hz), self.psd(float(f_max_hz))))
        return PsdProfile(
            breakpoints=tuple(kept),
            name=self.name,
            description=f'{self.description} (cut at {f_max_hz:g} Hz)'.strip(),
        )


def _normalize(raw: object, name: object) -> tuple[Breakpoint, ...]:
    label = f'profile {name!r}'
    if isinstance(raw, str | bytes) or not isinstance(raw, Iterable):
        msg = f'{label}: breakpoints must be a sequence of (f_hz, g2_per_hz) pairs'
        raise ProfileError(msg)
    points: list[Breakpoint] = []
    for i, item in enumerate(raw):
        try:
            f_raw, p_raw = item
            f, p = float(f_raw), float(p_raw)
        except (TypeError, ValueError) as exc:
            msg = (
                f'{label}: breakpoint {i} must be a pair of numbers (f_hz, g2_per_hz), got {item!r}'
            )
            raise ProfileError(msg) from exc
        if not (math.isfinite(f) and f > 0.0):
            msg = f'{label}: breakpoint {i}: frequency must be finite and > 0 Hz, got {f!r}'
            raise ProfileError(msg)
        if not (math.isfinite(p) and p > 0.0):
            # Zero is not allowed: log-log interpolation needs a finite log; the band edges
            # already define where the PSD is zero.
            msg = f'{label}: breakpoint {i}: PSD must be finite and > 0 g^2/Hz, got {p!r}'
            raise ProfileError(msg)
        if points and f <= points[-1][0]:
            msg = (
                f'{label}: frequencies must strictly increase, breakpoint {i} has '
                f'{f} Hz after {points[-1][0]} Hz'
            )
            raise ProfileError(msg)
        points.append((f, p))
    if len(points) < 2:
        msg = f'{label}: needs at least 2 breakpoints, got {len(points)}'
        raise ProfileError(msg)
    return tuple(points)


# -- files ----------------------------------------------------------------------------------


def load_profile(path: str | os.PathLike[str]) -> PsdProfile:
    """A profile from a CSV (.csv/.txt: f, psd per line) or YAML (.yaml/.yml) file.

    CSV: comma- or whitespace-separated, '#' starts a comment, one header line allowed.
    YAML: a mapping with `breakpoints: [[f, psd], ...]` and optional `name`, `description`.
    The name defaults to the file stem.
    """
    file = Path(path)
    suffix = file.suffix.lower()
    if suffix not in {'.csv', '.txt', '.yaml', '.yml'}:
        msg = (
            f'profile file {str(file)!r}: unknown format {suffix!r} (use .csv, .txt, .yaml or .yml)'
        )
        raise ProfileError(msg)
    try:
        text = file.read_text(encoding='utf-8')
    except OSError as exc:
        msg = f'cannot read profile file {str(file)!r}: {exc.strerror or exc}'
        raise ProfileError(msg) from exc
    if suffix in {'.yaml', '.yml'}:
        return _profile_from_yaml(text, file)
    return PsdProfile(breakpoints=_breakpoints_from_csv(text, file), name=file.stem)


def _breakpoints_from_csv(text: str, file: Path) -> tuple[Breakpoint, ...]:
    rows: list[Breakpoint] = []
    header_seen = False
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.split('#', 1)[0].strip()
        if not line:
            continue
        fields = [x.strip() for x in line.split(',')] if ',' in line else line.split()
        try:
            values = [float(x) for x in fields]
        except ValueError as exc:
            if not rows and not header_seen:
                header_seen = True  # a single header line before the data
                continue
            msg = f'{file}:{lineno}: not a number in {raw.strip()!r}'
            raise ProfileError(msg) from exc
        if len(values) != 2:
            msg = f'{file}:{lineno}: expected 2 columns (f_hz, g2_per_hz), got {len(values)}'
            raise ProfileError(msg)
        rows.append((values[0], values[1]))
    if not rows:
        msg = f'profile file {str(file)!r} holds no breakpoints'
        raise ProfileError(msg)
    try:
        return _normalize(rows, file.stem)
    except ProfileError as exc:
        msg = f'{file}: {exc}'
        raise ProfileError(msg) from exc


def _profile_from_yaml(text: str, file: Path) -> PsdProfile:
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        msg = f'profile file {str(file)!r} is not valid YAML: {exc}'
        raise ProfileError(msg) from exc
    if not isinstance(data, dict) or 'breakpoints' not in data:
        msg = f'profile file {str(file)!r} must be a mapping with a `breakpoints` list'
        raise ProfileError(msg)
    unknown = sorted(set(data) - {'breakpoints', 'name', 'description'})
    if unknown:
        # Rejecting unknown keys catches typos such as `breakpoint:` or `units:` silently ignored.
        msg = f'profile file {str(file)!r}: unknown keys {unknown} (allowed: breakpoints, name, description)'
        raise ProfileError(msg)
    try:
        return PsdProfile(
            breakpoints=data['breakpoints'],
            name=str(data.get('name', file.stem)),
            description=str(data.get('description', '')),
        )
    except ProfileError as exc:
        msg = f'{file}: {exc}'
        raise ProfileError(msg) from exc


# -- named profiles -------------------------------------------------------------------------

#: Table RMS of the paper (section 5.1: 'Its average value is 5G') [g].
PAPER_TABLE_RMS_G: Final = 5.0


def _paper_table() -> PsdProfile:
    # Rule (the paper gives no spectrum, only 5 g at the table, 1.8 g at the mirror and 'low
    # frequencies larger than high ones'): the classic shaker-spec shape with +-6 dB/oct
    # slopes, corners on round frequencies. The lower corner, 50 Hz, is the first round
    # frequency above 2 f_n of the default 22 Hz mount, where it starts to isolate
    # (|T| < 0.25), so the 22 Hz region sees only the ramp; the upper corner, 300 Hz, puts the
    # roll-off 'a few hundred Hz' up. Band 5..2000 Hz. Levels scaled to exactly 5.0 g RMS.
    # Result with MountConfig(22 Hz, 0.05): 1.79 g RMS at the mirror (paper: 1.8 g).
    f_lo, f_a, f_b, f_hi = 5.0, 50.0, 300.0, 2000.0
    shape = PsdProfile(
        breakpoints=(
            (f_lo, db_per_octave(1.0, 6.0, f_a, f_lo)),
            (f_a, 1.0),
            (f_b, 1.0),
            (f_hi, db_per_octave(1.0, -6.0, f_b, f_hi)),
        ),
        name='paper-table',
        description=(
            'Vibration-table excitation of the paper (section 5.1), reconstructed: '
            '+6 dB/oct from 5 Hz to 50 Hz, flat 50-300 Hz, -6 dB/oct from 300 Hz to 2000 Hz, '
            'scaled to 5.0 g RMS. Rule: corners on round frequencies, 50 Hz being the first '
            'above 2 x 22 Hz where the default mount isolates, so that the mount delivers '
            'about 1.8 g to the mirror (1.79 g with 22 Hz / zeta 0.05; paper: 5 g at the '
            'table, 1.8 g at the FSM). The paper gives no spectrum; this is a model, not data.'
        ),
    )
    return shape.scaled_to(PAPER_TABLE_RMS_G)


def _mil_std_810h_cat24() -> PsdProfile:
    level = 0.04
    return PsdProfile(
        breakpoints=(
            (20.0, level),
            (1000.0, level),
            (2000.0, db_per_octave(level, -6.0, 1000.0, 2000.0)),
        ),
        name='airborne',
        description=(
            'MIL-STD-810H, Method 514.8, Category 24 (minimum integrity test, general '
            'exposure): 0.04 g^2/Hz from 20 Hz to 1000 Hz, -6 dB/oct from 1000 Hz to '
            '2000 Hz, 7.7 g RMS. A standard airborne-equipment screening level, not a '
            'measured aircraft spectrum.'
        ),
    )


PROFILES: Final[Mapping[str, PsdProfile]] = MappingProxyType(
    {'paper-table': _paper_table(), 'airborne': _mil_std_810h_cat24()}
)
ALIASES: Final[Mapping[str, str]] = MappingProxyType({'mil-std-810h-cat24': 'airborne'})


def profile_names() -> tuple[str, ...]:
    """Names accepted by `get_profile` (registry names first, then aliases)."""
    return (*PROFILES, *ALIASES)


def get_profile(name_or_path: str | os.PathLike[str]) -> PsdProfile:
    """A named profile (see `profile_names()`) or one loaded from a CSV/YAML file."""
    if isinstance(name_or_path, str):
        key = ALIASES.get(name_or_path, name_or_path)
        if key in PROFILES:
            return PROFILES[key]
        looks_like_file = Path(name_or_path).suffix.lower() in {'.csv', '.txt', '.yaml', '.yml'}
        if not looks_like_file and not Path(name_or_path).exists():
            msg = (
                f'unknown vibration profile {name_or_path!r}: not a named profile '
                f'({", ".join(profile_names())}) nor a .csv/.yaml file'
            )
            raise ProfileError(msg)
    return load_profile(name_or_path)
