# Sweep: what adaptive dynamics buys against a wrong model, and what its gain does.
#
#   pbvs-redundant batch configs/sweep_adaptive.yaml --out results/adaptive
#
# The Panda tracking of panda_tracking.yaml (5 s of motion, 5 s at rest, the continuous
# loop), with the plant differing from the controller's model in one of two ways, with and
# without `adaptation` (links: all for the heavier arm, links: payload for the payload):
#   - every link heavier: plant.mass_scale 1.0 .. 2.0;
#   - a payload in the hand: plant.payload.mass 0 .. 3 kg (5 cm behind the TCP);
#   - the adaptation gain Gamma = k diag(1, 0.1 x3, 0.01 x6) per link for k = 0.1 .. 1000 on
#     the 2 kg payload.
# Measured (true tracking error at the end, 5 s after the target stops; 18 runs):
#   - heavier arm, without / with adaptation (links: all):
#       x1.0: 2.9e-14 m / 2.6e-9 m;  x1.2: 7.7 mm / 2.4e-6 m;  x1.5: 19.1 mm / 5.6e-6 m;
#       x2.0: 37.8 mm / 2.5e-5 m (rotation: 1.8e-2 rad / 3.9e-4 rad).
#   - payload in the hand, without / with adaptation (links: payload):
#       1 kg: 22.2 mm, 0.159 rad / 7.8e-8 m;  2 kg: diverges at 0.82 s (the joint speeds run
#       away: the under-compensated hand swings) / 1.3e-7 m;  3 kg: diverges at 0.18 s /
#       0.34 mm and 9.7e-4 rad (still converging at 10 s).
#   - the gain k on the 2 kg payload: 0.1: 6.9 mm and 0.029 rad left (too slow; peak torque
#     71 N m, the only run above 61 N m); 1 (the default): 1.3e-7 m; 10: 5e-11 m; 100:
#     2e-14 m; 1000: diverges at t = 5 ms, what breaks first is the estimate itself: theta_hat
#     jumps in the first steps (Gamma Y^T s at the initial error) and the torque it commands
#     throws the joints past 1000 rad/s. So k = 1 (Gamma = diag(1, 0.1 x3, 0.01 x6) per link)
#     is the default: three decades below the first gain that breaks, and fast enough here.
name: sweep_adaptive
base: panda_tracking.yaml
sweep:
  - grid:
      plant.mass_scale: [1.0, 1.2, 1.5, 2.0]
      adaptation: [null, {links: all}]
  - grid:
      plant.payload: [{mass: 1.0, position: [0, 0, -0.05]}, {mass: 2.0, position: [0, 0, -0.05]}, {mass: 3.0, position: [0, 0, -0.05]}]
      adaptation: [null, {links: payload}]
  - grid:
      plant.payload: [{mass: 2.0, position: [0, 0, -0.05]}]
      adaptation:
        - {links: payload, gain: 0.1}
        - {links: payload, gain: 10.0}
        - {links: payload, gain: 100.0}
        - {links: payload, gain: 1000.0}
summary:
  against: [plant.mass_scale, plant.payload]
  metrics:
    - final_tracking_error
    - final_tracking_rotation_error
    - max_tracking_error
    - max_torque
    - max_joint_speed
