# The worst flight of the campaign experiments/campaigns/robustness.yaml (fingerprint a528291b0be7…): flight 197,
# verdict failed (tumbled, diverged, left_angle_bounds, fallback_share), final error 7.446657558625988 m.
# Varied: plant_errors.mass_scale = 0.8673360220576923, plant_errors.inertia_scale = 0.6416409137058667, disturbance.wind_force = (-0.2671130493024423, -0.6611718456914766, 0.0), initial_position = (0.5758032940856963, 0.4295387342796473, 0.9383299052937562), seed = 851659, disturbance.model = 'input'
# Fly it again: drake-quad fly --scenario worst.yaml --out DIR
controller: {beta: 4.0, fallback: shift_then_lqr, fault_injection_period: 0, horizon: 10,
  input_constraints: box, kind: mpc, level_method: exact, max_tilt: 0.3490658503988659,
  model: hover, q_weight: 0.1, r_weight: 0.01, solver: auto, terminal: cost, tracking: target}
discretization: euler
disturbance:
  model: input
  output_offset: [0.0, 0.0, 0.0]
  output_step_time: 0.0
  thrust_offset: false
  wind_force: [-0.2671130493024423, -0.6611718456914766, 0.0]
  wind_step_time: 0.0
dt: 0.1
duration: 10.0
initial_position: [0.5758032940856963, 0.4295387342796473, 0.9383299052937562]
initial_state: null
integrator: runge_kutta3
integrator_accuracy: 0.0001
noise_std: 0.01
observer_gain: 0.1
path: null
plant: nonlinear
plant_errors: {inertia_scale: 0.6416409137058667, mass_scale: 0.8673360220576923}
saturate_rotors: false
seed: 851659
target: [1.0, 1.0, 1.0]
target_yaw: null
