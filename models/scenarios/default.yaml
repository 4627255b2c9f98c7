# The thesis setup (Olsson 2001, 1.2, 2.4, 3.1-3.4), as modelled by vfdrake, with the
# imperfections a real lab has: the controller knows only nominal values and what it measures.
# models/scenarios/ideal.yaml is the same lab with a plant equal to the controller's model.
# Every field not given here takes its default from vfdrake/scenario.py; a run writes the
# resolved scenario (all fields) as scenario.yaml next to its results.
scenario:
  name: default
  seed: 0
  time_step: 0.001
  robot:
    q_initial_deg: [0.0, 15.0, 10.0, 0.0, 65.0, 0.0]
    draw_ready_tip_xyz: [1.05, 0.08, 0.82]
    # The IRB 2000's servo as the external controller sees it (the sources: vfdrake/station.py,
    # the comment block above _limited_servo_system): the references arrive 12 ms late (our
    # assumption: network and one interpolation step) and are held at the robot's 4 ms servo
    # cycle (the ABB S4 figure); the rated joint speeds (IRB 2000 specification); accelerations
    # of rated speed / T_rob and joint friction (our assumptions).
    servo_delay_s: 0.012
    servo_sample_period_s: 0.004
    joint_speed_limit_deg_s: [115.0, 115.0, 115.0, 280.0, 300.0, 400.0]
    joint_acceleration_limit_deg_s2: [1150.0, 1150.0, 1150.0, 2800.0, 3000.0, 4000.0]
    joint_coulomb_friction_Nm: [40.0, 40.0, 25.0, 5.0, 5.0, 3.0]
    joint_viscous_friction_Nms: [30.0, 30.0, 20.0, 2.0, 2.0, 1.0]
    # Absolute accuracy of an uncalibrated arm (vfdrake/arm_model.py): link lengths [d1, a2, a3,
    # d4, d6] and joint zeros off by tenths of a millimetre and hundredths of a degree; the
    # controller keeps the nominal kinematics.
    link_length_error_m: [0.0004, -0.0003, 0.0002, 0.0005, -0.0002]
    joint_offset_error_deg: [0.02, -0.03, 0.025, -0.04, 0.03, -0.02]
  # Two cameras 1.9 m from the workspace centre (1.03, 0, 0.78), 60 degrees above the table,
  # 0.7 m baseline, each toed in 11 degrees (optical axes cross 1.8 m out), like thesis 3.1.
  cameras:
    - name: camera1
      width: 320
      height: 240
      fx: 816.0
      fy: 854.0
      position: [1.98, -0.35, 2.425]
      look_at: [1.08, 0.0, 0.866]
      up: [-0.866, 0.0, 0.5]
      frame_rate_hz: 30.0
      capture_offset_s: 0.0
      capture_jitter_s: 0.002
      # OpenCV [k1, k2, p1, p2, k3]: barrel distortion, 3.5 px at the image corners.
      distortion: [-0.30, 0.0, 0.0003, -0.0002, 0.0]
    - name: camera2
      width: 320
      height: 240
      fx: 816.0
      fy: 854.0
      position: [1.98, 0.35, 2.425]
      look_at: [1.08, 0.0, 0.866]
      up: [-0.866, 0.0, 0.5]
      frame_rate_hz: 30.0
      capture_offset_s: 0.011
      capture_jitter_s: 0.002
      distortion: [-0.28, 0.0, -0.0002, 0.0003, 0.0]
  image:
    # A CCD-like sensor: shot noise (10000 electrons at full scale), 1 gray level of read noise,
    # 1.5 gray levels of other additive noise; 8-bit quantization.
    noise_sigma_gray: 1.5
    full_well_electrons: 10000.0
    read_noise_gray: 1.0
  force_sensor:
    noise_std_N: 1.5
    lowpass_cutoff_hz: 125.0
    # Read as the thesis did: the JR3's 125 Hz-filtered signal at the control instant.
    average_samples: false
    synchronized: true
  whiteboard:
    # The thesis's plane (3.4): Z = -0.0478 X + 0.0155 Y + p4, p4 chosen for this lab layout.
    p1: -0.0478
    p2: 0.0155
    p4: 0.80
    center_xy: [1.05, -0.12]
    dots:
      - {x: -0.09, y: 0.06}
      - {x: 0.09, y: 0.06}
      - {x: 0.09, y: -0.06}
      - {x: -0.09, y: -0.06}
    # The board is flexible (thesis 3.4: "deformed slightly by the contact forces"): it rests on
    # a light stand under its left part, 0.15 m from the dots' centre, and tilts about it. Our
    # size (the thesis gives none): the pen's 2 N lowers the surface 0.02-0.4 mm over the dots.
    tilt_stiffness_Nm_per_rad: 300.0
    support_xy: [-0.15, 0.0]
  pen:
    x: 1.00
    y: 0.15
    yaw_deg: 170.0
    # The plant's pen and board together; the controller assumes the thesis's estimate, 400 N/m
    # (control.pen_stiffness_N_per_m below): 11 % off.
    tip_stiffness_N_per_m: 450.0
    start: table
    # Held off the nominal grasp by this much when a run starts with the pen in the gripper
    # (vfdrake draw); the whole task grasps it physically.
    grasp_offset_m: [0.0005, -0.0003, 0.0004]
    grasp_offset_deg: 0.5
  table:
    center_xy: [1.05, 0.0]
    height: 0.70
  control:
    rate_hz: 15.0
    # The controller's model: T_rob and the dead time as a step response identifies them on this
    # robot (vfdrake scene: servo_time_constant_s 0.0999, servo_dead_time_s 0.0146), and the
    # nominal pen stiffness.
    T_rob_s: 0.1
    servo_dead_time_s: 0.0146
    pen_stiffness_N_per_m: 400.0
    # The force law tuned to the thesis's F/T noise (0.3-0.4 N at each read; vfdrake/scenario.py
    # ControlConfig has the measurements): K_F, m/(N s), and the guarded approach's speed, m/s.
    force_gain_m_per_Ns: 0.005
    approach_speed_m_per_s: 0.006
