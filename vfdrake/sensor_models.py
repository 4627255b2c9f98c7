"""Sensor models on plain numpy arrays (no Drake import): the JR3-like force/torque sensor and
the camera faults.

The thesis (1.2, 2.4) uses a JR3 six-axis sensor between joint six and the gripper, read at the
controller rate through its internal digital low-pass filter (125 Hz in the experiments); at the
1-3 N of the drawing task the raw signal and its noise are of the same magnitude.

Fault injection (``scenario.faults``, see :class:`vfdrake.scenario.FaultConfig`): the F/T model
adds a bias drift that starts at a given time and short rectangular spikes at seeded Poisson
times to its raw signal (they pass through the sensor's low-pass and averaging like a real
disturbance); :class:`CameraFaultModel` decides which frames a frame grabber drops and when a
camera is blinded.
"""
from __future__ import annotations

import math

import numpy as np

__all__ = ["ForceTorqueSensorModel", "CameraFaultModel"]


class ForceTorqueSensorModel:
    """Raw wrench + bias + drift + white noise, through a first-order low-pass, sampled.

    Between two output samples (period ``sample_period``) the true wrench is held constant
    (it is read once per sample from the plant) while the bias drifts and independent noise
    enters at every internal step ``dt`` of the sensor's raw signal. The first-order filter
    ``y[k+1] = a y[k] + (1 - a) x[k]`` with ``a = exp(-2 pi f_c dt)`` is then advanced
    exactly over the n = sample_period / dt internal steps in one vectorized call, so the
    statistics of the filtered noise are those of a filter running at 1/dt.

    Parameters
    ----------
    dt : float
        Internal step of the raw signal, s (1/8000 for the JR3).
    sample_period : float
        Output sample period, s.
    cutoff_hz : float
        Low-pass cut-off, Hz.
    noise_std : array_like, shape (6,)
        Raw white-noise standard deviation per internal step [N, N, N, N m, N m, N m].
    bias : array_like, shape (6,)
        Constant offset of the raw signal.
    drift_per_s : array_like, shape (6,)
        Linear bias drift per second.
    seed : int
        Seed of the noise; sample k's noise depends only on (seed, k), not on history.
    average : bool
        Report the mean of the filtered signal over the sample period (the sensor's DSP
        averaging its filtered samples between two reads) instead of its last value.
    fault_drift_per_s : array_like, shape (6,), optional
        Fault: an extra linear bias drift per second that starts at ``fault_drift_start``, s.
    spike_rate_per_s : float
        Fault: mean number of spikes per second (Poisson; their times depend only on (seed,
        sample index), like the noise).
    spike_magnitude : array_like, shape (6,), optional
        Fault: amplitude of one spike of the raw signal per axis; each spike has a random sign.
    spike_duration : float
        Fault: duration of one rectangular spike, s (it starts anywhere in a sample period and
        may reach into the next ones).
    """

    def __init__(self, dt, sample_period, cutoff_hz, noise_std, bias=None, drift_per_s=None, seed=0,
                 average=False, fault_drift_per_s=None, fault_drift_start=0.0, spike_rate_per_s=0.0,
                 spike_magnitude=None, spike_duration=1e-3):
        if dt <= 0 or sample_period < dt:
            raise ValueError(f"force sensor: need 0 < dt <= sample_period, got dt={dt}, "
                             f"sample_period={sample_period}")
        self.dt = float(dt)
        self.n_sub = max(1, int(round(sample_period / dt)))
        self.sample_period = self.n_sub * self.dt
        self.a = math.exp(-2.0 * math.pi * cutoff_hz * self.dt)
        self.noise_std = np.broadcast_to(np.asarray(noise_std, dtype=float), (6,)).copy()
        self.bias = np.zeros(6) if bias is None else np.asarray(bias, dtype=float).reshape(6)
        self.drift = np.zeros(6) if drift_per_s is None else np.asarray(drift_per_s, dtype=float).reshape(6)
        self.seed = int(seed)
        k = np.arange(self.n_sub)
        # Weight of the noise entering at internal step k on the output after n_sub steps.
        self._noise_weights = (1.0 - self.a) * self.a ** (self.n_sub - 1 - k)
        self._an = self.a ** self.n_sub
        # Mean of the filtered samples over one period (the averaging read), as weights of the
        # start value and of each raw sample: y_j = a y_(j-1) + (1 - a) x_j, j = 0..n-1.
        self._mean_weights = (1.0 - self.a ** (self.n_sub - k)) / self.n_sub
        self._mean_start = self.a * (1.0 - self._an) / ((1.0 - self.a) * self.n_sub) if self.a < 1.0 else 1.0
        self.average = bool(average)
        self.fault_drift = np.zeros(6) if fault_drift_per_s is None else \
            np.asarray(fault_drift_per_s, dtype=float).reshape(6)
        self.fault_drift_start = float(fault_drift_start)
        if spike_rate_per_s < 0 or spike_duration <= 0:
            raise ValueError(f"force sensor: need spike_rate_per_s >= 0 and spike_duration > 0, got "
                             f"{spike_rate_per_s}, {spike_duration}")
        self.spike_rate = float(spike_rate_per_s)
        self.spike_magnitude = np.zeros(6) if spike_magnitude is None else \
            np.asarray(spike_magnitude, dtype=float).reshape(6)
        self.spike_duration = float(spike_duration)

    def raw_offset(self, t):
        """Bias plus drift (and the fault drift once it has started) at time t, shape (6,)."""
        return self.bias + self.drift * t + self.fault_drift * max(0.0, t - self.fault_drift_start)

    def spikes(self, sample_index):
        """Spikes started in sample period ``sample_index``: (start times within the period in
        units of the period (m,), signs (m,)); they depend only on (seed, sample_index)."""
        if self.spike_rate <= 0 or not np.any(self.spike_magnitude):
            return np.zeros(0), np.zeros(0)
        rng = np.random.default_rng([self.seed, int(sample_index), 1])
        count = rng.poisson(self.spike_rate * self.sample_period)
        return rng.random(count), rng.choice([-1.0, 1.0], size=count)

    def spike_signal(self, sample_index):
        """Raw spike signal over the internal steps of sample period ``sample_index``, (n_sub, 6):
        the spikes started in this or earlier periods that still last."""
        signal = np.zeros((self.n_sub, 6))
        if self.spike_rate <= 0 or not np.any(self.spike_magnitude):
            return signal
        steps = np.arange(self.n_sub) * self.dt                   # internal step times in the period
        reach = int(math.ceil(self.spike_duration / self.sample_period))
        for back in range(reach + 1):
            j = int(sample_index) - back
            if j < 0:
                continue
            starts, signs = self.spikes(j)
            for start, sign in zip(starts * self.sample_period - back * self.sample_period, signs):
                on = (steps >= start) & (steps < start + self.spike_duration)
                signal[on] += sign * self.spike_magnitude
        return signal

    def advance(self, y, wrench_true, t, sample_index):
        """Filter state after one sample period, starting at time t from state y (6,).

        Returns the new filter state (6,); with ``average`` use :meth:`advance_with_reading`.
        """
        return self.advance_with_reading(y, wrench_true, t, sample_index)[0]

    def advance_with_reading(self, y, wrench_true, t, sample_index):
        """(new filter state, reading) after one sample period; reading = state unless averaging."""
        y_new, reading, _ = self.advance_with_readings(y, wrench_true, t, sample_index)
        return y_new, reading

    def advance_with_readings(self, y, wrench_true, t, sample_index):
        """(new filter state, reading, period mean) after one sample period from state y (6,).

        The reading is the new state, or the period mean with ``average``; the period mean (the
        filtered signal averaged over the period's internal steps) is what a tare averages.
        """
        rng = np.random.default_rng([self.seed, int(sample_index)])
        noise = rng.standard_normal((self.n_sub, 6)) * self.noise_std + self.spike_signal(sample_index)
        x_mean = np.asarray(wrench_true, dtype=float) + self.raw_offset(t + 0.5 * self.sample_period)
        y = np.asarray(y, dtype=float)
        # The first-order filter over the period's raw samples in closed form: the last value and
        # the mean are fixed weightings of the start value and of the samples (scipy's lfilter
        # gives the same, at a per-call cost).
        y_new = self._an * y + (1.0 - self._an) * x_mean + self._noise_weights @ noise
        mean = self._mean_start * y + (1.0 - self._mean_start) * x_mean + self._mean_weights @ noise
        return y_new, (mean if self.average else y_new), mean

    def filtered_noise_std(self):
        """Stationary standard deviation of the filtered noise, shape (6,)."""
        return self.noise_std * math.sqrt((1.0 - self.a) / (1.0 + self.a))


class CameraFaultModel:
    """Camera faults of one camera: dropped frames and a blinding interval (plain numpy).

    A frame grabber that drops a frame reports "no new frame": the consumer gets the previous
    image with its capture time again (:class:`vfdrake.systems.station_sensors.CameraCapture`
    implements that). A blinded camera (light into the lens, a covered lens) delivers new frames
    of a uniform gray level (255: saturated white, 0: black).

    Parameters
    ----------
    drop_probability : float
        Probability in [0, 1) that a frame is dropped; frame k's draw depends only on
        (seed, camera_index, k).
    blind_start, blind_duration : float
        The blinding interval [start, start + duration), s (duration 0: never blinded).
    blind_level : int
        Gray level of a blinded frame, 0-255.
    seed, camera_index : int
    """

    def __init__(self, drop_probability=0.0, blind_start=0.0, blind_duration=0.0, blind_level=255, seed=0,
                 camera_index=0):
        if not 0.0 <= drop_probability < 1.0:
            raise ValueError(f"camera fault: drop_probability must be in [0, 1), got {drop_probability}")
        if blind_duration < 0 or blind_start < 0:
            raise ValueError(f"camera fault: blind_start and blind_duration must be >= 0 s, got "
                             f"{blind_start}, {blind_duration}")
        if not 0 <= int(blind_level) <= 255:
            raise ValueError(f"camera fault: blind_level must be a gray level 0-255, got {blind_level}")
        self.drop_probability = float(drop_probability)
        self.blind_start, self.blind_duration = float(blind_start), float(blind_duration)
        self.blind_level = int(blind_level)
        self.seed, self.camera_index = int(seed), int(camera_index)

    def dropped(self, frame_index):
        """True if frame ``frame_index`` is dropped (seeded, history-free)."""
        if self.drop_probability <= 0.0:
            return False
        return bool(np.random.default_rng([self.seed, self.camera_index, int(frame_index), 2]).random()
                    < self.drop_probability)

    def blinded(self, t):
        """True while the camera is blinded at time t, s."""
        return self.blind_duration > 0.0 and self.blind_start <= t < self.blind_start + self.blind_duration

    @property
    def active(self):
        return self.drop_probability > 0.0 or self.blind_duration > 0.0
