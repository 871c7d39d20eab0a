"""The differential feedback of paper eq. 2 on an identified model, and the loop margins."""

from __future__ import annotations

import math

import numpy as np

from fsm_analysis.sysid.data import ComplexArray, FeedbackDesign, FloatArray, IdentifiedModel
from fsm_control import (
    ConfigError,
    LoopAnalysis,
    LoopConfig,
    Margins,
    NominalModel,
    alpha_for_damping,
    create,
    nominal_plant,
)


def design_feedback(model: NominalModel, target_damping: float) -> FeedbackDesign:
    """Alpha of the differential feedback (eq. 2) for `target_damping` on `model`."""
    try:
        alpha = alpha_for_damping(model, target_damping)
        note = ''
    except ConfigError as exc:
        alpha, note = 0.0, str(exc)
    den = model.compensated_den(alpha)
    return FeedbackDesign(
        target_damping=target_damping,
        alpha=alpha,
        damping_before=model.zeta,
        damping_after=den[1] / (2.0 * math.sqrt(den[2])),
        compensated_den=den,
        note=note,
    )


def compensated_response(model: IdentifiedModel, alpha: float, f_hz: FloatArray) -> ComplexArray:
    """G / (1 + alpha s G) (velocity feedback around the model, eq. 2 for second order)."""
    g = model.response(f_hz)
    s = 2j * math.pi * np.asarray(f_hz, dtype=float)
    out: ComplexArray = g / (1.0 + alpha * s * g * model.unit_rad)
    return out


def loop_margins(
    model: NominalModel,
    loop: LoopConfig | None = None,
    *,
    measurement_latency: int = 1,
    command_latency: int = 1,
) -> Margins:
    """Margins of the PID loop of `loop` (default: the default controller) on `model`."""
    cfg = loop or LoopConfig()
    law = create('pid', loop=cfg, shape=(1,))
    plant = nominal_plant(
        model, cfg.dt, measurement_latency=measurement_latency, command_latency=command_latency
    )
    return LoopAnalysis.of(law, plant).margins()
