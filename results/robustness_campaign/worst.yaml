# The worst flight of the campaign experiments/campaigns/robustness.yaml (fingerprint 33dad9592722…): flight 197,
# verdict failed (tumbled, diverged, left_angle_bounds, fallback_share), final_error 7.430791230665216 m.
# Worst means the most severe verdict (failed, then degraded, then ok), then the largest
# final_error (a flight that did not end normally counts as infinitely far), then the lowest
# index.
# Varied: plant_errors.mass_scale = 0.8673360220576923, plant_errors.inertia_scale = 0.6416409137058667, disturbance.wind_force = (-0.2671130493024423, -0.6611718456914766, 0.0), initial_position = (0.5758032940856963, 0.4295387342796473, 0.9383299052937562), seed = 851659, disturbance.model = 'input'
# Fly it again: drake-quad fly --scenario worst.yaml --out DIR
controller:
  kind: mpc
  max_tilt: 0.3490658503988659
  model: null
  mpc: {Q: 0.1, R: 0.01, beta: 4.0, eps_abs: 1.0e-06, eps_rel: 1.0e-06, fallback: shift_then_lqr,
    fault_injection_period: 0, horizon: 10, input_constraints: box, level_method: exact,
    max_iterations: 20000, prediction_model: hover, preview: false, solver: auto,
    terminal: cost}
  tracking: null
discretization: null
disturbance:
  model: input
  output_offset: [0.0, 0.0, 0.0]
  output_step_time: 0.0
  rotor_drag: null
  thrust_offset: null
  wind_force: [-0.2671130493024423, -0.6611718456914766, 0.0]
  wind_step_time: 0.0
dt: 0.1
duration: 10.0
estimator: null
initial_position: [0.5758032940856963, 0.4295387342796473, 0.9383299052937562]
initial_state: null
noise_std: 0.01
observer_gain: 0.1
path: null
plant: nonlinear
plant_errors:
  inertia_scale: 0.6416409137058667
  input_delay: 0.0
  mass_scale: 0.8673360220576923
  motor_time_constant: 0.0
  rotor_drag: [0.0, 0.0, 0.0]
preset: paper
saturate_rotors: false
seed: 851659
simulator_config: {accuracy: 1.0e-08, integration_scheme: runge_kutta5, max_step_size: 0.1,
  publish_every_time_step: false, start_time: 0.0, target_realtime_rate: 0.0, use_error_control: true}
state_noise_std: [0.0, 0.0, 0.0, 0.0]
target: [1.0, 1.0, 1.0]
target_yaw: null
