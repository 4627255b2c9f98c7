# The default scenario with the board tilted 0 degrees along the default board's slope direction
# (centre height kept): the 6-DOF drawing's measurements (README, vfdrake draw --orientation).
scenario:
  name: board_tilt_0deg
  whiteboard:
    p1: -0.000000
    p2: 0.000000
    p4: 0.747950
