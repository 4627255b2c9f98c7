"""analysis/task_metrics.py: the F/T noise figure read from the logs (issue 15's ft_noise_std_N)."""
import numpy as np

from vfdrake.analysis.task_metrics import ft_noise_at_rest_N
from vfdrake.systems.draw_supervisor import DRAW_PHASES


class _Log:
    def __init__(self, data):
        self._data = np.atleast_2d(np.asarray(data, float))

    def data(self):
        return self._data


class _Logger:
    def __init__(self, data):
        self._log = _Log(data)

    def FindLog(self, context):  # noqa: N802 - Drake's name
        return self._log


def test_ft_noise_reads_the_noise_in_free_air_despite_the_tare_step_and_a_slow_drift():
    rng = np.random.default_rng(7)
    phases = ["wait"] * 20 + ["ready"] * 5 + ["detect"] * 2 + ["tare"] * 8 + ["transport"] * 45 + ["draw"] * 100
    codes = [DRAW_PHASES.index(p) for p in phases]
    sigma = 0.3
    force = sigma * rng.standard_normal(len(phases))
    force[27:] -= 0.8                                      # the tare's offset step
    force[35:80] += np.linspace(0.0, 0.5, 45)              # the transport's slow inertial force
    force[80:] += 2.0 + 5.0 * rng.standard_normal(100)     # drawing: not free air
    loggers = {"force_raw": _Logger(force), "phase": _Logger(codes)}
    estimate = ft_noise_at_rest_N(loggers, None)
    # 60 free-air samples: the MAD of the differences has ~15 % of relative spread.
    assert abs(estimate - sigma) < 0.3 * sigma, f"noise {estimate:.3f} N against {sigma} N"
    assert ft_noise_at_rest_N({"force_raw": _Logger(force[:22]), "phase": _Logger(codes[:22])}, None) is None
