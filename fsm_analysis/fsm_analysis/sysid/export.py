"""What an identification writes: the controller parameter file, the JSON result, errors."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
import yaml

from fsm_analysis.sysid.data import (
    IdentifiedModel,
    ModelFit,
    SysIdResult,
)


def model_params(result: SysIdResult, *, include_alpha: bool = True) -> dict[str, dict[str, Any]]:
    """ROS parameters per node: plant_sim gets the model, controller the second-order model."""
    m = result.model
    ctl = result.controller_fit.refined
    plant = {
        'model.num': list(m.num),
        'model.den': list(m.den),
        'model.unit_rad': m.unit_rad,
        'model.delay_s': m.delay_s,
    }
    controller: dict[str, Any] = {
        'model.num': list(ctl.num),
        'model.den': list(ctl.den),
        'model.unit_rad': ctl.unit_rad,
    }
    if include_alpha and not result.feedback.note:
        controller['feedback.alpha'] = result.feedback.alpha
    return {'plant_sim': plant, 'controller': controller}


def ros_params_yaml(per_node: Mapping[str, Mapping[str, Any]], *, namespace: str = 'fsm') -> str:
    """`--params-file` YAML: `/<ns>/<node>: ros__parameters: {...}` per node, flat dotted names
    (the layout of `fsm_bringup.paramfile.to_ros_yaml`, which sits above this layer)."""
    ns = '/' + namespace.strip('/') if namespace.strip('/') else ''
    doc = {f'{ns}/{node}': {'ros__parameters': dict(p)} for node, p in per_node.items()}
    return yaml.safe_dump(doc, sort_keys=False, default_flow_style=None)


def params_yaml(result: SysIdResult, *, namespace: str = 'fsm', include_alpha: bool = True) -> str:
    """ROS 2 parameter file (`--params-file`, `fsm-launch --params`) with the identified model."""
    params = model_params(result, include_alpha=include_alpha)
    m = result.model
    head = [
        '# Identified by fsm-sysid: continuous-time, highest power first, den monic, V -> mrad.',
        f'# {result.source or "record"}; {result.frf.estimator}.',
        f'# damping {m.damping:.4f}, natural frequency {m.natural_frequency_hz:.3f} Hz; '
        f'time-domain fit error {result.fit.time_error_before:.3g} % -> '
        f'{result.fit.time_error_after:.3g} % after refinement.',
    ]
    if include_alpha and not result.feedback.note:
        head.append(
            f'# feedback.alpha: differential feedback for damping '
            f'{result.feedback.target_damping:g} (paper eq. 2) on the controller model.'
        )
    return '\n'.join(head) + '\n' + ros_params_yaml(params, namespace=namespace)


def _fit_dict(fit: ModelFit) -> dict[str, Any]:
    return {
        'frequency_fit': fit.frequency_fit.as_dict(),
        'refined': fit.refined.as_dict(),
        'frequency_error_percent': {'before': fit.freq_error_before, 'after': fit.freq_error_after},
        'time_error_percent': {'before': fit.time_error_before, 'after': fit.time_error_after},
        'refined_by_time_domain': fit.refined_by_time_domain,
    }


def result_dict(
    result: SysIdResult,
    *,
    files: Mapping[str, str] | None = None,
    extra: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """JSON-ready summary: `model.num` / `model.den` (V -> mrad), fits, errors, design."""
    fb = result.feedback
    out: dict[str, Any] = {
        'model': result.model.as_dict(),
        'controller_model': result.controller_fit.refined.as_dict(),
        'params': model_params(result),
        'estimator': result.frf.estimator,
        'closed_loop': result.closed_loop,
        'axes': list(result.axes),
        'sample_time_s': result.dt,
        'samples': result.n_samples,
        'skipped_samples': result.skipped_samples,
        'latency_samples': result.latency_samples,
        'band_hz': list(result.band_hz),
        'fit_points': result.fit_points,
        'welch': {'nperseg': result.frf.nperseg, 'averages': result.frf.averages},
        'coherence_in_band': _coherence_summary(result),
        'order': result.options.order,
        'zeros': result.options.zeros,
        'fit_delay': result.options.fit_delay,
        'fit': _fit_dict(result.fit),
        'controller_fit': _fit_dict(result.controller_fit),
        'differential_feedback': {
            'target_damping': fb.target_damping,
            'alpha': fb.alpha,
            'alpha_unit': 'V/(rad/s)',
            'damping_before': fb.damping_before,
            'damping_after': fb.damping_after,
            'compensated_den': list(fb.compensated_den),
            'note': fb.note,
        },
        'source': result.source,
        'notes': list(result.notes),
    }
    if files:
        out['files'] = dict(files)
    if extra:
        out.update(extra)
    return out


def _coherence_summary(result: SysIdResult) -> dict[str, float]:
    lo, hi = result.band_hz
    band = (result.frf.f_hz >= lo) & (result.frf.f_hz <= hi)
    c = result.frf.coherence[band]
    return {'min': float(c.min()), 'median': float(np.median(c)), 'mean': float(c.mean())}


def relative_errors(fitted: IdentifiedModel, truth: IdentifiedModel) -> dict[str, float]:
    """Relative coefficient errors of two models of the same structure [-] (else empty).

    Second order over a constant: k, b1, b0; otherwise num[i] and den[i]. Also the damping of
    the dominant mode and, when either has one, the delay.
    """
    if fitted.order != truth.order or fitted.n_zeros != truth.n_zeros:
        return {}
    out: dict[str, float] = {}
    if fitted.order == 2 and fitted.n_zeros == 0:
        out['k'] = fitted.num[0] / truth.num[0] - 1.0
        out['b1'] = fitted.den[1] / truth.den[1] - 1.0
        out['b0'] = fitted.den[2] / truth.den[2] - 1.0
    else:
        for i, (x, y) in enumerate(zip(fitted.num, truth.num, strict=True)):
            out[f'num[{i}]'] = x / y - 1.0 if y else x - y
        for i, (x, y) in enumerate(zip(fitted.den[1:], truth.den[1:], strict=True), start=1):
            out[f'den[{i}]'] = x / y - 1.0 if y else x - y
    out['damping'] = fitted.damping / truth.damping - 1.0
    if truth.delay_s > 0:
        out['delay_s'] = fitted.delay_s / truth.delay_s - 1.0
    return out
