# The default scenario with the board tilted 10 degrees along the default board's slope direction
# (centre height kept): the 6-DOF drawing's measurements (README, vfdrake draw --orientation).
scenario:
  name: board_tilt_10deg
  whiteboard:
    p1: -0.167729
    p2: 0.054389
    p4: 0.930592
