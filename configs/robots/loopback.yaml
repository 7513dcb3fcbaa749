# The lab fleet of p3at-*.yaml with loopback drivers on 127.0.0.1: a whole fleet on one laptop.
# One robot per process: `adacov daemon --config configs/robots/loopback.yaml --robot loop-1`
# (and loop-2 ... loop-4, plus `adacov router` for monitors). `adacov demo` writes a time-compressed
# copy of this file with free ports and its own certificates instead. Certificates for a copy of
# this file: `adacov certs init --fleet loopback --out certs`, then `adacov certs robot loop-1`
# ... `loop-4`, `adacov certs router router` and `adacov certs operator operator`.
fleet: loopback
coverage:
  region: [[0.0, 0.0], [4.7, 0.0], [4.7, 6.6], [0.0, 6.6]]
  basis: {grid: [8, 8], sigma2: 0.7}
  # parking at 2e-3 sqrt(|V_i|) as the P3-ATs (whole-millimetre odometry with --base emulator)
  steering: {gamma: 3.0, k: 1.0, h: 1.0, rho_min: null, rho_min_cell: 2.0e-3}
  # f_term off, as in the experiment's (30): with metre-sized cells the explicit f_i = g_i v_i
  # term made a parked robot chatter (period-2 cycle) after a switch; see scenarios/lab.yaml
  estimator: {Gamma: 1.0, xi: 1000.0, zeta: 1.0, delta: 1.0, beta: 0.1, a_max: 10.0, trim_f: 1, f_term: false, projection: active_set}
  dt: 0.1
  limits: {v_m_s: 0.4, omega_rad_s: 1.5}
# the lab's light (section V): one source, moved at 108 s; time zero is --epoch or daemon start
truth:
  kind: light_sources
  beta: 0.1
  height: 10.0
  sigma2: 0.7
  sources:
    - {at: 0.0, source: [1.2, 1.6]}
    - {at: 108.0, source: [3.5, 5.0]}
base:
  driver: loopback          # unicycle on the monotonic clock; odometry in the world frame
  v_max_m_s: 0.4
  omega_max_rad_s: 1.5
light:
  driver: loopback          # reads the truth at the base's true pose
bus:
  mode: peer
  # each robot dials the router and the robots whose zenoh id is lower than its own (its robots:
  # entry): each pair is linked by one dial, from the greater id, as gossip dials (two robots
  # dialling each other get an idle second link, docs/protocol.md); a restarted robot still
  # finds the fleet with the router or any other robot down
  connect: ["tls/127.0.0.1:7447"]
  lease_ms: 10000
  security:
    dir: certs              # next to this file: ca.pem, loop-N.pem, loop-N.key (robots: the roster)
daemon:
  autostart: true
  stale_after_s: 5.0
robots:
  loop-1:
    base: {start_pose: [0.6, 0.6, 0.0]}
    bus:
      listen: ["tls/127.0.0.1:7451"]
      connect: ["tls/127.0.0.1:7447"]
  loop-2:
    base: {start_pose: [1.6, 0.6, 0.0]}
    bus:
      listen: ["tls/127.0.0.1:7452"]
      connect: ["tls/127.0.0.1:7447", "tls/127.0.0.1:7451"]
  loop-3:
    base: {start_pose: [0.6, 1.6, 0.0]}
    bus:
      listen: ["tls/127.0.0.1:7453"]
      connect: ["tls/127.0.0.1:7447", "tls/127.0.0.1:7451", "tls/127.0.0.1:7452", "tls/127.0.0.1:7454"]
  loop-4:
    base: {start_pose: [1.6, 1.6, 0.0]}
    bus:
      listen: ["tls/127.0.0.1:7454"]
      connect: ["tls/127.0.0.1:7447", "tls/127.0.0.1:7451", "tls/127.0.0.1:7452"]
