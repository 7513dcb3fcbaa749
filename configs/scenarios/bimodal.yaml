# A sharper density than the paper's (Schwager et al. 2009 style, docs/algorithm.md, Scenarios):
# a_j = 100 at the two basis functions centred at (0.1875, 0.1875) and (0.8125, 0.8125), beta
# elsewhere; static; 120 s.
scenario: bimodal
fleet: bimodal
duration_s: 120.0

coverage:
  region: [[0, 0], [1, 0], [1, 1], [0, 1]]
  basis: {grid: [8, 8], sigma2: 0.05}
  steering: {gamma: 3.0, k: 1.0, h: 1.0, rho_min: null}
  # trim_f 0: the paper's untrimmed consensus sum, for which V of (17) provably does not rise
  # (the robot fleets trim, docs/algorithm.md); a_max bounds every a_j (the sensor's full scale)
  estimator: {Gamma: 1.0, xi: 1000.0, zeta: 1.0, delta: 1.0, beta: 0.1, a_max: 150.0, trim_f: 0,
              f_term: true, projection: active_set}
  dt: 0.1
  limits: {v_m_s: 2.0, omega_rad_s: 10.0}   # as in paper.yaml: ideal-unicycle-like

truth:
  kind: peaks
  beta: 0.1
  peaks:
    - {at: [0.1875, 0.1875], value: 100.0}
    - {at: [0.8125, 0.8125], value: 100.0}

robots: {count: 20, seed_box: [[0.05, 0.05], [0.95, 0.95]]}
sensor: {noise_std: 0.0}
base: {v_max_m_s: 2.0, omega_max_rad_s: 10.0, accel_m_s2: 50.0, decel_m_s2: 50.0,
       alpha_rad_s2: 200.0}
bus: {latency_s: 0.0, loss: 0.0}
