# The thesis setup with a plant that is the controller's own model (for debugging): an ideal
# first-order servo with no delay, exact kinematics, the controller's pen stiffness, ideal
# pinhole cameras and the F/T signal averaged over each read. models/scenarios/default.yaml is
# the same lab with the imperfections a real one has.
# Every field not given here takes its default from vfdrake/scenario.py; a run writes the
# resolved scenario (all fields) as scenario.yaml next to its results.
scenario:
  name: ideal
  seed: 0
  time_step: 0.001
  robot:
    q_initial_deg: [0.0, 15.0, 10.0, 0.0, 65.0, 0.0]
    draw_ready_tip_xyz: [1.05, 0.08, 0.82]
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
  image:
    noise_sigma_gray: 2.0
  force_sensor:
    noise_std_N: 1.5
    lowpass_cutoff_hz: 125.0
    # Averaged over each 30 Hz sample on the sensor's own schedule, read every other sample.
    average_samples: true
    synchronized: false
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
  pen:
    x: 1.00
    y: 0.15
    yaw_deg: 170.0
    tip_stiffness_N_per_m: 400.0
    start: table
  table:
    center_xy: [1.05, 0.0]
    height: 0.70
  control:
    rate_hz: 15.0
    # The force law tuned for averaged F/T reads (0.1 N of noise): K_F and approach speed.
    force_gain_m_per_Ns: 0.008
    approach_speed_m_per_s: 0.01
