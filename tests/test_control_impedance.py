"""control/impedance.py: the impedance law on a spring plant (steady force, time constant), its
modes, its reduction to the P law, and its parameter checks."""
import numpy as np
import pytest

from vfdrake.control.force_law import ForceLawParameters, force_law_screw, force_rate
from vfdrake.control.impedance import (ImpedanceParameters, check_impedance_parameters, impedance_screw,
                                       impedance_steady_state_force, impedance_time_constant, impedance_update)


def simulate_spring_plant(parameters, plant_stiffness, period, seconds, force_reference=2.0, surface_offset=0.0,
                          reference_step=None):
    """The law on an ideal velocity-following robot pressing a spring: F = k (z - z_s)^+.

    The law's contact starts at F = 0 (x = 0); the true surface lies ``surface_offset`` nearer.
    Returns (times, forces)."""
    state = [0.0, 0.0]
    z = 0.0                                   # holder position beyond the law's surface, m
    times, forces = [], []
    for n in range(int(round(seconds / period))):
        t = n * period
        F_r = force_reference if reference_step is None or t < reference_step[0] else reference_step[1]
        F = plant_stiffness * max(0.0, z + surface_offset)
        velocity, state = impedance_update(state, F, F_r, 2, period, parameters)
        z += period * velocity
        times.append(t)
        forces.append(F)
    return np.array(times), np.array(forces)


def test_steady_state_is_the_reference_on_the_nominal_spring():
    p = ImpedanceParameters(stiffness=100.0, damping=250.0, pen_stiffness=400.0)
    t, F = simulate_spring_plant(p, 400.0, 1 / 15, 10.0)
    assert F[-1] == pytest.approx(2.0, abs=1e-4), f"steady force {F[-1]:.5f} N, expected F_r = 2 N"
    assert F.max() <= 2.0 + 1e-9, "a first-order approach from the surface does not overshoot"


def test_step_response_time_constant_is_damping_over_effective_stiffness():
    p = ImpedanceParameters(stiffness=100.0, damping=250.0, pen_stiffness=400.0)
    tau = impedance_time_constant(p, 400.0)
    assert tau == pytest.approx(0.5)
    period = 1e-3
    t, F = simulate_spring_plant(p, 400.0, period, 6.0, reference_step=(4.0, 2.5))
    after = t >= 4.0
    rise = (F[after] - 2.0) / 0.5
    t63 = t[after][np.argmax(rise >= 1 - np.exp(-1))] - 4.0
    assert t63 == pytest.approx(tau, rel=0.01), f"63 % rise after {t63:.4f} s, D/(K+k) = {tau} s"


def test_stiffness_mismatch_and_surface_offset_shift_the_steady_force_as_predicted():
    p = ImpedanceParameters(stiffness=100.0, damping=250.0, pen_stiffness=400.0)
    for k, offset in ((300.0, 0.0), (500.0, 0.0), (400.0, 0.002), (400.0, -0.001)):
        predicted = impedance_steady_state_force(2.0, p, k, offset)
        _, F = simulate_spring_plant(p, k, 1 / 15, 15.0, surface_offset=offset)
        assert F[-1] == pytest.approx(predicted, abs=1e-4), f"k={k}, offset={offset}: {F[-1]:.4f} vs {predicted:.4f}"
    assert impedance_steady_state_force(2.0, p, 400.0, 0.002) == pytest.approx(2.0 + 80.0 * 0.002), \
        "a surface 2 mm nearer adds K k/(K+k) * 2 mm = 0.16 N"
    # The P law (K = 0) holds F_r whatever the stiffness or the surface.
    p_law = ImpedanceParameters(stiffness=0.0, damping=200.0, pen_stiffness=400.0)
    assert impedance_steady_state_force(2.0, p_law, 300.0, 0.002) == pytest.approx(2.0)


def test_zero_stiffness_is_the_p_law_with_gain_one_over_damping():
    p = ImpedanceParameters(stiffness=0.0, damping=200.0)
    for F in (0.0, 1.5, 2.0, 3.2):
        velocity, _ = impedance_update([0.004, 0.0], F, 2.0, 2, 1 / 15, p)
        assert velocity == pytest.approx(force_rate(2.0, F, 1 / 200.0))
    vision = [0.01, -0.002, 0.001, 0.0, 0.0, 0.0]
    velocity, _ = impedance_update([0.0, 0.0], 1.0, 2.0, 2, 1 / 15, p)
    assert np.allclose(impedance_screw(vision, velocity, 2, p),
                       force_law_screw(vision, 1.0, 2.0, 2, ForceLawParameters(gain=1 / 200.0)))


def test_modes_other_than_force_control_are_the_p_law_and_track_the_contact():
    p = ImpedanceParameters()
    vision = [0.01, 0.0, 0.001, 0.0, 0.0, 0.0]
    for mode in (0, 1, 3, 4):
        velocity, state = impedance_update([0.01, 0.002], 0.8, 2.0, mode, 1 / 15, p)
        assert state == pytest.approx([0.8 / 400.0, 0.0]), f"mode {mode}: the state follows the contact, F / k_z"
        assert np.allclose(impedance_screw(vision, velocity, mode, p),
                           force_law_screw(vision, 0.8, 2.0, mode, ForceLawParameters()))
    assert impedance_update([0.01, 0.0], -0.3, 2.0, 1, 1 / 15, p)[1][0] == 0.0, "no negative contact displacement"
    assert impedance_update([0.0, 0.0], -50.0, 2.0, 2, 1 / 15, p)[0] == pytest.approx(p.max_press_speed), \
        "bounded by max_press_speed"


def test_inertia_gives_a_second_order_response_that_settles_at_the_reference():
    p = ImpedanceParameters(stiffness=100.0, damping=100.0, inertia=40.0, pen_stiffness=400.0)
    check_impedance_parameters(p, 1 / 15)
    t, F = simulate_spring_plant(p, 400.0, 1 / 15, 30.0)
    assert F[-1] == pytest.approx(2.0, abs=1e-3)
    # wn^2 = (K + k) / M = 12.5, zeta = D / (2 sqrt((K + k) M)) = 0.35: continuous overshoot 30 %.
    overshoot = F.max() / 2.0 - 1.0
    assert 0.2 < overshoot < 0.4, f"overshoot {100 * overshoot:.1f} %, expected ~30 % (zeta 0.35)"


def test_bad_parameters_are_named():
    with pytest.raises(ValueError, match="damping"):
        check_impedance_parameters(ImpedanceParameters(damping=0.0), 1 / 15)
    with pytest.raises(ValueError, match="stiffness"):
        check_impedance_parameters(ImpedanceParameters(stiffness=-1.0), 1 / 15)
    with pytest.raises(ValueError, match="inertia .* too small"):
        check_impedance_parameters(ImpedanceParameters(inertia=1.0), 1 / 15)
    with pytest.raises(ValueError, match="pen_stiffness"):
        check_impedance_parameters(ImpedanceParameters(pen_stiffness=0.0), 1 / 15)


def test_the_approach_starts_the_displacement_at_the_commands_lead():
    p = ImpedanceParameters(approach_speed=0.006, contact_lag=0.2)
    assert impedance_update([0.0, 0.0], 0.8, 2.0, 1, 1 / 15, p)[1][0] == pytest.approx(0.8 / 400.0 + 0.0012), \
        "in contact during the approach the command leads the measured force by approach_speed * lag"
    assert impedance_update([0.0, 0.0], 0.0, 2.0, 1, 1 / 15, p)[1][0] == 0.0, "no contact yet: no lead"
    assert impedance_update([0.0, 0.0], 0.8, 2.0, 0, 1 / 15, p)[1][0] == pytest.approx(0.002), "vision only: no lead"
    with pytest.raises(ValueError, match="contact_lag"):
        check_impedance_parameters(ImpedanceParameters(contact_lag=-0.1), 1 / 15)
