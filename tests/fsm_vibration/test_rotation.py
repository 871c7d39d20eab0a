"""The base rotation: an independent series that leaves the linear one as it was."""

from __future__ import annotations

import numpy as np
import pytest

from fsm_vibration import VibrationConfig, VibrationSource
from fsm_vibration.errors import VibrationError


def test_rotation_is_independent_and_leaves_the_linear_series_bitwise() -> None:
    plain = VibrationSource(config=VibrationConfig(rms_g=5.0), dt=2e-4).generate(40000)
    rot = VibrationSource(config=VibrationConfig(rms_g=5.0, rotation_scale=0.5), dt=2e-4).generate(
        40000
    )
    np.testing.assert_array_equal(plain.mirror, rot.mirror)
    np.testing.assert_array_equal(plain.table, rot.table)
    assert np.all(plain.angular == 0)
    # The extra axes of a four-axis synthesis of the same seed (their own child streams of
    # it, so independent by construction), scaled: the same spectrum through the same mount.
    four = VibrationSource(config=VibrationConfig(rms_g=5.0), dt=2e-4, n_axes=4).generate(40000)
    np.testing.assert_array_equal(rot.angular, 0.5 * four.mirror[:, 2:])
    # and the statistics say so too (a narrowband series: a loose bound on the correlation)
    for a in range(2):
        assert abs(np.corrcoef(rot.angular[:, a], rot.mirror[:, a])[0, 1]) < 0.35


def test_rotation_streams_like_the_rest() -> None:
    cfg = VibrationConfig(rms_g=5.0, rotation_scale=1.0)
    src = VibrationSource(config=cfg, dt=2e-4)
    parts = [src.next(n).angular for n in (1, 999, 5000, 3)]
    np.testing.assert_array_equal(np.concatenate(parts), src.generate(6003).angular)


def test_negative_rotation_is_rejected() -> None:
    with pytest.raises(VibrationError, match='rotation_scale'):
        VibrationConfig(rotation_scale=-1.0)
