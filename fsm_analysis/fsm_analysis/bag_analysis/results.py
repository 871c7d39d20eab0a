"""What the analysis of a recorded run gives: options, per-case results, the whole analysis."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Final

import numpy as np
from numpy.typing import NDArray

from fsm_analysis.errors import AnalysisError
from fsm_analysis.metrics import ErrorMetrics, Spectrum
from fsm_analysis.segments import (
    STATIC,
    VIBRATION,
    Segment,
)
from fsm_msgs_py import topics

FloatArray = NDArray[np.float64]
URAD: Final = 1e6
_NS: Final = 1_000_000_000


@dataclass(frozen=True, kw_only=True)
class AnalysisOptions:
    """How a bag is analyzed.

    namespace: where the suite's topics live (`/fsm`).
    settle_s: discarded after the start of the recording and after every switch of mode or
        condition (default 1 s, the scenarios' settle_s: the start-up transient of the loop;
        the add-ons' estimators converge within ~0.2 s of a switch).
    accel_threshold: |base acceleration| at or below which a sample is static [m/s^2].
    accel_min_run_s: quiet/active stretches of base_accel shorter than this do not switch
        the condition.
    mode, condition: what to assume when the bag says nothing about it.
    nperseg: Welch segment length (default ~1 Hz bins, as fsm-experiment).
    """

    namespace: str = topics.DEFAULT_NAMESPACE
    settle_s: float = 1.0
    accel_threshold: float = 1e-6
    accel_min_run_s: float = 0.01
    mode: str | None = None
    condition: str | None = None
    nperseg: int | None = None

    def __post_init__(self) -> None:
        if not (math.isfinite(self.settle_s) and self.settle_s >= 0):
            msg = f'settle time must be >= 0 s, got {self.settle_s}'
            raise AnalysisError(msg)
        if not (math.isfinite(self.accel_threshold) and self.accel_threshold >= 0):
            msg = f'acceleration threshold must be >= 0, got {self.accel_threshold}'
            raise AnalysisError(msg)
        if self.condition is not None and self.condition not in (STATIC, VIBRATION):
            msg = f'condition must be {STATIC!r} or {VIBRATION!r}, got {self.condition!r}'
            raise AnalysisError(msg)
        if self.nperseg is not None and self.nperseg < 16:
            msg = f'nperseg must be >= 16, got {self.nperseg}'
            raise AnalysisError(msg)


@dataclass(frozen=True, kw_only=True, eq=False)
class CaseResult:
    """One table cell: a condition under a mode, pooled over its segments."""

    condition: str
    mode: str
    segments: tuple[int, ...]
    metrics: ErrorMetrics  # urad, mean over the two axes
    per_axis: tuple[ErrorMetrics, ...]  # urad, tip and tilt
    spectrum: Spectrum  # rad^2/Hz; cumulative RMS in rad
    records: tuple[FloatArray, ...]  # analyzed error per axis [rad], segments concatenated
    dt: float

    @property
    def n_samples(self) -> int:
        return int(self.records[0].shape[0])

    @property
    def pooled(self) -> bool:
        return len(self.segments) > 1

    @property
    def time_rms(self) -> float:
        """Quadratic mean over the axes of the time-domain RMS [urad] (Parseval's other side)."""
        return float(math.sqrt(np.mean([np.mean(r * r) for r in self.records]))) * URAD

    @property
    def cumulative_rms_top(self) -> float:
        """Cumulative RMS at the top frequency [urad]."""
        return float(self.spectrum.cumulative_rms[-1]) * URAD

    def peaks(self, count: int = 3) -> list[float]:
        """Most prominent ASD peaks [Hz]."""
        return self.spectrum.peaks(count)


@dataclass(frozen=True, kw_only=True, eq=False)
class BagAnalysis:
    """Everything `fsm-analyze` reports about one bag."""

    path: str
    options: AnalysisOptions
    dt: float
    stamps_ns: NDArray[np.int64]
    error: FloatArray  # (N, 2) rad, every sample in stamp order
    segments: tuple[Segment, ...]
    cases: tuple[CaseResult, ...]
    mode_source: str
    condition_source: str
    notes: tuple[str, ...]
    topic_counts: Mapping[str, int] = field(default_factory=dict)

    @property
    def n_samples(self) -> int:
        return int(self.stamps_ns.shape[0])

    @property
    def duration_s(self) -> float:
        return self.n_samples * self.dt

    @property
    def origin_ns(self) -> int:
        return int(self.stamps_ns[0]) if self.n_samples else 0

    def tables(self) -> dict[str, dict[str, dict[str, float]]]:
        """tables[condition][mode][max|mean|rms] in urad (fsm-experiment's layout)."""
        out: dict[str, dict[str, dict[str, float]]] = {}
        for c in self.cases:
            out.setdefault(c.condition, {})[c.mode] = c.metrics.as_dict()
        return out

    def case(self, condition: str, mode: str) -> CaseResult:
        """The cell of a condition and mode."""
        for c in self.cases:
            if c.condition == condition and c.mode == mode:
                return c
        msg = f'no {condition}/{mode} segment in {self.path}'
        raise KeyError(msg)

    def pooled_notes(self) -> list[str]:
        """One sentence per pooled cell."""
        out = []
        for c in self.cases:
            if c.pooled:
                ids = ', '.join(str(i) for i in c.segments)
                out.append(
                    f'{c.condition}/{c.mode} pools segments {ids} '
                    f'({c.n_samples} samples, concatenated per axis)'
                )
        return out
