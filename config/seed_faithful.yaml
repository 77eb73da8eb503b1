# The seed paper's filter on the ICD reference vehicle: the seven states of the paper and
# its three modifications, with the ICD's interval-mean IRU model and its pure delay,
# and no considered thrust-level factors (the default configuration carries them for
# honest sigmas).
# Otherwise identical to reference.yaml (ICD section 6).
# Used by `ros2 run kew_estimator node --ros-args --params-file config/seed_faithful.yaml`
# and by `kew-estimator reduce BAG --params config/seed_faithful.yaml --out DIR`.
# The vehicle, thrusters, iru, initial and estimate.divert_thrusters keys are the ICD's
# and MUST keep their names. The filter section is tuning: every key is optional; what
# is not set here has the default shown in reference.yaml (docs/parameters.md gives
# every key's type, default, bounds, unit and meaning).
# Keyed `/**` so that the parameters reach the node under any name or namespace
# (`-r __node:=...`, `-r __ns:=...`); `kew_estimator:` is accepted too.
/**:
  ros__parameters:
    vehicle:
      mass_initial: 100.0                 # kg, measured before the test
      mass_final: 0.0                     # kg, measured after; 0.0 = not measured
      inertia_initial: [2.5, 20.0, 20.5]  # kg m^2, principal Ix Iy Iz
      inertia_final: [2.5, 20.0, 20.5]    # kg m^2
      isp_divert: 280.0                   # s
      isp_acs: 220.0                      # s
      acs_roll_arm: 0.20                  # Racs, m
      acs_arm: 0.80                       # Xacs, m
      acs_cant: 0.7853981633974483        # phi_acs, rad
      divert_arm: 0.20                    # Rdvt, m
      z_cg: 0.0                           # m, used when z_cg is not estimated
      gravity: 9.80665                    # m/s^2
    thrusters:
      divert_thrust: [1557.0, 1557.0, 1557.0, 1557.0]   # N, steady state, dvt1..dvt4
      divert_on_delay: 0.008              # s
      divert_off_delay: 0.012             # s
      divert_natural_frequency: 400.0     # rad/s
      divert_damping: 0.5
      acs_thrust: [35.6, 35.6, 35.6, 35.6]              # N, acs1..acs4
      acs_on_delay: 0.004                 # s
      acs_off_delay: 0.006                # s
      acs_natural_frequency: 800.0        # rad/s
      acs_damping: 0.6
    iru:
      sample_period: 0.01                 # s
      delay: 0.002                        # s, IRU lag as a pure delay
      position: [0.30, 0.0, 0.05]         # m, r_iru from the nominal c.g.
      gyro_noise: 0.0005                  # rad/s, 1-sigma per sample (0 = filter default)
      accel_noise: 0.005                  # m/s^2, 1-sigma per sample (0 = filter default)
    initial:
      rates: [0.0, 0.0, 0.0]              # rad/s at the start of the first IRU interval
      attitude: [0.0, 0.0, 0.0]           # phi, theta, psi, rad
    estimate:
      divert_thrusters: [1]               # thrusters whose misalignments are estimated
      z_cg: false                         # estimate z_cg too (second-order observable)
    filter:
      consider_thrust_factors: false      # sigma then ignores thrust-level uncertainty
      consider_iru_flex: false            # nor structural deflection at the IRU
      iru_lag: delay                      # the IRU lag as the seed and ICD model it
