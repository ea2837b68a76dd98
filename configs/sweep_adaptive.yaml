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
# Measured: see the numbers below, updated by the session that measured them.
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
