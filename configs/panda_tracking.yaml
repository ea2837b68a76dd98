# The 3D case: the 7-DOF Franka Panda tracks a target that moves on a 3D line while
# rotating about two axes (5 s), then rests (5 s). All six task axes: m = 6, r = 1.
#
# Camera: the TCP frame `panda_hand_tcp` itself (0.1034 m past the hand flange, between
# the fingertips); its +z axis, along the gripper, is the optical axis. At q0 the camera
# is at (0.43, 0, 0.66) m looking forward-down and cond(J_b) = 8.7.
#
# Gains: how they were chosen (measured on this model with RK4 at dt = 1 ms, the Panda's
# 1 kHz control period).
#   - The paper's planar gains with a constant K_xi = 20 I diverge at t = 0.048 s: the fast
#     modes K_xi / eig(M_e) reach thousands of rad/s (smallest eig(M) = 0.0065 kg m^2).
#   - With inertia-shaped damping, K_xi(q) = 20 M_e(q), every direction gets the same
#     damping bandwidth (20 rad/s) and the paper's K_c, K_e, W_c, W_e run stably at 1 kHz.
#     Those are the gains below. K_xi = 30 shaped gives the same tracking error to the
#     digits reported: the initial torque and the tracking error are set by K_c W_c and
#     K_e W_e, not by K_xi.
#   - Torque limits of the Panda: 87 N m (joints 1-4), 12 N m (joints 5-7). The torque peak
#     is at t = 0: the estimate moves at K_e W_e e_e and the arm is asked to follow it.
#     With a 3.7 cm / 0.13 rad initial estimation error it reached 92.5 N m at joint 2
#     (over the limit); with the initial error below (2.5 cm / 0.07 rad) the peak is
#     61 N m at joint 2 and 4.3 N m on joints 5-7: every limit is respected, measured.
#   - Larger target motions (0.2 rad/s about z, or 0.06 m/s) drive this arm into its
#     stretched-elbow singularity around t = 4-5 s: the motion is kept modest.
# Measured (full run): max |e_c| for 1 s <= t <= 5 s 0.0085; |e_c| < 1e-3 from t = 5.3 s;
# final |e_c|, |e_e| ~ 1e-14; joint limits never approached closer than 0.77 rad.
name: panda_tracking
description: >-
  The 7-DOF Panda, camera at the TCP, tracks a target moving on a 3D line while rotating
  about two axes, with an image-based estimate and the joint-limit objective in the null
  space; paper gains with inertia-shaped damping at dt = 1 ms.
robot:
  example_robot_data: panda
  camera_frame: panda_hand_tcp        # the camera is the TCP frame; optical axis +z
  locked_joints: [panda_finger_joint1, panda_finger_joint2]   # 9 joints -> the 7-DOF arm
  task_axes: [vx, vy, vz, wx, wy, wz]  # all six: m = 6, r = 1
  q0: [0, -0.8, 0, -2.3, 0, 2.4, 0.785]   # [rad]
camera:
  focal_length: 0.01                  # 10 mm lens
  optical_axis: +z
  image_size: [0.0088, 0.0066]        # a 2/3" sensor [m]: the border of the image figure
target:
  # Four coplanar points on a 0.1 m square (the default).
  points: [[0.05, 0.05, 0], [-0.05, 0.05, 0], [-0.05, -0.05, 0], [0.05, -0.05, 0]]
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
simulation:
  duration: 10.0                      # [s]: 5 s moving, 5 s at rest
  dt: 0.001                           # [s]: the Panda's 1 kHz control period
