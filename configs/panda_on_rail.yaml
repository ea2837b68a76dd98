# The Panda on a prismatic rail along world x: 8 joints (the rail first), m = 6, r = 2.
# The target moves mostly along the rail; the posture objective keeps the arm near a
# comfortable posture (panda_tracking's q0), so the rail must carry the arm along.
#
# robot.base_joint: px adds the rail as the model's root joint when the model is built from
# the URDF (Robot.from_example_robot_data(..., base_joint="px")); q[0] is the rail
# position [m], q[1:8] the arm's joints [rad]. The rail has no limits in the model.
#
# The posture objective pulls every joint towards q_ref, the rail to 0 as well: on the
# self-motion manifold the sum |q - q_ref|^2 (m^2 + rad^2) is smallest when the rail takes
# most of the target's motion, since moving the hand by 0.4 m with the arm alone needs
# radians of joint motion. Measured (full runs): the rail ends at 0.46 m with K_2nd = 2
# and the arm 0.50 rad from q_ref; with K_2nd = 0 the rail moves 0.10 m and the arm
# stretches 2.0 rad away from q_ref. Max |e_c| for 1 s <= t <= 5 s 0.0084; |e_c| < 1e-3
# from t = 5.3 s.
#
# Gains: panda_tracking's (the paper's, inertia-shaped K_xi = 20 M_e at dt = 1 ms); the
# rail's initial force peaks at 216 N (it accelerates the whole arm), the arm's torques
# at 61 N m (joint 2).
name: panda_on_rail
description: >-
  The Panda on a prismatic rail (8 joints, r = 2) follows a target moving along the rail
  while the posture objective keeps the arm near a comfortable posture.
robot:
  example_robot_data: panda
  base_joint: px                      # prismatic rail along world x
  camera_frame: panda_hand_tcp
  locked_joints: [panda_finger_joint1, panda_finger_joint2]
  task_axes: [vx, vy, vz, wx, wy, wz]
  q0: [0, 0, -0.8, 0, -2.3, 0, 2.4, 0.785]   # [m, rad...]: rail at 0, panda_tracking's q0
camera:
  focal_length: 0.01
  optical_axis: +z
  image_size: [0.0088, 0.0066]
target:
  points: [[0.05, 0.05, 0], [-0.05, 0.05, 0], [-0.05, -0.05, 0], [0.05, -0.05, 0]]
  initial_pose: {position: [0.02, -0.015, 0.515], rpy: [0.03, -0.03, 0.06]}
  motion:
    type: line
    velocity: [0.08, 0.01, 0.0]       # [m/s], world: 0.4 m along the rail in 5 s
    angular_velocity: [0, 0, 0.05]    # [rad/s], about world z
    duration: 5.0
reference: {position: [0, 0, 0.5], rpy: [0, 0, 0]}
estimator:
  type: image
  initial_pose: {position: [0, 0, 0.5], rpy: [0, 0, 0]}
controller:
  nullspace: dynamic
  inertia_shaped_damping: true
  K_xi: 20
  K_c: [200, 200, 100, 100, 100, 200]
  K_e: 50
  W_c: 0.1
  W_e: 1.0
secondary:
  type: posture
  gain: 2.0                           # K_2nd, as in the paper's Sim. I
  q_ref: [0, 0, -0.8, 0, -2.3, 0, 2.4, 0.785]
simulation:
  duration: 10.0
  dt: 0.001
