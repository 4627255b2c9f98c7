description: Pen features and frames in the pen_body frame, metres.
size:
- 0.14
- 0.036
- 0.024
body_centre:
- -0.01
- 0.0
- 0.0
dot_radius: 0.008
dots_top_face:
- - -0.068
  - 0.009
  - 0.012
- - -0.04
  - -0.009
  - 0.012
- - -0.01
  - 0.009
  - 0.012
- - 0.018
  - -0.009
  - 0.012
- - 0.048
  - 0.009
  - 0.012
tip_rest_centre:
- 0.105
- 0.0
- 0.0
tip_radius: 0.007
marker_centre:
- 0.04
- 0.0
- -0.0122
marker_radius: 0.008
grasp_point:
- -0.03
- 0.0
- 0.004
rest_height_above_table: 0.012
