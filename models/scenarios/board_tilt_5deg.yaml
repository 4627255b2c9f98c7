# The default scenario with the board tilted 5 degrees along the default board's slope direction
# (centre height kept): the 6-DOF drawing's measurements (README, vfdrake draw --orientation).
scenario:
  name: board_tilt_5deg
  whiteboard:
    p1: -0.083223
    p2: 0.026986
    p4: 0.838572
