# The robustness campaign of `drake-quad reproduce` (experiments/robustness_campaign.py):
# how often does the offset-free MPC reach its target, and where does it stop, when the
# plant's mass and inertia are not what the controller assumes, a constant wind blows,
# the measurement noise has another seed and the flight starts from somewhere else,
# with the paper's output-disturbance model and with the force model?
#
#   drake-quad campaign --spec experiments/campaigns/robustness.yaml --out out/robustness
base:
  plant: nonlinear
  target: [1.0, 1.0, 1.0]
  duration: 10.0              # s: the farthest starts settle (to 1 cm) within 7 s
  controller: {mpc: {horizon: 10, terminal: cost, beta: 4.0}}
  noise_std: 0.01             # m per axis
  observer_gain: 0.1
count: 240
seed: 2026
vary:
  plant_errors.mass_scale: {uniform: [0.7, 1.3]}
  plant_errors.inertia_scale: {uniform: [0.5, 2.0]}
  disturbance.wind_force: {uniform: [[-1.0, -1.0, 0.0], [1.0, 1.0, 0.0]]}   # N, world frame
  initial_position: {uniform: [[-1.0, -1.0, 0.0], [3.0, 3.0, 2.0]]}      # m, hover there at t = 0
  seed: {uniform: [0, 1000000]}                                           # the noise seed
  disturbance.model: {grid: [output, input]}                              # every other flight
