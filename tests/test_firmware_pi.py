"""firmware.pi: one wheel's PI step response against the analytic sampled closed loop.

The reference response is computed independently with python-control: the motor of
plant.motor (eq. 1 there, lumped as in paper eq. 27) is discretised exactly (ZOH) at the RTI
period, the HAL's one-tick transport delay and the backward-difference speed estimate are
transfer functions, and the PI law C(z) = kp + ki T z/(z−1) closes the loop. That linear
response is what the float PI must reproduce to rounding error (no quantisation), and what
the 16-bit fixed-point PI, seeing real encoder counts through the HAL, must follow within
the quantisation tolerance stated in the test.
"""

from __future__ import annotations

import control
import numpy as np
import pytest

from firmware.hal import DUTY_MAX, HalBank, encoder_delta
from firmware.pi import FixedPI, FloatPI, WheelPI, sat16
from plant.motor import MotorParams, WheelBank

P = MotorParams()
T = 0.01  # RTI period, s
DT = 0.001  # plant step, s
KP, KI = 2.0, 56.0


def analytic_closed_loop(r: float, n: int) -> np.ndarray:
    """v(kT), k = 0..n-1, of the sampled closed loop for a reference step r at k = 0."""
    a = P.pole
    b = P.force_per_duty / P.mass  # dv/dt = -a v + b d
    # states (v, x), input duty, outputs v and x
    plant = control.ss([[-a, 0.0], [1.0, 0.0]], [[b], [0.0]], np.eye(2), np.zeros((2, 1)))
    pd = control.c2d(plant, T, method="zoh")
    Pv = control.ss2tf(pd[0, 0])
    Px = control.ss2tf(pd[1, 0])
    z = control.tf([1, 0], [1], T)
    delay = 1 / z  # duty computed at tick k is latched and applied from tick k+1
    C = KP + KI * T * z / (z - 1)  # the integrator includes the current error
    H = (1 - 1 / z) / T  # y_k = (x_k - x_{k-1}) / T
    L = C * delay * H * Px
    r_to_v = control.minreal(C * delay * Pv / (1 + L), verbose=False)
    t = np.arange(n) * T
    return control.forced_response(r_to_v, t, r * np.ones(n)).outputs


def float_loop(r: float, n: int) -> np.ndarray:
    """FloatPI driving the WheelBank, speed from the exact travel, unquantised duty."""
    wb = WheelBank(1)
    pi = FloatPI(KP, KI, T)
    pending = applied = 0.0
    x_prev = 0.0
    out = []
    for _ in range(n):
        applied = pending  # latch
        out.append(wb.velocity_local[0, 0])
        x = wb.travel[0, 0]
        pending = pi.update(r, (x - x_prev) / T)
        x_prev = x
        for _ in range(round(T / DT)):
            wb.step([[applied, 0.0]], None, DT)
    return np.array(out)


def hal_loop(r, n, mode="fixed", anti_windup=True, load=None):
    """The firmware's way: WheelBank -> encoder -> HAL latch -> WheelPI -> duty register."""
    wb = WheelBank(1)
    hal = HalBank(1)
    reg = hal.registers(0)
    pi = WheelPI(KP, KI, T, P.counts_per_metre, DUTY_MAX, mode, anti_windup)
    prev = 0
    v, duty = [], []
    for k in range(n):
        hal.write_inputs(wb.encoder_counts, None)
        hal.latch()
        v.append(wb.velocity_local[0, 0])
        c = reg.encoder_counts[0]
        ref = r(k) if callable(r) else r
        reg.set_duty(pi.update(ref, encoder_delta(c, prev)), 0)
        prev = c
        duty.append(reg.duty[0])
        f = 0.0 if load is None else load(k)
        for _ in range(round(T / DT)):
            wb.step(hal.duty_fraction(), [[f, 0.0]], DT, load_frame="local")
    return np.array(v), np.array(duty)


def test_float_pi_step_equals_the_analytic_closed_loop() -> None:
    n = 80
    want = analytic_closed_loop(0.2, n)
    got = float_loop(0.2, n)
    # only rounding error: exact discretisation on both sides
    np.testing.assert_allclose(got, want, atol=1e-9)
    assert want[-1] == pytest.approx(0.2, abs=1e-4)  # integral action
    assert want.max() > 0.21  # the response has dynamics worth checking (overshoot)


# Quantisation tolerance: one encoder count per tick is 1/(cpm T) = 5.2 mm/s of speed
# estimate (kp x that = 1.05 % duty), one duty step 1/255 of full scale = 2.1 mm/s of steady
# speed. The estimate's error is a bounded sawtooth (it does not accumulate: the position is
# exact to one count) and the motor low-passes it, so we require max |error| < 4 mm/s (2 %
# of the step, < one count per tick), RMS < 1.5 mm/s, and the mean over the last 0.3 s within
# 1 mm/s of the reference (the integrator sums counts, so quantisation does not bias it).
@pytest.mark.parametrize("mode", ["fixed", "float"])
def test_pi_through_the_hal_follows_the_analytic_closed_loop(mode) -> None:
    n = 100
    want = analytic_closed_loop(0.2, n)
    got, duty = hal_loop(0.2, n, mode)
    err = got - want
    assert np.abs(err).max() < 0.004
    assert np.sqrt(np.mean(err**2)) < 0.0015
    assert abs(got[-30:].mean() - 0.2) < 0.001
    assert np.all(np.abs(duty) <= DUTY_MAX)


def test_fixed_and_float_modes_agree_to_quantisation() -> None:
    a, _ = hal_loop(0.15, 80, "fixed")
    b, _ = hal_loop(0.15, 80, "float")
    assert np.abs(a - b).max() < 0.006


def windup_case(mode, anti_windup):
    # a 6 N load stalls the wheel below its 0.3 m/s reference for 0.4 s (max speed under it
    # is (12 - 6)/22.5 = 0.267 m/s): the duty saturates; then the load is released.
    return hal_loop(0.3, 120, mode, anti_windup, load=lambda k: 6.0 if k < 40 else 0.0)


@pytest.mark.parametrize("mode", ["fixed", "float"])
def test_saturation_and_anti_windup_are_visible(mode) -> None:
    v_aw, d_aw = windup_case(mode, True)
    v_no, d_no = windup_case(mode, False)
    # saturated at full scale while stalled; with conditional integration the frozen
    # integrator leaves the output just at the limit (p + I ≈ u_max), without it is pinned
    assert np.all(d_no[10:40] == DUTY_MAX)
    assert np.all(d_aw[10:40] >= 0.95 * DUTY_MAX) and np.any(d_aw[:40] == DUTY_MAX)
    assert v_aw[30:40].max() < 0.268  # cannot reach the reference under the load
    over_aw = v_aw[40:].max() - 0.3
    over_no = v_no[40:].max() - 0.3
    # without anti-windup the wound-up integrator overshoots more; in fixed point the int16
    # integrator itself stops at ±256 duty counts, which limits (but does not prevent) it
    margin = 0.08 if mode == "float" else 0.01
    assert over_no > over_aw + margin
    # and both recover to the reference
    assert abs(v_aw[-10:].mean() - 0.3) < 0.003
    assert abs(v_no[-10:].mean() - 0.3) < 0.005


def test_load_disturbance_is_rejected_by_integral_action() -> None:
    v, _ = hal_loop(0.2, 150, "fixed", load=lambda k: 2.0 if k >= 60 else 0.0)
    dip = 0.2 - v[60:80].min()
    assert dip > 0.005  # the load step is felt...
    assert abs(v[-30:].mean() - 0.2) < 0.002  # ...and rejected


def test_fixed_point_arithmetic_stays_in_16_bits() -> None:
    pi = FixedPI(KP, KI, T, P.counts_per_metre)
    for r, d in [(32767, -2048), (-32768, 2047), (32767, 0), (0, 30000)]:
        for _ in range(50):
            u = pi.update(r, d)
            assert -DUTY_MAX <= u <= DUTY_MAX
            assert -32768 <= pi.integrator <= 32767
    assert sat16(1 << 20) == 32767 and sat16(-(1 << 20)) == -32768
    # gain scaling: kp in Q8 of duty-Q7 per speed-Q4
    assert pi.kp_q == round(KP * DUTY_MAX / (P.counts_per_metre * T) * 2**11)


def test_gains_that_do_not_fit_16_bits_are_refused() -> None:
    with pytest.raises(ValueError, match="kp too large"):
        FixedPI(50.0, 1.0, T, P.counts_per_metre)
    with pytest.raises(ValueError, match="mode"):
        WheelPI(1, 1, T, 1000.0, mode="double")
    with pytest.raises(ValueError, match="period"):
        FloatPI(1, 1, 0.0)


@pytest.mark.parametrize(
    ("value", "positive_ok", "nonneg_ok"),
    [
        (0.01, True, True),
        (3, True, True),
        (np.float64(0.5), True, True),
        (True, True, True),  # a bool is an int (as it always was)
        (0.0, False, True),
        (0, False, True),
        (-1e-9, False, False),
        (float("inf"), False, False),
        (float("nan"), False, False),
        (np.float32(0.5), False, False),  # neither int nor float
        ("1", False, False),
        (None, False, False),
    ],
)
def test_each_setting_is_validated_with_its_name(value, positive_ok, nonneg_ok) -> None:
    """Every numeric setting of the three loops is checked alike, with a message naming it
    (the quick path for a plain float must refuse exactly what the general check does)."""
    cpm = P.counts_per_metre
    cases = [  # (build with `value` in one place, its name, must be > 0)
        (lambda v: FixedPI(v, 1.0, T, cpm), "kp", False),
        (lambda v: FixedPI(1.0, v, T, cpm), "ki", False),
        (lambda v: FixedPI(1.0, 1.0, v, cpm), "period", True),
        (lambda v: FixedPI(1.0, 1.0, T, v), "counts_per_metre", True),
        (lambda v: FloatPI(v, 1.0, T), "kp", False),
        (lambda v: FloatPI(1.0, v, T), "ki", False),
        (lambda v: FloatPI(1.0, 1.0, v), "period", True),
        (lambda v: FloatPI(1.0, 1.0, T, v), "u_max", True),
        (lambda v: WheelPI(v, 1.0, T, cpm), "kp", False),
        (lambda v: WheelPI(1.0, v, T, cpm, mode="float"), "ki", False),
        (lambda v: WheelPI(1.0, 1.0, v, cpm), "period", True),
        (lambda v: WheelPI(1.0, 1.0, T, v, mode="float"), "counts_per_metre", True),
    ]
    for build, name, positive in cases:
        ok = positive_ok if positive else nonneg_ok
        if ok:  # accepted (a fixed-point loop may still find the scaled gains too large)
            try:
                build(value)
            except ValueError as exc:
                assert "too large for the 16-bit" in str(exc), (name, exc)
            continue
        bound = "> 0" if positive else ">= 0"
        with pytest.raises(ValueError) as err:
            build(value)
        assert str(err.value) == f"{name} must be a finite number {bound}, got {value!r}"


def test_wheel_loops_start_alike_in_both_modes() -> None:
    """A WheelPI in either mode starts at rest: duty 0 for no reference and no motion, and
    a reset returns it there."""
    for mode in ("fixed", "float"):
        pi = WheelPI(KP, KI, T, P.counts_per_metre, mode=mode)
        assert (pi.fixed is not None) == (mode == "fixed")
        assert pi.update(0.0, 0) == 0
        assert pi.update(0.2, 0) > 0
        pi.reset()
        assert pi.update(0.0, 0) == 0


@pytest.mark.parametrize("anti_windup", [True, False])
@pytest.mark.parametrize(("kp", "ki"), [(KP, KI), (0.5, 5.0), (6.0, 300.0), (0.0, 0.0)])
def test_fast_fixed_point_update_is_bit_exact_with_the_reference_transcription(
    kp, ki, anti_windup
) -> None:
    """FixedPI.update skips int16 saturations it can prove are no-ops; it must agree with
    FixedPI.update_reference (every sum and product saturated, step by step) bit for bit,
    duty and integrator and saturation flag, over random and extreme inputs."""
    rng = np.random.default_rng(7)
    fast = FixedPI(kp, ki, T, P.counts_per_metre, anti_windup=anti_windup)
    ref = FixedPI(kp, ki, T, P.counts_per_metre, anti_windup=anti_windup)
    small = rng.integers(-40, 41, 3000)
    big = rng.integers(-4000, 4001, 1000)
    edge = np.array([-2049, -2048, -2047, 2046, 2047, 2048, 2049, -32768, 32767, 0] * 20)
    deltas = np.concatenate([small, big, edge, small])
    refs = rng.integers(-2500, 2501, len(deltas))
    refs[rng.random(len(deltas)) < 0.05] = 32767
    refs[rng.random(len(deltas)) < 0.05] = -32768
    for r, d in zip(refs.tolist(), deltas.tolist(), strict=True):
        assert fast.update(r, d) == ref.update_reference(r, d), (r, d)
        assert fast.integrator == ref.integrator
        assert fast.saturated == ref.saturated
    # the fast bounds follow the gains when they are changed
    fast.kp_q = ref.kp_q = 32767
    for r, d in zip(refs[:500].tolist(), deltas[:500].tolist(), strict=True):
        assert fast.update(r, d) == ref.update_reference(r, d)
