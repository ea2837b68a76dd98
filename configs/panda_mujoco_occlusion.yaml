# What a real camera does to the loop: panda_mujoco_camera (MuJoCo plant, rendered 640x480
# camera at 30 Hz, AprilTag) with an occluder that hides the marker while the target moves,
# Gaussian pixel noise, and a drop of the exposure. Nothing jumps: during the loss the
# estimate is the last fitted pose carried by the encoders (simulation/sampled.py), and
# the first image after it is fitted from that prediction.
#
# Measured (full run, 10 s):
#   - 7 of 301 images lost, all to the board (t = 3.20-3.40 s); the longest time without a
#     usable image 0.23 s, within feature_loss_timeout. The exposure drop at 7 s and the noise
#     cost no detection; corner error median 0.025-0.028 px, max 0.067-0.077 px (two runs).
#   - While the marker is hidden the target moves on and the estimate does not follow: the
#     true tracking error peaks at 11.5 mm (0.023 rad) at the end of the loss, against 2.4 mm
#     without the board (panda_mujoco_camera); it is back below 3 mm within 0.3 s of the
#     first image after it. At rest (last second): 0.30 mm and 7.8e-4 rad.
#   - 10 s took about 23-32 s of wall time here (the noise is drawn on every pixel).
name: panda_mujoco_occlusion
description: >-
  panda_mujoco_camera with the faults of a real camera: a box crosses the line of sight
  while the target moves (the marker is lost for about 0.3 s), pixel noise, and the exposure
  halves at t = 7 s.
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
  exposure_noise: 2.0                 # [grey levels of 255]: sensor noise on every pixel
  lighting:
    - {time: 7.0, scale: 0.5}         # the scene gets darker: every pixel value halved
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
occluders:
  # A 12 cm board 25 cm in front of the camera, swept across the image from left to right
  # between t = 3.0 s and 3.6 s: while it covers part of the marker nothing is detected.
  - {size: [0.12, 0.12, 0.01], depth: 0.25, start: 3.0, end: 3.6, start_offset: [-0.2, 0.0], end_offset: [0.2, 0.0]}
plant:
  engine: mujoco                      # no friction here: configs/panda_mujoco.yaml adds it
  torque_limits: model                # the URDF's 87 N m (joints 1-4) and 12 N m (5-7)
simulation:
  duration: 10.0                      # [s]: 5 s moving, 5 s at rest
  dt: 0.001                           # [s]: MuJoCo's RK4 step, and the control period (1 kHz)
  mode: sampled
  # The estimate is carried by the encoders while the marker is hidden; a loss longer
  # than this stops the run (target_lost).
  feature_loss_timeout: 0.5
