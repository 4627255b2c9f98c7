description: Pen features and frames in the pen_body frame, metres.
size:
- 0.16
- 0.036
- 0.024
dot_radius: 0.008
dots_top_face:
- - -0.065
  - 0.009
  - 0.012
- - -0.035
  - -0.009
  - 0.012
- - 0.005
  - 0.009
  - 0.012
- - 0.06
  - -0.009
  - 0.012
tip_rest_centre:
- 0.084
- 0.0
- 0.0
tip_radius: 0.007
grasp_point:
- -0.03
- 0.0
- 0.004
rest_height_above_table: 0.012
