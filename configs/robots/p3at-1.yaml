# Pioneer 3-AT number 1 of the paper's lab experiment (section V): install as /etc/adacov/p3at-1.yaml
# and start with `systemctl enable --now adacov@p3at-1`. Check with `adacov daemon --check --config FILE`.
fleet: lab
robot:
  id: p3at-1
  # where the robot stands (world frame, metres, rad) when the base powers up: ARCOS odometry
  # starts at (0, 0, 0) there
  odom_origin: [0.6, 0.6, 0.0]
  # the 1127 reads 0-1000 lux: 100 lux per density unit puts the lab's peak (~10) near full scale
  lux_per_unit: 100.0
  light_full_scale_lux: 1000.0   # the 1127: 0-5 V is 0-1000 lux; with a_max 10 = 1000 / 100
coverage:
  region: [[0.0, 0.0], [4.7, 0.0], [4.7, 6.6], [0.0, 6.6]]   # the 4.7 x 6.6 m lab, CCW
  basis: {grid: [8, 8], sigma2: 0.7}                          # Gaussians at the 8 x 8 cell centres
  # law (16); parking at 2e-3 sqrt(|V_i|) (~3 mm): ARCOS odometry is whole millimetres, so
  # the simulators' 2e-4 (0.3 mm) would never be reached (docs/algorithm.md, Remark 2)
  steering: {gamma: 3.0, k: 1.0, h: 1.0, rho_min: null, rho_min_cell: 2.0e-3}
  # f_term off, as in the experiment's (30): with metre-sized cells the explicit f_i = g_i v_i
  # term made a parked robot chatter (period-2 cycle) after a switch; see scenarios/lab.yaml
  estimator: {Gamma: 1.0, xi: 1000.0, zeta: 1.0, delta: 1.0, beta: 0.1, a_max: 10.0, trim_f: 1, f_term: false, projection: active_set}
  dt: 0.1
  limits: {v_m_s: 0.4, omega_rad_s: 1.5}                      # a P3-AT indoors
base:
  driver: arcos
  port: /dev/ttyUSB0
  baudrate: 9600
light:
  driver: phidgets
  model: "1127"        # Precision Light Sensor on the InterfaceKit's analog input 0
  channel: 0
bus:
  mode: peer
  zenoh_config: robot.json5                                   # configs/zenoh/robot.json5
  listen: ["tls/0.0.0.0:7450"]
  # the base station's router, and the robots whose zenoh id is lower than this one's: each pair
  # is dialled by the greater id, as gossip dials (the id comes from fleet, robot id and listen;
  # `adacov config zids` lists them, docs/protocol.md); any one link is enough to join
  connect: ["tls/192.168.1.10:7447", "tls/192.168.1.102:7450", "tls/192.168.1.103:7450", "tls/192.168.1.104:7450"]
  lease_ms: 10000          # see docs/protocol.md, lossy links
  # mutual TLS and the fleet's access control (docs/operations.md, "Certificates"): the folder
  # holds ca.pem, p3at-1.pem, p3at-1.key from `adacov certs robot p3at-1 --host 192.168.1.101`
  # (the SAN must match the address the others reach this robot at); plain TCP only with
  # `security: {insecure: true}`
  security:
    dir: /etc/adacov/certs
    robots: [p3at-1, p3at-2, p3at-3, p3at-4]
    operators: [operator]
    routers: [base]          # the base station's router (192.168.1.10)
daemon:
  autostart: false        # wait for `adacov fleet start`
  stale_after_s: 5.0     # a silent peer leaves the partition; see docs/protocol.md
  odom_max_age_s: 0.5
  overrun_limit_s: 0.5
  peer_loss_hold: true
  fault_exit_s: 5.0
  phase_ms: 0             # tick 0 ms into each 100 ms on the wall clock: NTP-synced
                          # robots publish 25 ms apart instead of all at once on the radio
