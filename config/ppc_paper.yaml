# PPC of Psomopoulou et al., Section IV: Table II (rho_0, rho_inf, l, M) and the paper's
# gains (a = alpha_i, kappa = kappa_i) for each loop of the cascade (eqs 2, 5, 15-20).
# Table II row  q -> q,  q-dot -> v_q,  theta -> theta,  theta-dot -> v_theta,
#               theta_kappa -> theta_k,  theta_kappa-dot -> v_k.
# Units: rho_0, rho_inf in the unit of the loop error (rad for q, theta, theta_k;
# rad/s for v_q, v_theta, v_k); l [1/s]; M, a [-]; kappa: gain of the loop's output.
# Every number is written as a float so that ROS 2 types the parameters as double.
vsj_ppc:
  ros__parameters:
    q:
      rho_0: 0.1
      rho_inf: 0.01
      l: 4.0
      M: 1.0
      a: 0.018
      kappa: 19.85
    v_q:
      rho_0: 10.0
      rho_inf: 6.0
      l: 2.0
      M: 1.0
      a: 0.6
      kappa: 0.2
    theta:
      rho_0: 2.0
      rho_inf: 1.7
      l: 16.26
      M: 0.0
      a: 13.5
      kappa: 1.1
    v_theta:
      rho_0: 9.0
      rho_inf: 7.0
      l: 13.4
      M: 1.0
      a: 12.0
      kappa: 16.88
    theta_k:
      rho_0: 0.1
      rho_inf: 0.01
      l: 4.0
      M: 1.0
      a: 0.078
      kappa: 16.72
    v_k:
      rho_0: 14.0
      rho_inf: 12.0
      l: 5.92
      M: 1.0
      a: 3.0
      kappa: 8.66
    # neutral: rho_i(t0) = 2|e_i(t0)|/(1 - M_i) where that puts e_i(t0) at the neutral
    # point of its band (eps_i = 0; here the theta loop: 2 -> 2.0496), otherwise as widen;
    # widen: raise rho_i(0) only where e_i(t0) is outside, to |e|/(1 - <loop>.widen_margin);
    # strict: refuse to activate instead.
    funnel_init: neutral
    # continue | zero_output (latched until re-activation) | rearm (re-activate, same rule)
    on_violation: continue
    voltage_limit: 24.0     # [V], +- saturation of u_m, u_k
    state_timeout: 0.1      # [s], read by the node, not by the law (maximum state age)
    # The class of references this config is for (vsj_ppc_ros.envelope, the defaults);
    # reference_envelope_policy (default refuse) decides about a reference outside it.
    reference_envelope:
      q_range: [0.4, 1.5]
      dq_max: 0.5
      ddq_max: 1.5
      theta_k_range: [2.1, 2.3]
      dtheta_k_max: 0.8
      ddtheta_k_max: 6.0
