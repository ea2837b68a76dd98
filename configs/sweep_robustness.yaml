# Sweep: how robust is the passivity-based law to a real camera and a wrong model?
#
#   pbvs-redundant batch configs/sweep_robustness.yaml --out results/robustness
#
# The Panda tracking of panda_tracking.yaml (5 s of motion, here 2 s of rest), in the
# sampled-data mode: the controller at 1 kHz with zero-order hold, the plant integrated
# by RK4 at 0.2 ms, a camera at camera.rate with camera.latency and Gaussian
# camera.pixel_noise, and features leaving the image dropped (docs/configuration.md).
# The target starts at g_d with the estimate on it, so every error comes from the motion
# and from the imperfection under test.
#
# One factor at a time from the nominal point (camera at 1 kHz, no latency, no noise,
# nominal masses), one block per factor; the nominal run is shared by the blocks:
#   - camera rate 30 Hz .. 1 kHz;
#   - latency 0 .. 80 ms (not compensated: an image counts as current when it arrives);
#   - pixel noise 0 .. 30 um on each image coordinate (a 2/3" sensor of 1280 px has
#     6.9 um pixels: 1 px ~ 7e-6 m), two noise seeds each;
#   - plant mass scale 1 .. 2: every link of the simulated arm heavier than the model the
#     controller uses (1.2 is the 20 % mass error).
# The last block puts a plausible real system together: 60 Hz, 20 ms, 1 px, +20 %.
#
# Measured (nominal: peak / RMS tracking error 2.24 / 1.38 mm, 0 at rest, 22.4 N m):
#   - rate: 30 Hz gives 2.97 / 1.90 mm; even 5 Hz (outside this sweep) stays stable,
#     9.0 / 5.0 mm: between images the estimator runs on the carried prediction.
#   - latency breaks the loop first: up to 80 ms the run completes (5.3 / 1.85 mm), but
#     the delayed estimation loop oscillates from ~0.1 s on: at 100 ms the oscillation
#     grows until the target leaves the image (target_lost at t = 6.41 s); at 120 ms no
#     image arrives within simulation.feature_loss_timeout = 0.1 s, so the run stops at
#     t = 0.101 s (target_lost: "no image has arrived"), which an image that never comes
#     in time always does.
#   - pixel noise never destabilises it but goes straight into the torque: 1.4 px (1e-5)
#     gives 3.4-4.1 / 1.8 mm and 46 N m; 4.3 px (3e-5) 9 / 3.5 mm and 99-114 N m, over
#     the Panda's 87 N m joint limit (no filtering beyond the estimator).
#   - the 20 % heavier plant costs the most accuracy of the realistic values: gravity is
#     under-compensated and nothing integrates, so a steady error remains: 9.4 / 8.4 mm
#     and 7.5 mm at rest (x1.5: 19 mm, x2: 37 mm at rest); stable up to x2.
#   - all together (60 Hz, 20 ms, 1 px, +20 %): 15.1 / 9.5 mm, 7.8 mm at rest, 41 N m.
name: sweep_robustness
base: panda_tracking.yaml
set:
  target.initial_pose: null          # the target starts at g_d (the estimate is at g_d)
  simulation.mode: sampled
  simulation.dt: 0.0002              # plant RK4 step [s]
  simulation.control_period: 0.001   # controller period [s], zero-order hold
  simulation.duration: 7.0           # 5 s moving, 2 s at rest
  camera.rate: 1000                  # nominal: one image per control period
sweep:
  - grid:
      camera.rate: [30, 60, 120, 250, 500, 1000]
  - grid:
      camera.latency: [0, 0.005, 0.01, 0.02, 0.04, 0.08, 0.1, 0.12]
  - grid:
      camera.pixel_noise: [0, 1.0e-6, 3.0e-6, 1.0e-5, 3.0e-5]
      simulation.seed: [0, 1]
  - grid:
      robot.plant_mass_scale: [1.0, 1.2, 1.5, 2.0]
  - zip:
      camera.rate: [60]
      camera.latency: [0.02]
      camera.pixel_noise: [7.0e-6]
      robot.plant_mass_scale: [1.2]
summary:
  against: [camera.rate, camera.latency, camera.pixel_noise, robot.plant_mass_scale]
  metrics:
    - max_tracking_error
    - rms_tracking_error
    - final_tracking_error
    - rms_tracking_rotation_error
    - max_torque
    - max_joint_speed
