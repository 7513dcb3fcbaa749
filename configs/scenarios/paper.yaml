# The simulation of section IV of Luna, Fierro, Abdallah, Wood (CDC 2010), as
# docs/algorithm.md (Scenarios) defines it:
# 20 unicycles in the unit square learn an "expanding circle" density that switches at 0, 20, 40, 100 s.
scenario: paper
fleet: paper
duration_s: 150.0

coverage:
  region: [[0, 0], [1, 0], [1, 1], [0, 1]]          # metres, counter-clockwise
  basis: {grid: [8, 8], sigma2: 0.05}               # means at the 8x8 cell centres, eq. (24)
  steering: {gamma: 3.0, k: 1.0, h: 1.0, rho_min: null}   # null: 2e-4 sqrt(|V_i|), own cell
  # trim_f 0: the paper's untrimmed consensus sum, for which V of (17) provably does not rise
  # (the robot fleets trim, docs/algorithm.md); a_max bounds every a_j (the sensor's full scale)
  estimator: {Gamma: 1.0, xi: 1000.0, zeta: 1.0, delta: 1.0, beta: 0.1, a_max: 100.0, trim_f: 0,
              f_term: true, projection: active_set}
  dt: 0.1
  # The paper simulates ideal unicycles. These limits are chosen to almost never bind in a unit
  # square: law (16) asks for u = gamma cos(alpha) rho <= 3 * 0.5 m/s here and |omega| of a few
  # rad/s; a P3-AT's 0.4 m/s would slow the paper's dynamics several-fold.
  limits: {v_m_s: 2.0, omega_rad_s: 10.0}

truth:
  kind: expanding_circle      # r(t) = 0.4 - 0.3 e^(-0.05 t): r' = -c4 r + c5, r(0) = r0
  centre: [0.5, 0.5]
  r0: 0.1
  c4: 0.05
  c5: 0.02
  points: 16                  # equidistant points b_k on the circle
  sigma2: 0.05
  height: 10.0                # a_j = beta + (height / points) sum_k exp(-|mu_j - b_k|^2 / (2 sigma2))
  beta: 0.1
  switch_times: [0, 20, 40, 100]

robots: {count: 20, seed_box: [[0.05, 0.05], [0.95, 0.95]]}   # uniform positions, headings in [-pi, pi)
sensor: {noise_std: 0.0}      # density units; the sensor reads phi(p_i, t) exactly

# Loopback base: same generous limits as coverage.limits, and accelerations high enough
# (reached within one 0.1 s tick) that the base behaves like the paper's kinematic unicycle.
base: {v_max_m_s: 2.0, omega_max_rad_s: 10.0, accel_m_s2: 50.0, decel_m_s2: 50.0,
       alpha_rad_s2: 200.0}
bus: {latency_s: 0.0, loss: 0.0}
