# CompAct-VSA simulator (vsj-sim): Table I of Psomopoulou et al., g = 9.81, C = 0,
# the paper's initial state x(0), the 24 V motor supply and the stiffness-motor hard stops.
# Usage: vsj-sim --ros-args --params-file config/compact_vsa.yaml [-p mode:=lockstep]
vsj_sim:
  ros__parameters:
    mode: realtime            # realtime | lockstep (read-only)
    rate_hz: 1000.0           # [Hz]
    substeps: 1               # RK4 substeps per period
    voltage_limit: 24.0       # [V]
    command_timeout: 0.05     # [s] realtime watchdog
    initial_state: [1.0, 0.0, 1.0248, 0.0, 2.15, 0.0]   # q, dq, theta, dtheta, theta_k, dtheta_k
    sensor_noise_std: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]    # [rad, rad/s]
    noise_seed: 0
    republish_period: 0.5     # [s] lockstep: republish the waiting state
    diagnostics_period: 0.5   # [s]
    plant:
      M: 0.162                # [kg m^2] link inertia
      J_theta: 0.0575         # [kg m^2] link motor inertia
      J_k: 0.0062             # [kg m^2] stiffness motor inertia
      B_theta: 7.7781         # [Nm s/rad]
      B_k: 0.5262             # [Nm s/rad]
      m: 2.0                  # [kg]
      l_c: 0.3                # [m]
      K_E: 1.62e-4            # [Nm^2/rad^2] eq (9)
      K_R: 2.4e-6             # [Nm^3/rad^2] eq (10)
      Delta: 0.015            # [m]
      n: 0.006                # [-]
      k_theta: 1.4139         # [Nm/V] (Table I: k_m)
      k_k: 0.6014             # [Nm/V]
      C: 0.0                  # [Nm s/rad] link friction (neglected in the paper)
      g: 9.81                 # [m/s^2]
      theta_k_min: 0.3        # [rad] hard stop, sigma(0.3) ~ 0.08 Nm/rad > 0 (eq 11)
      theta_k_max: 2.4        # [rad] hard stop, < Delta/n = 2.5 (eq 12), sigma ~ 2592 Nm/rad
