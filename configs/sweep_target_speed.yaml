# Sweep: the Panda tracks the same target path ever faster, with the passivity-based law
# and with the classical kinematic baseline (resolved rate + joint velocity servo).
#
#   pbvs-redundant batch configs/sweep_target_speed.yaml --out results/target_speed
#
# The path is the one of panda_tracking.yaml (0.2 m sideways, 0.1 m up, 0.3 rad about
# world x and z, in 5 s at time_scale 1), played time_scale times faster: peak target
# speed 0.0447 s m/s and 0.0849 s rad/s, so 1.43 m/s and 2.7 rad/s at s = 32. Larger paths
# drive this arm into its stretched-elbow singularity, so the path is kept and the speed
# grows. Each run lasts exactly as long as the motion: the metrics are the tracking error
# while the target moves.
#
# The target starts at g_d and the estimate at the target (no initial error): every
# error is caused by the motion. The tracking error is the true one, g_d^-1 g_co
# (max_/rms_tracking_error [m], max_/rms_tracking_rotation_error [rad]).
#
# Controllers: passivity (the paper's law, inertia-shaped K_xi = 20 M_e) and
# kinematic_pbvs with three servo bandwidths K_d = 20, 50, 200 1/s (K_d = k diag(M(q0))).
# Both use the same visual gains K_c, K_e, W_c, W_e, so the visual loop has the same
# bandwidth (K_c w_pc = 20 1/s in position); only the treatment of the arm's dynamics
# differs. 6 speeds x 4 controllers = 24 runs.
#
# Measured, peak / RMS position tracking error [mm]:
#   time_scale            1           4           16           32
#   passivity        2.24 / 1.62  8.91 / 6.78  35.1 / 30.1  69.4 / 57.8
#   kinematic K_d 200 2.34 / 1.62  9.33 / 6.82  36.9 / 30.9  73.2 / 61.3
#   kinematic K_d 50  2.93 / 1.63  11.7 / 6.95  46.8 / 34.1  93.7 / 74.7
#   kinematic K_d 20  340 / 120 (unstable: it diverges even for a static target)
# Every error grows linearly with the speed, for both laws: it is the lag of the visual
# loop u_d = -K_c nu_c (speed / (K_c w_pc)), which they share. Ignoring the dynamics
# costs little with a stiff joint servo (K_d 200: +5 % peak at s = 32) and more with a
# softer one (K_d 50: +35 %); it does not fail at high speed, it fails when the servo is
# as slow as the visual loop (K_d 20), at any speed. At s = 32 the joint speeds reach
# 2.1-2.3 rad/s, the Panda's limits; torques stay below 36 N m (gravity dominates).
name: sweep_target_speed
base: panda_tracking.yaml
set:
  target.initial_pose: null          # the target starts at g_d (the estimate is at g_d)
sweep:
  zip:
    - target.motion.time_scale: [1, 2, 4, 8, 16, 32]
      simulation.duration: [5.0, 2.5, 1.25, 0.625, 0.312, 0.156]   # = 5 s / time_scale, in whole 1 ms steps
    - controller.type: [passivity, kinematic_pbvs, kinematic_pbvs, kinematic_pbvs]
      controller.K_d: [50, 20, 50, 200]   # [1/s]; not used by the passivity-based law
summary:
  against: [target.motion.time_scale]
  metrics:
    - max_tracking_error
    - rms_tracking_error
    - max_tracking_rotation_error
    - rms_tracking_rotation_error
    - max_torque
    - max_joint_speed
