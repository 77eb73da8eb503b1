# Consistency check only, NOT a flight configuration: the reference vehicle with the
# filter's noise model matched to the simulator's case 2 (first-order IRU lag and
# quantisation, exact nominal thrust, constant truth). The model-error floors, the lag and
# timing allowances and the considered thrust-level factors, which the default keeps for
# unmodelled effects, are off, and the parameters' random walks are small (5e-6; the
# README gives the NEES over a sweep of this one value). With it, benchmarks/nees.py
# tests that the filter's covariance is consistent where its model is right:
#   .venv/bin/python benchmarks/nees.py --seeds 20 --params benchmarks/nees_model_matched.yaml
kew_estimator:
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
      gyro_model_error: 0.0               # rad/s, no unmodelled gyro error in case 2
      accel_model_error: 0.0              # m/s^2, likewise
      lag_model_error: 0.0                # the IRU lag is the filter's first-order model
      timing_uncertainty: 0.0             # s, valve timing exactly as configured
      consider_thrust_factors: false      # thrust exactly nominal
      consider_iru_flex: false            # rigid vehicle
      cg_process_noise: 5.0e-6            # m/sqrt(s), truth constant
      cg_process_noise_off: 1.0e-7        # m/sqrt(s)
      misalignment_process_noise: 5.0e-6  # rad/sqrt(s)
