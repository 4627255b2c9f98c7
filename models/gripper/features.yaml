description: Gripper visual features (black dots) and frames, metres.
dot_radius: 0.008
tool_center_in_sensor_frame:
- 0.0
- 0.0
- 0.2
dots_in_sensor_frame:
- - -0.086152443
  - 0.028
  - 0.071095
- - -0.086152443
  - -0.028
  - 0.071095
- - -0.048047605
  - -0.028
  - 0.049094516
- - -0.048047605
  - 0.028
  - 0.049094516
dots_in_tool_frame:
- - -0.086152443
  - 0.028
  - -0.128905
- - -0.086152443
  - -0.028
  - -0.128905
- - -0.048047605
  - -0.028
  - -0.150905484
- - -0.048047605
  - 0.028
  - -0.150905484
finger_open_position: 0.045
finger_closed_position: 0.0
