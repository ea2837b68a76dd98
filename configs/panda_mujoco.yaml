# panda_tracking (the 7-DOF Panda, camera at the TCP, the target on a 3D line while turning)
# on a plant the controller did not write: MuJoCo compiles the same URDF and integrates it,
# with the Panda's identified joint friction and its torque limits. The controller keeps its
# nominal Pinocchio model, without friction, and runs every 1 ms with its torque held (the
# sampled loop); the camera is the ideal one (an image per control period, pose fitted).
#
# Measured (full run, 10 s; `pbvs-redundant run configs/panda_mujoco.yaml`):
#   - Without friction (plant.joint_friction=0) the run is panda_tracking's, to rounding:
#     final true tracking error 2.5e-14 m (the law sampled at 1 kHz and MuJoCo's RK4 agree
#     with the continuous-time run; tests/test_mujoco_closed_loop.py bounds it for 2 s).
#   - With the identified friction the law, which has no integral action and no friction
#     model, is left with a steady error: at rest (last second) 3.9 mm and 0.076 rad; while
#     moving peak 8.2 mm / 0.149 rad, RMS 7.0 mm / 0.115 rad (panda_tracking: 1.8 mm /
#     0.011 rad peak). Friction is what an adaptive or integral term would have to remove.
#   - The torque limits are never reached (peak 61 N m on joint 2; saturated_fraction 0).
#   - 10 s took 7.6-9.2 s of wall time here (2 cores, shared): about 1.1-1.3x real time.
name: panda_mujoco
description: >-
  panda_tracking on an independent plant: MuJoCo integrates the Panda compiled from the same
  URDF, with the joint friction of its published identification and its torque limits; the
  law runs at 1 kHz with a zero-order hold, the camera is ideal.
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
plant:
  engine: mujoco
  # Joint friction from Gaz et al., RA-L 2019 ("Dynamic identification of the Franka Emika
  # Panda robot with retrieval of feasible parameters using penalty-based optimization"):
  # their model is tau_f = phi1 / (1 + exp(-phi2 (dq + phi3))) - phi1 / (1 + exp(-phi2 phi3)),
  # phi1 = [0.54615, 0.87224, 0.64068, 1.2794, 0.83904, 0.30301, 0.56489] N m. Beyond a few
  # tenths of a rad/s it is a Coulomb friction of about phi1 / 2 each way, which is what
  # MuJoCo's frictionloss models (smoothed at zero speed by its constraint solver):
  joint_friction: [0.273, 0.436, 0.320, 0.640, 0.420, 0.152, 0.282]   # [N m] = phi1 / 2
  # The identified model has no separate viscous term: its slope at zero speed is the
  # sigmoid's, which the smoothed Coulomb term stands for. So no extra damping:
  joint_damping: 0.0
  torque_limits: model                # the URDF's 87 N m (joints 1-4) and 12 N m (5-7)
simulation:
  duration: 10.0                      # [s]: 5 s moving, 5 s at rest
  dt: 0.001                           # [s]: MuJoCo's RK4 step, and the control period (1 kHz)
