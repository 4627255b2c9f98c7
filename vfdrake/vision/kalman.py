"""Kalman tracking of image feature points (thesis section 2.3, "Tracking image features").

Each image coordinate (u or v of one feature point in one camera) is an independent
second-order system with state ``x = (position, velocity)`` in (px, px/s), thesis eqs. 2.34-2.35::

    x(k+1) = A x(k) + B u(k) + eps_x(k),     A = [[1, h], [0, a]],  B = (0, 1 - a)',
    y(k)   = C x(k) + eps_y(k),              C = (1, 0),            a = exp(-h / T_rob),

where ``u(k) = J''(r) rdot(k)`` is the image velocity (px/s) that the commanded velocity screw
``rdot(k)`` would give through the image-Jacobian row ``J''`` of that coordinate; the caller
passes that product (the robot's first-order velocity response with time constant ``T_rob``,
~100 ms in the thesis, turns it into the actual image velocity). The noise covariances default
to the thesis's values (eq. 2.36): ``R1 = diag(0.5, 10)``, ``R2 = 0.5``, ``R12 = (0, 0)'``.

The filter is written in the *predictor form* of the thesis (eqs. 2.37-2.39): the stored
estimate is the one-step prediction ``xhat(k | k-1)``; one update with the measurement
``y(k)`` and the command ``u(k)`` gives ``xhat(k+1 | k)``::

    K(k)        = (A P(k) C' + R12) (R2 + C P(k) C')^-1                          (2.37)
    xhat(k+1)   = A xhat(k) + B u(k) + K(k) (y(k) - C xhat(k))                    (2.38)
    P(k+1)      = A P(k) A' + R1 - K(k) (C P(k) A' + R12')                       (2.39)

The predicted position ``C xhat(k | k-1)`` is where the search window for frame ``k`` goes.
A missed detection sets ``K = 0``: the feature coasts on the model and its covariance grows.
After ``max_misses`` consecutive misses the feature is reported lost and no longer updated
(re-initialise it, e.g. from :mod:`vfdrake.vision.detection`).

The filter never silently locks onto another blob: a measurement whose innovation is outside a
chi-square gate (2 degrees of freedom, the u and v innovations of one point normalised by their
innovation variances ``R2 + C P C'``) is rejected and counted as a miss, with its reason. With
the thesis covariances the gate radius ``sqrt(18.4 (R2 + P_uu))`` is ~5.4 px in steady state
and grows by ~0.7 px per coasted frame, so a foreign blob must be farther than that to be
rejected: a dot of radius 4 px 8 px away is rejected over three coasted frames (tested); an
overlapping blob cannot be told apart. Extract with ``border_retry_window`` (see
:func:`vfdrake.vision.dots.extract_dot`) so a foreign blob cut by the window border is gated
at its true distance.

Everything is vectorised over all points (features x cameras); the core is the pure function
:func:`tracker_step` on arrays, so a Drake system can keep the arrays in its discrete state;
:class:`ImageFeatureKalman` is a small stateful convenience wrapper.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

__all__ = [
    "KalmanParameters", "transition_matrices", "gate_threshold", "initial_state",
    "tracker_step", "TrackStep", "ImageFeatureKalman", "displacement_over",
    "TRACK_MEASURED", "TRACK_GATED", "TRACK_MISSED", "TRACK_LOST", "TRACK_UNINITIALIZED",
    "TRACK_REASONS",
]

TRACK_MEASURED = "measured"
TRACK_GATED = "measurement rejected by the innovation gate (too far from the prediction)"
TRACK_MISSED = "no measurement; coasting on the prediction"
TRACK_LOST = "lost after too many consecutive misses"
TRACK_UNINITIALIZED = "not initialised"
#: Track states in a fixed order (index = numeric status code, used in Drake state vectors).
TRACK_REASONS = (TRACK_MEASURED, TRACK_GATED, TRACK_MISSED, TRACK_LOST, TRACK_UNINITIALIZED)


@dataclass(frozen=True)
class KalmanParameters:
    """Parameters of the feature tracker (thesis eqs. 2.34-2.36).

    Attributes
    ----------
    period : float
        Sample period h in seconds (1/15 s in the thesis).
    robot_time_constant : float
        T_rob in seconds of the robot's first-order velocity response (thesis: ~0.1 s, which at
        h = 1/15 s gives the thesis's a = 0.5134).
    R1 : tuple
        Process noise covariance (2, 2) of (position px, velocity px/s) per step.
    R2 : float
        Measurement noise variance in px^2.
    R12 : tuple
        Cross covariance (2,) of process and measurement noise.
    max_misses : int
        Consecutive misses after which a point is reported lost.
    gate_probability : float
        Probability mass of the chi-square (2 dof) innovation gate; 0.9999 -> d^2 < 18.4.
    initial_position_variance : float
        Position variance (px^2) given to a newly initialised point.
    initial_velocity_variance : float
        Velocity variance ((px/s)^2) given to a newly initialised point.
    discretization : {"thesis", "zoh"}
        Model of eq. 2.35 as printed, or its exact zero-order-hold version (see
        :func:`transition_matrices`).
    """

    period: float
    robot_time_constant: float = 0.1
    R1: tuple = ((0.5, 0.0), (0.0, 10.0))
    R2: float = 0.5
    R12: tuple = (0.0, 0.0)
    max_misses: int = 5
    gate_probability: float = 0.9999
    initial_position_variance: float = 1.0
    initial_velocity_variance: float = 2500.0
    discretization: str = "thesis"

    def __post_init__(self):
        if not (np.isfinite(self.period) and self.period > 0):
            raise ValueError(f"period must be a positive time in seconds, got {self.period!r}")
        if not (np.isfinite(self.robot_time_constant) and self.robot_time_constant > 0):
            raise ValueError(f"robot_time_constant must be positive (s), got {self.robot_time_constant!r}")
        R1 = np.asarray(self.R1, dtype=float)
        if R1.shape != (2, 2) or not np.allclose(R1, R1.T) or np.linalg.eigvalsh(R1).min() < 0:
            raise ValueError(f"R1 must be a symmetric positive semi-definite 2x2 matrix, got {R1.tolist()}")
        if not self.R2 > 0:
            raise ValueError(f"R2 must be a positive variance (px^2), got {self.R2!r}")
        if np.asarray(self.R12, dtype=float).shape != (2,):
            raise ValueError("R12 must have 2 entries")
        if int(self.max_misses) != self.max_misses or self.max_misses < 1:
            raise ValueError(f"max_misses must be a positive integer, got {self.max_misses!r}")
        if not 0.0 < self.gate_probability < 1.0:
            raise ValueError(f"gate_probability must be in (0, 1), got {self.gate_probability!r}")
        transition_matrices(self.period, self.robot_time_constant, self.discretization)

    @property
    def a(self):
        """Velocity pole a = exp(-h / T_rob) (thesis eq. 2.34: 0.5134)."""
        return float(np.exp(-self.period / self.robot_time_constant))


def transition_matrices(period, robot_time_constant=0.1, discretization="thesis"):
    """A (2, 2) and B (2,) for sample period h (s) and robot time constant T_rob (s).

    ``discretization="thesis"`` gives eq. 2.35, ``A = [[1, h], [0, a]]``, ``B = (0, 1 - a)'``
    (the position integrates the velocity by a forward-Euler step). ``"zoh"`` is the exact
    zero-order-hold discretisation of ``pdot = v, vdot = (u - v) / T_rob``:
    ``A = [[1, T (1 - a)], [0, a]]``, ``B = (h - T (1 - a), 1 - a)'``, same velocity row.
    """
    a = float(np.exp(-period / robot_time_constant))
    if discretization == "thesis":
        return np.array([[1.0, period], [0.0, a]]), np.array([0.0, 1.0 - a])
    if discretization == "zoh":
        c = robot_time_constant * (1.0 - a)
        return np.array([[1.0, c], [0.0, a]]), np.array([period - c, 1.0 - a])
    raise ValueError(f"discretization must be 'thesis' or 'zoh', got {discretization!r}")


def gate_threshold(probability):
    """Chi-square quantile for 2 degrees of freedom: -2 ln(1 - p) (closed form)."""
    return float(-2.0 * np.log1p(-probability))


class TrackStep(NamedTuple):
    """New state and per-point status after :func:`tracker_step` (P points).

    Attributes
    ----------
    x : numpy.ndarray, shape (P, 2, 2)
        Predicted state xhat(k+1 | k): [point, coordinate (u, v), (position px, velocity px/s)].
    cov : numpy.ndarray, shape (P, 2, 2, 2)
        Prediction covariance P(k+1) per point and coordinate.
    misses : numpy.ndarray of int, shape (P,)
        Consecutive misses.
    status : numpy.ndarray of int, shape (P,)
        Index into ``TRACK_REASONS`` for this step.
    mahalanobis2 : numpy.ndarray, shape (P,)
        Squared normalised innovation (NaN where no measurement).
    """

    x: np.ndarray
    cov: np.ndarray
    misses: np.ndarray
    status: np.ndarray
    mahalanobis2: np.ndarray


def initial_state(uv, params, velocity=None):
    """State and covariance for points initialised at ``uv`` (P, 2) px, velocity (P, 2) px/s or 0.

    Returns
    -------
    x : numpy.ndarray, shape (P, 2, 2)
    cov : numpy.ndarray, shape (P, 2, 2, 2)
    """
    uv = np.asarray(uv, dtype=float).reshape(-1, 2)
    x = np.zeros((uv.shape[0], 2, 2))
    x[:, :, 0] = uv
    if velocity is not None:
        x[:, :, 1] = np.asarray(velocity, dtype=float).reshape(-1, 2)
    cov = np.zeros((uv.shape[0], 2, 2, 2))
    cov[:, :, 0, 0] = params.initial_position_variance
    cov[:, :, 1, 1] = params.initial_velocity_variance
    return x, cov


def tracker_step(x, cov, misses, status, measured_uv, measured_valid, image_velocity_command, params):
    """One predictor-form Kalman step for all points (thesis eqs. 2.37-2.39) with gating.

    Parameters
    ----------
    x : array_like, shape (P, 2, 2)
        xhat(k | k-1) per point, coordinate (u, v) and (position px, velocity px/s).
    cov : array_like, shape (P, 2, 2, 2)
        P(k) per point and coordinate.
    misses : array_like of int, shape (P,)
        Consecutive misses before this step.
    status : array_like of int, shape (P,)
        Previous status codes; points that are ``TRACK_LOST`` or ``TRACK_UNINITIALIZED`` are
        left unchanged.
    measured_uv : array_like, shape (P, 2)
        y(k) in px; ignored where ``measured_valid`` is False or non-finite.
    measured_valid : array_like of bool, shape (P,)
    image_velocity_command : array_like, shape (P, 2)
        u(k) = J'' rdot(k) in px/s per coordinate (zeros if unknown; non-finite values count as 0).
    params : KalmanParameters

    Returns
    -------
    TrackStep
    """
    x = np.asarray(x, dtype=float)
    cov = np.asarray(cov, dtype=float)
    count = x.shape[0]
    A, B = transition_matrices(params.period, params.robot_time_constant, params.discretization)
    R1 = np.asarray(params.R1, dtype=float)
    R12 = np.asarray(params.R12, dtype=float)
    R2 = float(params.R2)
    y = np.asarray(measured_uv, dtype=float).reshape(count, 2)
    command = np.asarray(image_velocity_command, dtype=float).reshape(count, 2)
    command = np.where(np.isfinite(command), command, 0.0)
    previous = np.asarray(status, dtype=int).reshape(count)
    active = (previous != TRACK_REASONS.index(TRACK_LOST)) & (
        previous != TRACK_REASONS.index(TRACK_UNINITIALIZED))
    have = np.asarray(measured_valid, dtype=bool).reshape(count) & np.isfinite(y).all(axis=1) & active

    position = x[..., 0]                                   # C xhat, (P, 2)
    innovation = y - position                              # (P, 2)
    S = R2 + cov[..., 0, 0]                                # R2 + C P C', (P, 2)
    with np.errstate(invalid="ignore"):
        d2 = np.where(have, (innovation ** 2 / S).sum(axis=1), np.nan)
    gated = have & ~(d2 <= gate_threshold(params.gate_probability))
    use = have & ~gated

    # Eq. 2.37: K = (A P C' + R12) / (R2 + C P C'), zero where no accepted measurement.
    PCt = cov[..., :, 0]                                   # P C', (P, 2, 2[state])
    gain = (PCt @ A.T + R12) / S[..., None]                # (P, 2, 2)
    gain = np.where(use[:, None, None], gain, 0.0)
    # Eq. 2.38.
    x_next = x @ A.T + B * command[..., None] + gain * np.where(use[:, None], innovation, 0.0)[..., None]
    # Eq. 2.39: P A' terms; C P A' = row 0 of P A'.
    APAt = A @ cov @ A.T
    CPAt = cov[..., 0, :] @ A.T                            # (P, 2, 2[state])
    cov_next = APAt + R1 - gain[..., :, None] * (CPAt + R12)[..., None, :]
    cov_next = 0.5 * (cov_next + np.swapaxes(cov_next, -1, -2))

    misses_next = np.where(use, 0, np.asarray(misses, dtype=int) + 1)
    new_status = np.where(use, TRACK_REASONS.index(TRACK_MEASURED),
                          np.where(gated, TRACK_REASONS.index(TRACK_GATED),
                                   TRACK_REASONS.index(TRACK_MISSED)))
    new_status = np.where(misses_next >= params.max_misses, TRACK_REASONS.index(TRACK_LOST), new_status)
    # Lost / uninitialised points are frozen.
    x_next = np.where(active[:, None, None], x_next, x)
    cov_next = np.where(active[:, None, None, None], cov_next, cov)
    misses_next = np.where(active, misses_next, np.asarray(misses, dtype=int))
    new_status = np.where(active, new_status, previous)
    return TrackStep(x_next, cov_next, misses_next, new_status, d2)


def displacement_over(age_s, velocity, command, robot_time_constant=0.1):
    """Image displacement of features over ``age_s`` seconds under the tracker's motion model:
    the capture-to-control-instant correction of a time-stamped measurement (thesis 5.2,
    "time-stamping and synchronization ... compensate for the time delays and the asynchronous
    nature of the cameras").

    The model of eqs. 2.34-2.35 in continuous time, ``pdot = v``, ``vdot = (u - v) / T_rob``,
    integrated exactly over ``tau = age_s`` from velocity ``v`` with the command ``u`` held
    (the zero-order-hold row of :func:`transition_matrices` at ``h = tau``)::

        p(t + tau) - p(t) = T_rob (1 - e^(-tau / T_rob)) v + (tau - T_rob (1 - e^(-tau / T_rob))) u

    Parameters
    ----------
    age_s : float or array_like, shape (N,)
        How long before the control instant each measurement was captured, s (>= 0; NaN: 0).
    velocity : array_like, shape (N, 2)
        The filter's image velocity estimate of each feature, px/s.
    command : array_like, shape (N, 2)
        The commanded image velocity ``J'' rdot`` in effect over the interval, px/s.
    robot_time_constant : float
        T_rob, s.

    Returns
    -------
    numpy.ndarray, shape (N, 2)
        px; add it to the measurement taken ``age_s`` ago to predict it to the control instant.
    """
    velocity = np.asarray(velocity, dtype=float).reshape(-1, 2)
    command = np.broadcast_to(np.asarray(command, dtype=float), velocity.shape)
    tau = np.broadcast_to(np.nan_to_num(np.asarray(age_s, dtype=float), nan=0.0), velocity.shape[:1])
    if np.any(tau < 0):
        raise ValueError(f"age_s must be >= 0 s (a capture after the control instant), got {np.min(tau)}")
    lag = robot_time_constant * -np.expm1(-tau / robot_time_constant)          # T (1 - e^(-tau/T))
    return lag[:, None] * velocity + (tau - lag)[:, None] * command


@dataclass(eq=False)
class ImageFeatureKalman:
    """Stateful tracker of ``num_points`` image points (features x cameras), see module docstring.

    Parameters
    ----------
    num_points : int
    params : KalmanParameters

    Examples
    --------
    ::

        tracker = ImageFeatureKalman(4, KalmanParameters(period=1 / 15))
        tracker.initialize(uv0)                       # (4, 2) px, e.g. from detection
        windows = tracker.predicted_uv                # place the 15x15 windows here
        step = tracker.update(measured_uv, valid, J_rows_times_screw)   # px, bool, px/s
    """

    num_points: int
    params: KalmanParameters
    x: np.ndarray = field(init=False)
    cov: np.ndarray = field(init=False)
    misses: np.ndarray = field(init=False)
    status: np.ndarray = field(init=False)

    def __post_init__(self):
        self.x = np.zeros((self.num_points, 2, 2))
        self.cov = np.zeros((self.num_points, 2, 2, 2))
        self.misses = np.zeros(self.num_points, dtype=int)
        self.status = np.full(self.num_points, TRACK_REASONS.index(TRACK_UNINITIALIZED))

    def initialize(self, uv, indices=None, velocity=None):
        """(Re)start points at positions ``uv`` (K, 2) px; ``indices`` (K,) default all points."""
        indices = np.arange(self.num_points) if indices is None else np.asarray(indices, dtype=int)
        x, cov = initial_state(uv, self.params, velocity)
        self.x[indices] = x
        self.cov[indices] = cov
        self.misses[indices] = 0
        self.status[indices] = TRACK_REASONS.index(TRACK_MEASURED)

    @property
    def predicted_uv(self):
        """Predicted positions C xhat(k | k-1), shape (P, 2), px (where to place the windows)."""
        return self.x[..., 0].copy()

    @property
    def predicted_variance(self):
        """Position variances P[0, 0] of the prediction, shape (P, 2), px^2."""
        return self.cov[..., 0, 0].copy()

    @property
    def lost(self):
        """Boolean (P,): points reported lost."""
        return self.status == TRACK_REASONS.index(TRACK_LOST)

    @property
    def reasons(self):
        """List of P status strings (``TRACK_*``)."""
        return [TRACK_REASONS[s] for s in self.status]

    def update(self, measured_uv, measured_valid, image_velocity_command=None):
        """Apply one step (eqs. 2.37-2.39); see :func:`tracker_step`. Returns the :class:`TrackStep`."""
        if image_velocity_command is None:
            image_velocity_command = np.zeros((self.num_points, 2))
        step = tracker_step(self.x, self.cov, self.misses, self.status, measured_uv, measured_valid,
                            image_velocity_command, self.params)
        self.x, self.cov, self.misses, self.status = step.x, step.cov, step.misses, step.status
        return step
