"""Sensor models on plain numpy arrays (no Drake import): the JR3-like force/torque sensor.

The thesis (1.2, 2.4) uses a JR3 six-axis sensor between joint six and the gripper, read at the
controller rate through its internal digital low-pass filter (125 Hz in the experiments); at the
1-3 N of the drawing task the raw signal and its noise are of the same magnitude.
"""
from __future__ import annotations

import math

import numpy as np

__all__ = ["ForceTorqueSensorModel"]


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
    """

    def __init__(self, dt, sample_period, cutoff_hz, noise_std, bias=None, drift_per_s=None, seed=0,
                 average=False):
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
        self.average = bool(average)

    def raw_offset(self, t):
        """Bias plus drift at time t, shape (6,)."""
        return self.bias + self.drift * t

    def advance(self, y, wrench_true, t, sample_index):
        """Filter state after one sample period, starting at time t from state y (6,).

        Returns the new filter state (6,); with ``average`` use :meth:`advance_with_reading`.
        """
        return self.advance_with_reading(y, wrench_true, t, sample_index)[0]

    def advance_with_reading(self, y, wrench_true, t, sample_index):
        """(new filter state, reading) after one sample period; reading = state unless averaging."""
        rng = np.random.default_rng([self.seed, int(sample_index)])
        noise = rng.standard_normal((self.n_sub, 6)) * self.noise_std
        x_mean = np.asarray(wrench_true, dtype=float) + self.raw_offset(t + 0.5 * self.sample_period)
        y = np.asarray(y, dtype=float)
        if not self.average:
            y_new = self._an * y + (1.0 - self._an) * x_mean + self._noise_weights @ noise
            return y_new, y_new
        from scipy.signal import lfilter
        x = x_mean + noise                                   # (n, 6) raw samples
        trajectory, _ = lfilter([1.0 - self.a], [1.0, -self.a], x, axis=0, zi=(self.a * y)[None, :])
        return trajectory[-1], trajectory.mean(axis=0)

    def filtered_noise_std(self):
        """Stationary standard deviation of the filtered noise, shape (6,)."""
        return self.noise_std * math.sqrt((1.0 - self.a) / (1.0 + self.a))
