"""vfdrake: vision guided force control (Olsson, Lund 2001) as a Drake systems diagram.

Core math modules (no Drake import): :mod:`vfdrake.geometry`, :mod:`vfdrake.camera`,
:mod:`vfdrake.kinematics`, :mod:`vfdrake.calibration`, :mod:`vfdrake.vision`,
:mod:`vfdrake.control`. Drake side: :mod:`vfdrake.station`, :mod:`vfdrake.systems`,
:mod:`vfdrake.diagrams`.
"""
__version__ = "0.1.0"
