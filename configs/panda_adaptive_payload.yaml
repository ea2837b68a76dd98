# Adaptive dynamics (beyond the paper): the Panda of panda_tracking carries a 1 kg payload in
# its hand that the controller's model does not have. Without adaptation gravity is
# under-compensated and nothing integrates, so an error stays at rest; with `adaptation`
# the law estimates the hand link's 10 inertial parameters (mass, first moments, inertia)
# from the passive output s = q_dot - q_d_dot, and the storage with the parameter term
# still balances (control/adaptation.py).
#
# Measured (full 10 s runs, `pbvs-redundant run configs/panda_adaptive_payload.yaml`):
#   - Without adaptation (`--set adaptation=null`): 22.2 mm and 0.159 rad of true tracking
#     error left at rest.
#   - With it: 7.8e-8 m and 3.3e-7 rad at the end; below 0.1 mm and 1e-3 rad from 0.45 s
#     after the target stops (t = 5 s) on. The projection never acted.
#   - The estimate of the hand link: mass 2.4955 kg (true 2.4955, model 1.4955), first moment
#     along z 0.256 kg m (true 0.311, model 0.150); the other eight parameters moved little or
#     away from the truth: the motion does not excite them all (no persistent excitation),
#     and the law needs only Y theta_hat to match Y theta along the way, not theta_hat = theta.
#   - V_a never increases (largest step 0 J); the energy balance with the image estimator is
#     3.6e-5 V(0) (it is an identity with the exact estimator: tests/test_adaptation.py).
#   - On MuJoCo's plant (`--set plant.engine=mujoco`: the payload a body welded to the hand, the
#     law sampled at 1 kHz): 8.1e-8 m and 3.5e-7 rad at the end, below 0.1 mm and 1e-3 rad
#     from 0.45 s after the stop, the same estimate to 3 digits.
#   - The compiled step computes the law, the regressor term follows on Pinocchio; the Python
#     loop integrates theta_hat (the compiled loop does not yet): 10 s in about 11 s.
name: panda_adaptive_payload
description: >-
  panda_tracking with an unknown 1 kg payload at the hand: the simulated arm carries it, the
  controller's model does not; the law adapts the inertial parameters of the hand link.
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
  # 1 kg, a 3 cm sphere, 5 cm behind the TCP towards the flange (camera frame -z): between
  # the fingers, where a grasped tool sits.
  payload: {mass: 1.0, position: [0, 0, -0.05], radius: 0.03}
adaptation:
  links: payload                      # the hand link (it carries the camera and the payload)
  gain: 1.0                           # the default Gamma: diag(1, 0.1 x3, 0.01 x6) per link
simulation:
  duration: 10.0                      # [s]: 5 s moving, 5 s at rest
  dt: 0.001                           # [s]: the Panda's 1 kHz control period
