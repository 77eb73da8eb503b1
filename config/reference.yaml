# kew_estimator parameters for the ICD reference vehicle (ICD section 6).
# Used by `ros2 run kew_estimator node --ros-args --params-file config/reference.yaml`
# and by `kew-estimator reduce BAG --params config/reference.yaml --out DIR`.
# The vehicle, thrusters, iru, initial and estimate.divert_thrusters keys are the ICD's
# and MUST keep their names. The filter section is tuning: every key is optional and
# defaults to the value shown here, which is not edited per flight or vehicle
# (docs/parameters.md gives every key's type, default, bounds, unit and meaning).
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
      # optional, lists of valve names (acs1..acs4, dvt1..dvt4), none by default:
      # thrust_factors: [...]             # valves whose thrust-level factor is estimated
      # iru_flex: [...]                   # valves whose structural deflection at the IRU
      #                                   # is estimated (flex_<valve>_x/y/z)
    filter:
      # IRU model
      iru_lag: first_order                # first_order (tau = iru.delay) or delay (pure delay)
      lag_model_error: 1.0                # scale of the allowance for a lag of the other form
      use_message_covariance: true        # plausible diagonal Imu variances replace iru.*_noise
      gyro_noise_default: 0.0005          # rad/s, when iru.gyro_noise is 0 and messages give none
      accel_noise_default: 0.005          # m/s^2, likewise for the accelerometers
      gyro_model_error: 0.002             # rad/s, 1-sigma per sample for vibration etc.
      accel_model_error: 0.01             # m/s^2, likewise
      noise_adaptation_time: 0.0          # s, covariance matching of the above; 0 = off
      timing_uncertainty: 0.002           # s, 1-sigma valve timing against the delays
      # process noise and prior
      rate_process_noise: 0.01            # rad/s^2/sqrt(Hz), unmodelled angular acceleration
      cg_process_noise: 1.0e-4            # m/sqrt(s), while a divert thruster fires
      cg_process_noise_off: 1.0e-6        # m/sqrt(s), while none fires
      misalignment_process_noise: 2.0e-4  # rad/sqrt(s)
      initial_rate_sigma: 0.01            # rad/s, prior 1-sigma
      initial_cg_sigma: 0.02              # m, prior 1-sigma of x_cg, y_cg
      initial_misalignment_sigma: 0.03    # rad, prior 1-sigma
      initial_cg: [0.0, 0.0]              # m, prior x_cg, y_cg
      # thrust-level factors (true / nominal thrust)
      consider_thrust_factors: true       # carry them as considered (never updated) states
      thrust_factor_sigma: 0.03           # prior 1-sigma
      thrust_factor_process_noise: 1.0e-3  # 1/sqrt(s), random walk when estimated
      # structural deflection at the IRU (tilt at steady thrust, flex_<valve>_x/y/z)
      consider_iru_flex: true             # carry it as considered states for estimated diverts
      iru_flex_sigma: 2.0e-5              # rad, prior 1-sigma of the tilt
      iru_flex_velocity_sigma: 2.0e-4     # m/s, prior 1-sigma of the elastic velocity
      iru_flex_process_noise: 1.0e-6      # rad/sqrt(s), random walk
      # the seed's modifications
      freeze_misalignment: true           # misalignments updated only while their thruster fires
      freeze_cg: true                     # c.g. updated only while a divert thruster fires
      adaptive_switching: true            # freeze on a divert timing mismatch
      switch_threshold: 0.1               # mismatch bound, fraction of the largest divert thrust
      switch_threshold_min: 20.0          # N, lower limit of that bound
      thrust_on_fraction: 0.02            # mean thrust / F_ss above which a thruster "fires"
      # robustness
      gate_threshold: 1000.0              # NIS gate per sample; 0 = off
      gate_reset_count: 20                # consecutive gated samples before the rates restart
      jacobian_step: 1.0e-4               # relative central-difference step
      max_gap: 0.5                        # s, longer IRU gaps reset the rates
      reorder_window: 0.05                # s, live stamp-ordering window
      calibrate_isp: false                # offline: scale both Isp so the mass ends at mass_final
