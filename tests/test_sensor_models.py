"""The JR3-like force/torque sensor model: low-pass, noise statistics, bias, reproducibility."""
import numpy as np
import pytest

from vfdrake.sensor_models import ForceTorqueSensorModel


def run(model, wrench, samples, y0=None):
    y = np.zeros(6) if y0 is None else y0
    out = []
    for k in range(samples):
        y = model.advance(y, wrench, k * model.sample_period, k)
        out.append(y)
    return np.array(out)


def test_filtered_noise_has_the_predicted_standard_deviation():
    model = ForceTorqueSensorModel(dt=1 / 8000, sample_period=1 / 30, cutoff_hz=125.0,
                                   noise_std=[1.5] * 3 + [0.05] * 3, seed=3)
    y = run(model, np.zeros(6), 3000)[10:]
    predicted = model.filtered_noise_std()
    measured = y.std(axis=0)
    assert np.allclose(measured, predicted, rtol=0.05), f"measured {measured}, predicted {predicted}"
    # The raw noise (1.5 N) is of the magnitude of a 1-3 N signal (thesis 2.4); the 125 Hz
    # filter of an 8 kHz signal leaves about a fifth of it.
    assert 0.2 < predicted[0] < 0.5


def test_low_pass_settles_to_the_true_wrench_plus_bias():
    bias = np.array([0.3, -0.2, 0.1, 0.0, 0.01, 0.0])
    model = ForceTorqueSensorModel(dt=1e-3, sample_period=0.01, cutoff_hz=125.0, noise_std=0.0, bias=bias)
    wrench = np.array([1.0, 2.0, -3.0, 0.1, 0.2, 0.3])
    y = run(model, wrench, 5)
    assert np.allclose(y[-1], wrench + bias, atol=1e-9)
    # one 10 ms sample of a 125 Hz first-order filter from zero: 1 - exp(-2 pi 125 0.01)
    assert y[0][0] == pytest.approx((1 + 0.3) * (1 - np.exp(-2 * np.pi * 125 * 0.01)), rel=1e-9)


def test_noise_of_a_sample_depends_only_on_seed_and_index():
    model = ForceTorqueSensorModel(dt=1e-3, sample_period=1 / 30, cutoff_hz=125.0, noise_std=1.0, seed=7)
    a = model.advance(np.zeros(6), np.zeros(6), 0.0, 42)
    b = model.advance(np.zeros(6), np.zeros(6), 5.0, 42)
    c = model.advance(np.zeros(6), np.zeros(6), 0.0, 43)
    assert np.array_equal(a, b) and not np.array_equal(a, c)


def test_bias_drift():
    model = ForceTorqueSensorModel(dt=1e-3, sample_period=0.1, cutoff_hz=125.0, noise_std=0.0,
                                   drift_per_s=[0.5, 0, 0, 0, 0, 0])
    y = run(model, np.zeros(6), 100)
    assert y[-1][0] == pytest.approx(0.5 * (99 * 0.1 + 0.05), abs=2e-3)


def test_bad_periods_are_refused():
    with pytest.raises(ValueError, match="sample_period"):
        ForceTorqueSensorModel(dt=1e-3, sample_period=1e-4, cutoff_hz=125.0, noise_std=0.0)


def test_averaged_reading_has_less_noise_and_the_same_mean():
    kwargs = dict(dt=1 / 8000, sample_period=1 / 30, cutoff_hz=125.0, noise_std=1.5, seed=5)
    last = ForceTorqueSensorModel(**kwargs)
    mean = ForceTorqueSensorModel(**kwargs, average=True)
    wrench = np.array([2.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    y_mean, readings = np.zeros(6), []
    for k in range(600):
        y_mean, reading = mean.advance_with_reading(y_mean, wrench, k / 30, k)
        readings.append(reading)
    readings = np.array(readings)[5:]
    assert readings[:, 0].mean() == pytest.approx(2.0, abs=0.02)
    assert readings[:, 0].std() < 0.3 * last.filtered_noise_std()[0], "averaging over the read period"


def readings(model, samples, wrench=None):
    wrench = np.zeros(6) if wrench is None else wrench
    y, out = np.zeros(6), []
    for k in range(samples):
        y, reading = model.advance_with_reading(y, wrench, k * model.sample_period, k)
        out.append(reading)
    return np.array(out)


def test_fault_drift_starts_at_its_time_along_its_axis():
    model = ForceTorqueSensorModel(dt=1e-3, sample_period=0.1, cutoff_hz=125.0, noise_std=0.0, average=True,
                                   fault_drift_per_s=[0.0, 0.0, 0.5, 0.0, 0.0, 0.0], fault_drift_start=2.0)
    r = readings(model, 60)
    assert np.abs(r[:19]).max() < 1e-9, "no drift before its start"
    assert r[-1][2] == pytest.approx(0.5 * (59 * 0.1 + 0.05 - 2.0), abs=0.01), "0.5 N/s since t = 2 s"
    assert np.abs(r[:, [0, 1, 3, 4, 5]]).max() < 1e-9, "only along the sensor z"


def test_spikes_are_seeded_poisson_and_a_short_spike_is_attenuated_by_the_sensor_averaging():
    kwargs = dict(dt=1 / 8000, sample_period=1 / 30, cutoff_hz=125.0, noise_std=0.0, average=True, seed=4,
                  spike_rate_per_s=2.0, spike_magnitude=[0.0, 0.0, 300.0, 0.0, 0.0, 0.0], spike_duration=1e-3)
    model = ForceTorqueSensorModel(**kwargs)
    r = readings(model, 3000)                      # 100 s
    count = sum(len(model.spikes(k)[0]) for k in range(3000))
    assert 150 <= count <= 250, f"{count} spikes in 100 s at 2 per second"
    hit = np.abs(r[:, 2]) > 0.5
    assert 0.8 * count <= hit.sum() <= 2 * count, "each spike shows in one or two sensor samples"
    # A 1 ms spike averaged over a 33 ms read: at most 300 N x 1/33 ~ 9 N (less when it straddles two
    # reads), never the raw 300 N; two spikes in one read at most double that.
    one = 300.0 * 1e-3 * 30
    assert 0.3 * one < np.median(np.abs(r[hit, 2])) <= 1.01 * one, np.median(np.abs(r[hit, 2]))
    assert np.abs(r[:, 2]).max() <= 2.02 * one
    assert np.array_equal(r, readings(ForceTorqueSensorModel(**kwargs), 3000)), "reproducible"


def test_camera_fault_model_drops_a_seeded_fraction_and_blinds_an_interval():
    from vfdrake.sensor_models import CameraFaultModel
    model = CameraFaultModel(drop_probability=0.2, blind_start=1.0, blind_duration=0.5, seed=3)
    drops = np.array([model.dropped(k) for k in range(5000)])
    assert 0.18 < drops.mean() < 0.22
    assert np.array_equal(drops[:100], [CameraFaultModel(0.2, seed=3).dropped(k) for k in range(100)])
    assert not model.blinded(0.99) and model.blinded(1.0) and model.blinded(1.49) and not model.blinded(1.5)
    with pytest.raises(ValueError, match="blind_start and blind_duration"):
        CameraFaultModel(blind_duration=-1.0)
