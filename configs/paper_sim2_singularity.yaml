# Simulation II of the paper (Section IV, Figs. 6 and 7): singularity avoidance.
#
# The arm starts almost folded (q2 = -2.97 rad) and tracks a target that moves on a
# straight line while turning; the null-space motion climbs the manipulability
# w = sqrt(det(J_b J_b^T)): xnd_dot = K_2nd J_n grad w. `pbvs-redundant reproduce` runs
# this file with secondary.gain = 0 (no null-space motion) and 50.
#
# Taken from the paper: the arm, q0, the gains, p_d = [0 0 -0.81] m, R_d = I, four
# feature points, a line motion for 0 <= t <= 5 s at 0.5 rad/s about z, then rest; 10 s.
# Chosen here: feature points, focal length, line velocity and initial estimate, as in
# paper_sim1_obstacle.yaml; see the comments at each key.
name: paper_sim2_singularity
description: >-
  Paper Sim. II: singularity avoidance by maximising the manipulability (K_2nd = 50; run
  with 0 for comparison).
robot:
  urdf: ../urdf/planar4.urdf
  camera_frame: camera
  task_axes: [vx, vy, wz]
  gravity: [0, 0, -9.81]
  q0: [3.14, -2.97, -0.17, 0.0]     # [rad], paper: camera at (0.29, 0.17) m
camera:
  focal_length: 0.01                # chosen: a 10 mm lens (only scales the image)
  optical_axis: -z
target:
  # Chosen: four coplanar points on a 0.1 m square.
  points: [[0.05, 0.05, 0], [-0.05, 0.05, 0], [-0.05, -0.05, 0], [0.05, -0.05, 0]]
  motion:
    type: line
    # Chosen: 0.1 m/s along world -y for 5 s, from (0.29, 0.17) m to (0.29, -0.33) m,
    # passing 0.29 m from the base. Without null-space motion the folded arm goes through
    # q2 = -pi on the way and its manipulability drops to ~0.12 near t = 2.4 s; with
    # K_2nd = 50 the arm unfolds in the first second and stays well-conditioned.
    velocity: [0.0, -0.1, 0.0]
    angular_velocity: [0, 0, 0.5]   # [rad/s], paper
    duration: 5.0                   # [s], paper
reference: {position: [0, 0, -0.81], rpy: [0, 0, 0]}
estimator:
  type: image
  # Chosen: off by 2 cm / -1 cm and 0.05 rad in yaw, in the task plane.
  initial_pose: {position: [0.02, -0.01, -0.81], rpy: [0, 0, 0.05]}
controller:
  nullspace: dynamic
  K_xi: 20
  K_c: [200, 200, 100, 100, 100, 200]
  K_e: 50
  W_c: 0.1
  W_e: 1.0
secondary:
  type: manipulability
  gain: 50.0                        # K_2nd, paper (run also with 0)
  direction: paper                  # xnd_dot = K_2nd J_n grad w, literally (18)
simulation:
  duration: 10.0
  dt: 0.001
