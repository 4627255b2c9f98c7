"""vfdrake: vision guided force control (Olsson, Lund 2001) as a Drake systems diagram.

Core math modules (no Drake import): :mod:`vfdrake.geometry`, :mod:`vfdrake.camera`,
:mod:`vfdrake.kinematics`, :mod:`vfdrake.calibration`, :mod:`vfdrake.vision`,
:mod:`vfdrake.control`. Drake side: :mod:`vfdrake.station`, :mod:`vfdrake.systems`,
:mod:`vfdrake.diagrams`.
"""
import os as _os

# The core's linear algebra is on small matrices (a 6x6 Jacobian, a few hundred calibration
# residuals). Multi-threaded BLAS only spins against the simulator and the renderer on a 2-core
# machine (measured: the joint calibration solve took 380 ms instead of 13 ms under load), so one
# BLAS thread is the default unless the user sets these variables before importing vfdrake.
for _name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    _os.environ.setdefault(_name, "1")

__version__ = "0.1.0"
