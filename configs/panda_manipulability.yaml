# The 3D case near a singularity: the Panda starts with its elbow almost stretched and
# climbs the manipulability w = sqrt(det(J_b J_b^T)) in the null space while it tracks.
# Run it also with `--set secondary.gain=0`: the manipulability ends higher with the
# objective (measured below).
#
# Start: the Panda's elbow is stretched (links 3-4 and 4-5 in line, J_b singular) at
# q4 ~ -0.47 rad, not 0, because of the 8.25 cm elbow offsets. q0 has q4 = -0.73 (folded
# side, cond(J_b) = 56, w = 0.023 against 0.077 at panda_tracking's q0) and the elbow
# swivelled 1 rad away from the vertical plane (q1, q3, q5 != 0), where the self-motion has
# a manipulability gradient to follow. The camera at (0.74, 0, 0.78) m looks forward-down.
#
# Tracking: the same kind of motion as panda_tracking (a 3D line while rotating about world
# x and z at 0.06 rad/s, 5 s, then rest), but towards the robot: from this start any
# motion outwards (panda_tracking's [0, 0.04, 0.02] m/s included) stretches the elbow
# through the singularity within about 1 s and the run diverges. Measured.
#
# Initial estimation error: 3.6 mm / 0.012 rad, smaller than in panda_tracking. Near the
# singularity J_b^-1 amplifies the initial transient: with 1.4 cm / 0.05 rad the arm is
# thrown through the stretched posture within 0.06 s (it diverges even with dt = 0.2 ms).
#
# Gains: panda_tracking's (the paper's, inertia-shaped K_xi = 20 M_e at dt = 1 ms), and
# K_2nd = 20. The climb swivels the elbow far (q3 -> -2.5, q5 -> 2.8 rad). Measured on 6 s
# runs: K_2nd = 50 climbs a little higher (w = 0.111 against 0.106) but swings joint 5
# past its limit (2.8973 rad) by 0.006 rad; K_2nd = 20 keeps every joint inside.
# Measured (full 10 s runs): final w 0.110 with K_2nd = 20 against 0.069 with 0; min w
# 0.0195 (in the first second, both runs); |e_c| < 1e-3 from t = 5.3 s, final |e_c|,
# |e_e| ~ 1e-13; closest joint to a limit 0.14 rad (joint 5 at t = 10 s: the climb goes on
# after the target stops); peak torque 40 N m (joint 2), 3.2 N m on joints 5-7.
name: panda_manipulability
description: >-
  The Panda starts with its elbow almost stretched and maximises its manipulability in the
  null space while tracking (K_2nd = 20; run with 0 for comparison).
robot:
  example_robot_data: panda
  camera_frame: panda_hand_tcp        # the camera is the TCP frame; optical axis +z
  locked_joints: [panda_finger_joint1, panda_finger_joint2]
  task_axes: [vx, vy, vz, wx, wy, wz]
  q0: [0.41, 0.47, -0.76, -0.73, 0.48, 2.06, 0.65]   # [rad]
camera:
  focal_length: 0.01
  optical_axis: +z
  image_size: [0.0088, 0.0066]
target:
  points: [[0.05, 0.05, 0], [-0.05, 0.05, 0], [-0.05, -0.05, 0], [0.05, -0.05, 0]]
  initial_pose: {position: [0.003, -0.002, 0.5], rpy: [0.005, -0.005, 0.01]}
  motion:
    type: line
    velocity: [-0.04, 0.02, -0.01]    # [m/s], world: towards the robot, sideways, down
    angular_velocity: [0.06, 0, 0.06] # [rad/s], world x and z
    duration: 5.0                     # [s]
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
  type: manipulability
  gain: 20.0                          # K_2nd (run also with 0)
simulation:
  duration: 10.0
  dt: 0.001
