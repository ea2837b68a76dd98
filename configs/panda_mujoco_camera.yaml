# panda_tracking with real pixels: the same arm, target motion and gains, but MuJoCo moves
# the arm and renders what the TCP camera sees (640x480 at 30 Hz, offscreen with EGL), and
# OpenCV's AprilTag detector finds the marker's corners (sub-pixel). The pose is fitted to the
# corners of each image and carried between images by the joint encoders (simulation/sampled.py).
#
# Measured (full run, 10 s; `pbvs-redundant run configs/panda_mujoco_camera.yaml`):
#   - Detection: 301 of 301 images (detection_rate 1.0); corner error against the pinhole
#     projection of the true corners: median 0.023 px, max 0.041 px.
#   - True tracking error at rest (last second): 0.11 mm and 4.5e-5 rad.
#   - While moving (1 s <= t <= 5 s): peak 2.4 mm / 0.013 rad, RMS 2.1 mm / 0.012 rad; the ideal
#     continuous-time camera of panda_tracking: peak 1.8 mm / 0.011 rad, RMS 1.5 mm / 0.011 rad.
#     The difference is the 30 Hz images: between them the estimate is the last fit carried
#     by the encoders while the target moves on.
#   - 10 s took 8.1-8.4 s of wall time here (2 cores, shared, software EGL): about 1.2x real time.
name: panda_mujoco_camera
description: >-
  panda_tracking seen through real pixels: MuJoCo integrates the Panda and renders the eye-in-hand
  camera at 30 Hz, 640x480; OpenCV finds the AprilTag's four corners, the pose is fitted to
  them and carried between images by the encoders; the law runs at 1 kHz.
robot:
  example_robot_data: panda
  camera_frame: panda_hand_tcp        # the camera is the TCP frame; optical axis +z
  locked_joints: [panda_finger_joint1, panda_finger_joint2]   # 9 joints -> the 7-DOF arm
  task_axes: [vx, vy, vz, wx, wy, wz]  # all six: m = 6, r = 1
  q0: [0, -0.8, 0, -2.3, 0, 2.4, 0.785]   # [rad]
camera:
  model: rendered                     # MuJoCo renders, OpenCV detects
  focal_length: 0.01                  # 10 mm lens
  optical_axis: +z
  resolution: [640, 480]              # [px]
  pixel_size: 1.375e-5                # [m]: 640 of them are the 8.8 mm of a 2/3" sensor
  rate: 30                            # [Hz]: images; the law runs every 1 ms in between
target:
  # An AprilTag on the target, its black square 0.1 m: its four corners are the features
  # (145 px across at 0.5 m).
  marker: {family: tag36h11, id: 0, size: 0.1}
  # The true target at t = 0, in the camera frame: 2 cm / -1.5 cm off-axis, 1.5 cm farther
  # than g_d and turned by 0.03-0.06 rad. The estimate starts at g_d (estimator below), so
  # the initial estimation error is this offset (|e_e(0)| = 0.077).
  initial_pose: {position: [0.02, -0.015, 0.515], rpy: [0.03, -0.03, 0.06]}
  motion:
    type: line
    velocity: [0, 0.04, 0.02]         # [m/s], world: 0.2 m sideways and 0.1 m up in 5 s
    angular_velocity: [0.06, 0, 0.06] # [rad/s], world x and z: 0.3 rad about each
    duration: 5.0                     # [s], then at rest
reference: {position: [0, 0, 0.5], rpy: [0, 0, 0]}   # g_d: the target 0.5 m in front
estimator:
  type: image                         # the linearized image-based estimate of [4]
  initial_pose: {position: [0, 0, 0.5], rpy: [0, 0, 0]}
controller:
  nullspace: dynamic                  # (J_n M J_n^T)^-1 J_n M, the paper's decoupled choice
  inertia_shaped_damping: true        # K_xi(q) = K_xi M_e(q)
  K_xi: 20                            # [1/s] with the shaping; the paper's 20 otherwise
  K_c: [200, 200, 100, 100, 100, 200] # paper
  K_e: 50                             # paper
  W_c: 0.1                            # paper
  W_e: 1.0                            # paper
secondary:
  # The potential acts within 20 % of each joint's range from a limit. Measured: it hardly
  # acts here. The joints nearest their limits at q0 (q4 = -2.3, 0.77 rad from -3.07; q2)
  # are set by the hand pose: the self-motion (the elbow swivelling about the
  # shoulder-wrist line) moves q1, q3, q5, q7, which stay mid-range. The tracking motion
  # itself moves q4 away from its limit, and a run with gain 0 keeps the same 0.77 rad.
  type: joint_limits
  gain: 10.0
  margin: 0.2
plant:
  engine: mujoco                      # no friction here: configs/panda_mujoco.yaml adds it
  torque_limits: model                # the URDF's 87 N m (joints 1-4) and 12 N m (5-7)
simulation:
  duration: 10.0                      # [s]: 5 s moving, 5 s at rest
  dt: 0.001                           # [s]: MuJoCo's RK4 step, and the control period (1 kHz)
  mode: sampled
