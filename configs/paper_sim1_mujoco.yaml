# Simulation I of the paper with K_2nd = 0 (no null-space motion), on MuJoCo's plant.
#
# With Pinocchio's plant this run passes through the wall (min_obstacle_distance = -0.176 m:
# the wall is only measured). Here MuJoCo compiles the same planar4.urdf, gives its links
# their cylinders as collision geometry and the wall a box, and integrates the contact.
# Everything else is paper_sim1_obstacle.yaml (see its comments).
#
# Measured (full run, 10 s): first contact at t = 1.75 s; contact force up to 120 N, 6 N at the
# end (the law keeps pressing towards a reference behind the wall); the joint origins and
# the camera stay 1.9 cm in front of the wall (the links' 4 cm radius touches it); final
# true tracking error 1.7 cm (0 without the wall). With K_2nd = 2 the arm never touches it.
name: paper_sim1_mujoco
description: >-
  Paper Sim. I without the null-space objective (K_2nd = 0) on MuJoCo's plant: the arm
  drives into the wall, and the wall pushes back (contact force recorded).
robot:
  urdf: ../urdf/planar4.urdf        # the paper's arm, see urdf/README.md
  camera_frame: camera
  task_axes: [vx, vy, wz]           # x-y position and the yaw psi: m = 3, r = 1
  gravity: [0, 0, -9.81]            # along the joint axes: no gravity torque
  q0: [0.35, 0.52, 0.35, 0.0]       # [rad], paper
camera:
  # Chosen: a 10 mm lens. It only scales the image coordinates; the pose estimate and
  # the closed loop do not depend on it.
  focal_length: 0.01
  optical_axis: -z                  # the camera looks down the world -z axis
target:
  # Chosen: four coplanar points on a 0.1 m square (the paper: "four feature points").
  points: [[0.05, 0.05, 0], [-0.05, 0.05, 0], [-0.05, -0.05, 0], [0.05, -0.05, 0]]
  # initial_pose omitted: the target starts at the reference pose in the camera frame at
  # q0, i.e. 0.81 m below the camera, under it.
  motion:
    type: line
    # Chosen: 0.2 m/s along world -y for 5 s, so the target moves 1 m "down" the
    # workspace, parallel to the wall, from (1.69, 1.39) m to (1.69, 0.39) m; the camera
    # stays inside the arm's reach (< 2.3 m) all the way.
    velocity: [0.0, -0.2, 0.0]
    angular_velocity: [0, 0, 0.5]   # [rad/s], paper
    duration: 5.0                   # [s], paper: the target stops at t = 5 s
reference: {position: [0, 0, -0.81], rpy: [0, 0, 0]}   # g_d, paper
estimator:
  type: image                       # the linearized image-based estimate of [4]
  # Chosen: an initial estimate off by 2 cm / -1 cm in the image plane and 0.05 rad in
  # yaw. It must stay in the task plane: the arm cannot remove errors along vz, wx, wy.
  initial_pose: {position: [0.02, -0.01, -0.81], rpy: [0, 0, 0.05]}
controller:
  nullspace: dynamic                # (J_n M J_n^T)^-1 J_n M: the paper's decoupled choice
  K_xi: 20                          # K_xi = 20 I_4, paper
  K_c: [200, 200, 100, 100, 100, 200]   # diag(2, 2, 1, 1, 1, 2) x 100, paper
  K_e: 50                           # 50 I_6, paper
  W_c: 0.1                          # 0.1 I_6, paper
  W_e: 1.0                          # I_6, paper
secondary:
  # The paper writes "grad H = K_2nd (q_ref - q)" and then xnd_dot = K_2nd J_n h of (18);
  # read literally K_2nd would enter twice (4 J_n (q_ref - q) here). Read here: h = grad H
  # = q_ref - q (H = -|q - q_ref|^2 / 2) and K_2nd once, in (18): xnd_dot = 2 J_n (q_ref - q).
  # The reading with K_2nd twice is `gain: 4.0`.
  type: posture                     # grad H = q_ref - q
  gain: 0.0                         # K_2nd = 0: no obstacle avoidance (the paper's 'hits the wall' run)
  q_ref: [1.39, -1.57, -0.87, 0.0]  # [rad], paper
  # xnd_dot = K_2nd J_n h literally as (18), with the dynamic J_n. The package default
  # `projected` (K_2nd Z h, which climbs H locally) keeps this arm on its start branch:
  # there H is at a local maximum along the self-motion, the arm never folds elbow-up
  # and joint 3 still reaches x ~ 1.92 m, through the wall. The paper's form reaches q_ref.
  # `inertia` (K_2nd (Z M Z^T)^-1 Z h) is, with r = 1, `projected` slowed by 1/(Z M Z^T):
  # the same branch, through the wall (measured: min wall clearance -0.14 m against +0.09 m
  # with `paper`). docs/null_space_directions.md compares the three.
  direction: paper
obstacles:
  # Chosen: a vertical wall at x = 1.8 m, free side x < 1.8 m, parallel to the target's
  # path and 0.11 m beside it. With K_2nd = 0 the wrist (joint 3) swings out to x ~ 1.98 m
  # from t ~ 2 s on and goes through it; with K_2nd = 2 the arm folds elbow-up towards
  # q_ref and every joint stays at x <= ~1.71 m. Checked by running both gains.
  - {type: wall, name: wall, point: [1.8, 0.9, 0.0], normal: [-1.0, 0.0, 0.0], size: [2.2, 0.5]}
plant:
  engine: mujoco                    # the wall becomes a box the arm's links collide with
simulation:
  mode: sampled                     # the law every dt, its torque held (MuJoCo's loop)
  duration: 10.0                    # [s], paper
  dt: 0.001                         # [s]
