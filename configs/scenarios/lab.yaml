# The experiment of section V: four P3-AT robots in a 4.7 m x 6.6 m room, one light source that moves
# at 108 s (docs/algorithm.md, Scenarios). Speed limits of a P3-AT indoors.
scenario: lab
fleet: lab
duration_s: 200.0

coverage:
  region: [[0, 0], [4.7, 0], [4.7, 6.6], [0, 6.6]]
  basis: {grid: [8, 8], sigma2: 0.7}
  steering: {gamma: 3.0, k: 1.0, h: 1.0, rho_min: null}   # null: 2e-4 sqrt(|V_i|), own cell
  # f_term: false as in the experiment's (30). With the f_i = g_i v_i term, these metre-sized cells
  # (large g_i) and the P3-AT's acceleration limits, a robot near its goal fell into a period-2
  # cycle (estimate -> centroid -> commanded u flips sign every tick) for ~12 s after the switch;
  # without it (or with instant acceleration) it parks at once and H/H_lloyd is 1.0007.
  # trim_f 0: the paper's consensus sum as in the experiment; the daemons' fleet files trim
  # (W-MSR, docs/algorithm.md), which costs a 4-robot fleet some agreement: c_a floor 1e-5 -> 0.1
  estimator: {Gamma: 1.0, xi: 1000.0, zeta: 1.0, delta: 1.0, beta: 0.1, a_max: 10.0, trim_f: 0,
              f_term: false, projection: active_set}
  dt: 0.1
  limits: {v_m_s: 0.4, omega_rad_s: 1.5}

truth:
  kind: light_sources          # a_j = beta + height exp(-|mu_j - s|^2 / (2 sigma2))
  beta: 0.1
  height: 10.0
  sigma2: 0.7
  sources:
    - {at: 0.0, source: [1.2, 1.6]}
    - {at: 108.0, source: [3.5, 5.0]}

# 1 m apart: a P3-AT is 0.63 x 0.51 m (half-diagonal 0.41 m), so the bodies are 0.18 m clear
robots:
  poses: [[0.6, 0.6, 0.0], [1.6, 0.6, 0.0], [0.6, 1.6, 0.0], [1.6, 1.6, 0.0]]
  radius_m: 0.41
sensor: {noise_std: 0.0}
# P3-AT-like base (ARCOS defaults: 0.3 m/s^2 up, 0.6 m/s^2 down, ~100 deg/s^2 turning)
base: {v_max_m_s: 0.4, omega_max_rad_s: 1.5, accel_m_s2: 0.3, decel_m_s2: 0.6, alpha_rad_s2: 1.74}
bus: {latency_s: 0.0, loss: 0.0}
