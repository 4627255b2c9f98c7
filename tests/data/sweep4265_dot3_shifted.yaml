scenario:
  name: sweep4265_dot3_shifted
  seed: 4265
  time_step: 0.001
  robot:
    model: irb2000/irb2000.urdf
    gripper_model: gripper/gripper.sdf
    q_initial_deg: [0.0, 15.0, 10.0, 0.0, 65.0, 0.0]
    draw_ready_tip_xyz: [1.05, 0.08, 0.82]
    servo_velocity_time_constant_s: 0.1
    servo_position_gain: 5.0
    joint_pd_stiffness: 10000000.0
    gripper_pd_stiffness: 1500.0
    gripper_pd_damping: 30.0
  cameras:
  - name: camera1
    width: 320
    height: 240
    fx: 816.0
    fy: 854.0
    principal_point: []
    position: [1.98, -0.35, 2.425]
    look_at: [1.08, 0.0, 0.866]
    up: [-0.866, 0.0, 0.5]
    frame_rate_hz: 30.0
    capture_offset_s: 0.026892454346700862
  - name: camera2
    width: 320
    height: 240
    fx: 816.0
    fy: 854.0
    principal_point: []
    position: [1.98, 0.35, 2.425]
    look_at: [1.08, 0.0, 0.866]
    up: [-0.866, 0.0, 0.5]
    frame_rate_hz: 30.0
    capture_offset_s: 0.02370134001207795
  image:
    noise_sigma_gray: 3.4812872386403177
    blur_sigma_px: 0.0
  force_sensor:
    noise_std_N: 0.7513739149868661
    noise_std_Nm: 0.025045797166228873
    raw_rate_hz: 8000.0
    lowpass_cutoff_hz: 125.0
    bias: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    bias_drift_N_per_s: 0.0
    tare_time_s: 0.2
    sample_period_s: 0.03333333333333333
    average_samples: true
  whiteboard:
    model: whiteboard/whiteboard.sdf
    p1: 0.007451983014152869
    p2: -0.035490260391749774
    p4: 0.737660023792764
    center_xy: [1.064229360019413, -0.14275550432602707]
    yaw_deg: 0.0
    dots:
    - x: -0.08326001143337924
      y: -0.07479419048866082
    - x: 0.01723919300223456
      y: -0.006085477075362111
    - x: 0.0532242738828935
      y: 0.07618289080974246
    dot_radius: 0.008
    half_size: [0.25, 0.2]
  pen:
    model: pen/pen.sdf
    x: 1.0448415044512658
    y: 0.1885271686954501
    yaw_deg: 168.51871920047972
    tip_stiffness_N_per_m: 400.0
    start: table
  table:
    model: table/table.sdf
    center_xy: [1.05, 0.0]
    height: 0.7
  calibration_target:
    model: calibration_target/calibration_target.sdf
    mounted: false
    rpy_deg_GT: [26.5651, -14.4775, 116.5651]
    xyz_GT: [-0.09906, -0.02939, 0.0227]
  control:
    rate_hz: 15.0
    T_rob_s: 0.1
  faults:
    board_shift_m: 0.0
    board_shift_time_s: -1.0
    frame_drop_probability: []
    blinded_camera: ''
    blind_start_s: 0.0
    blind_duration_s: 0.0
    blind_gray_level: 255
    ft_drift_N_per_s: 0.0
    ft_drift_start_s: 0.0
    ft_spike_rate_per_s: 0.0
    ft_spike_magnitude_N: 0.0
    ft_spike_duration_s: 0.001
    ft_fault_axis_S: [0.0, 0.0, 1.0]
    pen_slip_force_N: 0.0
    pen_slip_time_s: 0.0
    pen_slip_duration_s: 0.02
    delayed_camera: camera2
    camera_delay_s: 0.0
