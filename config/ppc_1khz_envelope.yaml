# PPC gains for 1 kHz under +-24 V over the reference envelope: the best set so far on the
# joint Monte Carlo of docs/studies.md ("The reference envelope and the joint Monte Carlo"),
# and NOT a deployable one (95 % is the target). Integral extension (theta_r_integral, not
# the paper's law) started bumpless (theta_r_integral_init), 150-Hz velocity low-pass.
# Found by vsj-tune in two steps:
#   1. start = config/ppc_1khz_encoder.yaml with theta_r_integral_init: bumpless and
#      velocity_filter_hz: 150 (dataclasses.replace of PPCParams, PPCParams.to_yaml);
#   2. vsj-tune --rate 1000 --out FILE --start START --stages 234 --rounds 1
#        --train-family envelope --verify-family envelope --train-plants 1 --verify-plants 1
#        --joint-corners --search-integral --popsize 24 --maxiter 30 --patience 10
#        --init-scale 0.4 --workers 2 --seed 11     (440 s; its verification: 214 of 320)
# Output funnels q, theta_k: exactly Table II; M of every loop as Table II; funnel_init
# neutral. Measured (vsj-envelope-mc --config config/ppc_1khz_envelope.yaml --n 2000
# --workers 2; references of the verification seed over the envelope below, +-20 % plants,
# 1 kHz, +-24 V, 10 s), share holding every funnel [95 % interval]:
#   * constant delay U[0, 2.5 ms]: exact + 1e-6 rad 68.0 % [63.8, 71.9], 14-bit encoders
#     55.0 % [50.6, 59.3]; recorded delay model: exact 73.4 % [69.4, 77.1], encoders 54.2 %
#     [49.8, 58.5]; all 2,000: 62.6 % [60.5, 64.7] (config/ppc_1khz.yaml: 9.4 %, the best
#     of the other shipped sets 19.2 %); first broken: theta_k 19 %, v_theta 11 %, v_q 7 %;
#   * the paper's reference from the paper's x(0), nominal plant, 25 runs per corner:
#     96 / 72 / 100 / 68 % (same order).
# Pick it for references beyond the paper's with command delays and real sensors; the paper
# scenario alone is held with more margin by the other sets.
# Every number is a float so that ROS 2 types the parameters as double.
vsj_ppc:
  ros__parameters:
    q:
      rho_0: 0.1
      rho_inf: 0.01
      l: 4.0
      M: 1.0
      a: 0.002915186370742716
      kappa: 84.76349264244321
      widen_margin: 0.1
    v_q:
      rho_0: 13.936241242824307
      rho_inf: 4.960692738136174
      l: 25.451204998979563
      M: 1.0
      a: 0.6464256669086813
      kappa: 0.029089152340448343
      widen_margin: 0.1
    theta:
      rho_0: 1.496672891172962
      rho_inf: 1.4518422340788282
      l: 3.652095770044827
      M: 0.0
      a: 6.79734283626949
      kappa: 1.970512112532643
      widen_margin: 0.1
    v_theta:
      rho_0: 94.02536423851976
      rho_inf: 39.150351470883486
      l: 27.576470977934616
      M: 1.0
      a: 54.38457197049623
      kappa: 0.4834522947735635
      widen_margin: 0.1
    theta_k:
      rho_0: 0.1
      rho_inf: 0.01
      l: 4.0
      M: 1.0
      a: 0.0005822191676144181
      kappa: 268.60332761248355
      widen_margin: 0.1
    v_k:
      rho_0: 90.0398766501668
      rho_inf: 33.48043908198198
      l: 2.5285736905280496
      M: 1.0
      a: 10.789998027882708
      kappa: 1.926132919710746
      widen_margin: 0.1
    funnel_init: neutral
    funnel_init_outputs: configured
    on_violation: continue
    voltage_limit: 24.0
    violation_margin: 0.001
    velocity_filter: lowpass
    velocity_filter_hz: 150.0
    theta_r_integral: 22.388541945726352
    theta_r_integral_limit: 3.0
    theta_r_integral_init: bumpless
    state_timeout: 0.1
    reference_envelope:
      q_range: [0.4, 1.5]
      dq_max: 0.5
      ddq_max: 1.5
      theta_k_range: [2.1, 2.3]
      dtheta_k_max: 0.8
      ddtheta_k_max: 6.0
