# The robust-tracking campaign of `drake-quad reproduce` (experiments/robust_tracking.py):
# the mismatches of the robust-tracking table drawn at random, each unknown to the controller,
# on one lap of the 4 m/s ellipse (references/ellipse_4.csv) flown with the project's defaults
# (only the path, the vehicle's tilt limit and the duration given). Where do the flights fail?
#
#   drake-quad campaign --spec experiments/campaigns/robust_tracking.yaml --out out/robust_tracking
base:
  path: {shape: file, file: references/ellipse_4.csv, v_max: 4.0, a_max: 6.0}
  controller: {max_tilt: 0.7}   # rad, the study's vehicle limit
  duration: 7.9                 # s: the reference's 7.4 s + 0.5 s
count: 40
seed: 2027
vary:
  plant_errors.mass_scale: {uniform: [1.0, 1.3]}
  plant_errors.rotor_drag: {uniform: [[0.0, 0.0, 0.0], [0.4, 0.4, 0.1]]}        # 1/s
  plant_errors.motor_time_constant: {uniform: [0.0, 0.03]}                        # s
  plant_errors.input_delay: {uniform: [0.0, 0.05]}                                # s
  disturbance.wind_force: {uniform: [[-1.913, -1.913, 0.0], [1.913, 1.913, 0.0]]}  # N: up to 30 % of the weight per axis
  state_noise_std: {uniform: [[0.0, 0.0, 0.0, 0.0], [0.005, 0.02, 0.005, 0.01]]}  # m, m/s, rad, rad/s
  seed: {uniform: [0, 1000000]}                                                   # the noise seed
