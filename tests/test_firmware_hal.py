"""firmware.hal: double-buffered registers latched at tick boundaries."""

from __future__ import annotations

import numpy as np
import pytest

from firmware.hal import DUTY_MAX, HalBank, encoder_delta


def test_inputs_and_outputs_cross_only_at_the_latch() -> None:
    hal = HalBank(3)
    r = hal.registers(1)
    hal.write_inputs(np.array([[1, 2], [3, 4], [5, 6]]), np.array([False, True, False]))
    assert r.encoder_counts == (0, 0) and r.presence is False  # not latched yet
    r.set_duty(100, -300)
    assert hal.duty[1].tolist() == [0, 0]  # the plant still sees the old duty
    hal.latch()
    assert r.encoder_counts == (3, 4) and r.presence is True
    assert hal.duty[1].tolist() == [100, -DUTY_MAX]  # saturated to the 8-bit register
    np.testing.assert_allclose(hal.duty_fraction()[1], [100 / 255, -1.0])
    assert hal.ticks == 1


def test_cell_order_within_a_tick_does_not_matter() -> None:
    rng = np.random.default_rng(0)
    duties = rng.integers(-255, 256, (100, 2))
    outs = []
    for order in (np.arange(100), rng.permutation(100)):
        hal = HalBank(100)
        for i in order:
            hal.registers(int(i)).set_duty(*duties[i])
        hal.latch()
        outs.append(hal.duty.copy())
    np.testing.assert_array_equal(outs[0], outs[1])
    np.testing.assert_array_equal(outs[0], duties)


def test_encoder_delta_wraps_like_16_bit_counters() -> None:
    assert encoder_delta(5, 3) == 2
    assert encoder_delta(-32768, 32767) == 1
    assert encoder_delta(32767, -32768) == -1


def test_arguments_are_validated() -> None:
    with pytest.raises(ValueError, match="encoder_counts"):
        HalBank(2).write_inputs(np.zeros((3, 2)))
    with pytest.raises(ValueError, match="cell"):
        HalBank(2).registers(2)
