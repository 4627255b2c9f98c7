"""Dynamics of the force loop (thesis 2.4, eqs. 2.45-2.47): sampled model, margins, sine sweeps.

Plain numpy/scipy, no Drake import. The Drake side (:mod:`vfdrake.analysis.force_loop`) wires
the templated systems of the loop into a diagram and linearizes it; this module holds the math
that needs no simulator:

* :func:`servo_axis_step_matrices`: the station's cascaded joint servo (see
  ``vfdrake.station._servo_system``), along one axis, sampled exactly at the controller period
  h for the references the screw-to-trajectory block sends (a constant velocity v over the
  sample and the position reference at the sample's midpoint, eq. 2.31), optionally with the
  robot's dead time (the delay its references take to reach the servo).
* :func:`frequency_response`, :func:`stability_margins`, :func:`closed_loop_bandwidth`: the
  Bode quantities of a discrete state-space model. ``scipy.signal`` has the frequency response
  (``dlti.freqresp``) but no margins; the crossover search is written here.
* :func:`schroeder_multisine`, :func:`estimate_frequency_response`: the excitation of the
  nonlinear diagram and the least-squares estimate of its response at the excited lines.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from scipy.linalg import expm

__all__ = [
    "servo_axis_step_matrices", "frequency_response", "Margins", "stability_margins",
    "closed_loop_bandwidth", "schroeder_multisine", "estimate_frequency_response",
    "first_order_loop_crossover",
]


def servo_axis_step_matrices(period, velocity_time_constant, position_gain, reference_delay=0.0):
    """Exact one-sample map of the joint servo along one axis, driven by eq. 2.31 references.

    Continuous servo (the station's ``_servo_system`` before its 1 ms discretization), with
    position reference ``q_c`` and velocity reference ``v_c`` held over the sample::

        p'   = v_c + K_p (q_c - p)                 (interpolated reference)
        v_s' = (v_c + K_p (q_c - p) - v_s) / T_v   (inner velocity loop, first order)
        q_s' = v_s                                 (the joint follows q_s: stiff plant PD)

    The screw-to-trajectory block sends ``v_c = v`` and ``q_c = r + h v / 2`` where ``r`` is the
    integral of the velocity references sent so far (``r+ = r + h v``). With a
    ``reference_delay`` D (the robot's dead time, e.g. identified from a step together with
    T_rob: :func:`vfdrake.station.identify_servo_time_constant`) the servo receives each sample's
    references D later: with D = m h + d (0 <= d < h) it runs on sample k - m - 1's references
    for the first d seconds of sample k and on sample k - m's for the rest, so the past m + 1
    velocity references join the state.

    Parameters
    ----------
    period : float
        Controller period h, s.
    velocity_time_constant : float
        T_v (the robot's T_rob for consistent references, eq. 2.45), s.
    position_gain : float
        K_p, 1/s.
    reference_delay : float
        D >= 0, s (0: no delay, the 4-state model).

    Returns
    -------
    A : numpy.ndarray, shape (4 + n_d, 4 + n_d)
        State ``[q_s, v_s, p, r, v_(k-1), ..., v_(k-n_d)]`` (m or rad, per s; n_d = 0 without
        a delay, m + 1 with one) to the next sample.
    B : numpy.ndarray, shape (4 + n_d,)
        Effect of the velocity command v held over the sample.
    """
    h, T_v, K_p, D = float(period), float(velocity_time_constant), float(position_gain), float(reference_delay)
    if not (h > 0 and T_v > 0 and K_p >= 0):
        raise ValueError(f"need period > 0, T_v > 0, K_p >= 0; got {h}, {T_v}, {K_p}")
    if not (math.isfinite(D) and D >= 0):
        raise ValueError(f"reference_delay must be a finite time >= 0 s, got {reference_delay}")
    # x = [q_s, v_s, p], inputs w = [q_c, v_c]
    Ac = np.array([[0.0, 1.0, 0.0],
                   [0.0, -1.0 / T_v, -K_p / T_v],
                   [0.0, 0.0, -K_p]])
    Bc = np.array([[0.0, 0.0],
                   [K_p / T_v, 1.0 / T_v],
                   [K_p, 1.0]])

    def flow(tau):
        M = np.zeros((5, 5))
        M[:3, :3], M[:3, 3:] = Ac, Bc
        E = expm(M * tau)
        return E[:3, :3], E[:3, 3:]

    if D == 0.0:
        Ad, Bd = flow(h)
        # q_c = r + h v / 2, v_c = v
        A = np.zeros((4, 4))
        A[:3, :3] = Ad
        A[:3, 3] = Bd[:, 0]
        A[3, 3] = 1.0
        B = np.zeros(4)
        B[:3] = Bd[:, 0] * h / 2.0 + Bd[:, 1]
        B[3] = h
        return A, B
    m = int(math.floor(D / h + 1e-12))
    d = max(D - m * h, 0.0)
    n = 4 + m + 1                      # past references v_(k-1) ... v_(k-m-1) at 4 ... 4 + m
    # Extended vector e = [state (n), v_k]; the references of sample k - j as rows over e.
    def references(j):
        """(q_c, v_c) of sample k - j as (2, n + 1) rows: v_(k-j) and r_(k-j) + h v_(k-j) / 2
        with r_(k-j) = r_k - h (v_(k-1) + ... + v_(k-j))."""
        rows = np.zeros((2, n + 1))
        v_col = n if j == 0 else 4 + j - 1
        rows[1, v_col] = 1.0
        rows[0, 3] = 1.0
        for i in range(1, j + 1):
            rows[0, 4 + i - 1] -= h
        rows[0, v_col] += h / 2.0
        return rows

    servo = np.zeros((3, n + 1))
    servo[:, :3] = np.eye(3)
    for length, j in ((d, m + 1), (h - d, m)):
        if length <= 0.0:
            continue
        Ad, Bd = flow(length)
        servo = Ad @ servo + Bd @ references(j)
    step = np.zeros((n, n + 1))
    step[:3] = servo
    step[3, 3], step[3, n] = 1.0, h                   # r+ = r + h v
    step[4, n] = 1.0                                  # v_(k-1)+ = v
    for i in range(1, m + 1):
        step[4 + i, 4 + i - 1] = 1.0                  # shift the past references
    return step[:, :n], step[:, n]


def frequency_response(A, B, C, D, period, frequencies_hz):
    """H(e^{j w h}) = C (zI - A)^-1 B + D of a SISO discrete model at the given frequencies.

    Parameters
    ----------
    A, B, C, D : array_like
        Shapes (n, n), (n, 1), (1, n), (1, 1).
    period : float
        Sample period h, s.
    frequencies_hz : array_like, shape (F,)

    Returns
    -------
    numpy.ndarray of complex, shape (F,)
    """
    A = np.atleast_2d(np.asarray(A, float))
    B = np.asarray(B, float).reshape(len(A), -1)[:, :1]
    C = np.asarray(C, float).reshape(-1, len(A))[:1]
    D = float(np.asarray(D, float).ravel()[0])
    n = len(A)
    out = []
    for f in np.atleast_1d(frequencies_hz):
        z = np.exp(2j * math.pi * float(f) * period)
        out.append((C @ np.linalg.solve(z * np.eye(n) - A, B))[0, 0] + D)
    return np.array(out)


class Margins(NamedTuple):
    """Classical stability margins of a loop transfer function L (negative feedback).

    Attributes
    ----------
    gain_crossover_hz : float
        Lowest frequency with |L| = 1 (NaN if none below Nyquist).
    phase_margin_deg : float
        180 + arg L at the gain crossover (NaN if none).
    phase_crossover_hz : float
        Lowest frequency above which arg L passes -180 degrees (NaN if none).
    gain_margin_db : float
        -20 log10 |L| at the phase crossover (inf if none).
    """

    gain_crossover_hz: float
    phase_margin_deg: float
    phase_crossover_hz: float
    gain_margin_db: float


def _unwrapped_phase_deg(H):
    return np.degrees(np.unwrap(np.angle(H)))


def _first_crossing(f, y, level):
    """Linear interpolation of the first f where y crosses ``level`` (NaN if never)."""
    s = y - level
    idx = np.nonzero(np.sign(s[:-1]) * np.sign(s[1:]) <= 0)[0]
    if len(idx) == 0:
        return math.nan, None
    i = int(idx[0])
    if s[i + 1] == s[i]:
        return float(f[i]), i
    w = s[i] / (s[i] - s[i + 1])
    return float(f[i] + w * (f[i + 1] - f[i])), i


def stability_margins(loop_response, frequencies_hz):
    """Gain and phase margins of the loop response L(jw) sampled on an increasing grid.

    Parameters
    ----------
    loop_response : array_like of complex, shape (F,)
        L at ``frequencies_hz`` (negative feedback: the closed loop is L / (1 + L)).
    frequencies_hz : array_like, shape (F,)
        Increasing, starting below the crossover (a dense log grid up to Nyquist).

    Returns
    -------
    Margins
    """
    f = np.asarray(frequencies_hz, float)
    L = np.asarray(loop_response, complex)
    mag_db = 20.0 * np.log10(np.abs(L))
    phase = _unwrapped_phase_deg(L)
    f_c, i_c = _first_crossing(f, mag_db, 0.0)
    pm = math.nan
    if i_c is not None:
        pm = 180.0 + float(np.interp(f_c, f[i_c:i_c + 2], phase[i_c:i_c + 2]))
    f_p, i_p = _first_crossing(f, phase, -180.0)
    gm = math.inf
    if i_p is not None:
        gm = -float(np.interp(f_p, f[i_p:i_p + 2], mag_db[i_p:i_p + 2]))
    return Margins(f_c, pm, f_p, gm)


def closed_loop_bandwidth(closed_loop_response, frequencies_hz, level_db=-3.0):
    """Lowest frequency where |T| falls ``level_db`` below its value at the first grid point (Hz)."""
    f = np.asarray(frequencies_hz, float)
    mag_db = 20.0 * np.log10(np.abs(np.asarray(closed_loop_response, complex)))
    return _first_crossing(f, mag_db - mag_db[0], level_db)[0]


def first_order_loop_crossover(force_gain, stiffness, time_constant):
    """Gain crossover (Hz) of L(s) = K_F k / (s (T s + 1)), the continuous first guess (2.45-2.47)."""
    g = float(force_gain) * float(stiffness)
    T = float(time_constant)
    # |L| = 1: w^2 (1 + T^2 w^2) = g^2
    w2 = (-1.0 + math.sqrt(1.0 + 4.0 * T * T * g * g)) / (2.0 * T * T) if T > 0 else g * g
    return math.sqrt(w2) / (2.0 * math.pi)


def schroeder_multisine(frequencies_hz, amplitudes, t):
    """Sum of sines with Schroeder phases (low crest factor) at the times t.

    Parameters
    ----------
    frequencies_hz, amplitudes : array_like, shape (F,)
    t : array_like
        Times, s (0 = start of the excitation).

    Returns
    -------
    numpy.ndarray, the signal at t (same shape as t).
    """
    f = np.asarray(frequencies_hz, float)
    a = np.broadcast_to(np.asarray(amplitudes, float), f.shape)
    k = np.arange(1, len(f) + 1)
    phases = -math.pi * k * (k - 1) / len(f)
    t = np.asarray(t, float)
    return np.sum(a[:, None] * np.sin(2 * math.pi * f[:, None] * t.ravel()[None, :] + phases[:, None]),
                  axis=0).reshape(t.shape)


def estimate_frequency_response(t, u, y, frequencies_hz, trend_order=2):
    """Least-squares estimate of the response y/u at excited frequencies (multisine input).

    Both signals are fitted jointly by sines and cosines at every line plus a polynomial trend
    of ``trend_order`` (the drawing's slow force disturbances); the response at line i is the
    ratio of the complex amplitudes of y and u there.

    Parameters
    ----------
    t, u, y : array_like, shape (N,)
        Sample times (s), input and output.
    frequencies_hz : array_like, shape (F,)

    Returns
    -------
    response : numpy.ndarray of complex, shape (F,)
    residual_rms : float
        RMS of the output fit residual (noise and nonlinearity), in y's units.
    """
    t, u, y = (np.asarray(v, float).ravel() for v in (t, u, y))
    if not (len(t) == len(u) == len(y)) or len(t) < 4 * len(frequencies_hz) + trend_order + 2:
        raise ValueError(f"need matching t, u, y with enough samples; got {len(t)}, {len(u)}, {len(y)}")
    tau = (t - t.mean()) / max(t.max() - t.min(), 1e-9)
    cols = [tau ** p for p in range(trend_order + 1)]
    for f in frequencies_hz:
        cols += [np.sin(2 * math.pi * f * t), np.cos(2 * math.pi * f * t)]
    M = np.column_stack(cols)
    cu = np.linalg.lstsq(M, u, rcond=None)[0]
    cy, *_ = np.linalg.lstsq(M, y, rcond=None)
    n0 = trend_order + 1
    U = cu[n0::2] + 1j * cu[n0 + 1::2]          # a sin(wt + phi) -> a exp(j phi)
    Y = cy[n0::2] + 1j * cy[n0 + 1::2]
    residual = y - M @ cy
    return Y / U, float(np.sqrt(np.mean(residual ** 2)))
