# Variant: a board tilted more steeply the other way (about 7.4 degrees), the pen elsewhere and
# turned, and a five-dot zig-zag. Everything not stated takes the default (vfdrake/scenario.py).
scenario:
  name: tilted
  seed: 1
  whiteboard:
    p1: 0.09
    p2: -0.09
    p4: 0.72
    center_xy: [1.06, -0.11]
    yaw_deg: 8.0
    dots:
      - {x: -0.10, y: -0.05}
      - {x: -0.05, y: 0.05}
      - {x: 0.00, y: -0.05}
      - {x: 0.05, y: 0.05}
      - {x: 0.10, y: -0.05}
  pen:
    x: 0.97
    y: 0.16
    yaw_deg: 200.0
  robot:
    draw_ready_tip_xyz: [1.06, 0.09, 0.84]
