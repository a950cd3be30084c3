# PPC gains for 500 Hz control under +-24 V, found by vsj-tune under funnel_init neutral in
# two searches, the first started from the gains of config/ppc_1khz_robust.yaml (as shipped
# with this file):
#   vsj-tune --rate 500 --out 500_b.yaml --start config/ppc_1khz_robust.yaml --stages 14
#     --rounds 2 --train-family paper --train-plants 10 --corners --verify-family paper
#     --verify-plants 300 --popsize 40 --maxiter 60 --patience 20 --seed 6 --workers 1
#   vsj-tune --rate 500 --out config/ppc_500hz.yaml --start 500_b.yaml --stages 4 --rounds 2
#     --train-family paper --train-plants 30 --corners --verify-family paper --verify-plants 300
#     --popsize 40 --maxiter 60 --patience 20 --seed 7 --workers 1
#   (last search: 301 of 301 verification runs, paper reference x nominal + 300 plants at
#   +-20 %, hold with output ratio <= 0.8.)
# Output funnels q, theta_k: exactly Table II; M of every loop as Table II; widen_margin 0.1 in
# every loop (not searched).
# funnel_init neutral. Verified with it (docs/studies.md section 3; tests/test_studies.py),
# paper reference and x(0), 500 Hz, +-24 V, 10 s:
#   * nominal plant (vsj-rate-study --config config/ppc_500hz.yaml --rates 500): every funnel
#     held, max |e_q|/rho 0.5965, max |e_thetak|/rho 0.3677; after 2 s |e_q| <= 5.96e-03 rad,
#     |e_thetak| <= 2.39e-03 rad; after 0.1 s |u_m| <= 8.34 V, |u_k| <= 1.47 V;
#   * Monte Carlo of plants (vsj-montecarlo --config config/ppc_500hz.yaml --rate 500
#     --n 1000 --spread S --seed 0): +-20 %: 99.7 % (first violations: v_theta 3);
#     +-30 %: 92.2 % (first violations: v_theta 78); with 1e-9 rad of measurement noise
#     98.0-98.1 % and 86.3-86.7 % (docs/studies.md "Shipped sets under perturbation");
#   * reference family 'standard', nominal plant (vsj-rate-study ... --rates 500 --reference
#     standard): 13 of 48 members hold with max output |e|/rho <= 0.8;
#   * sensor noise, nominal plant, 200 runs (vsj-montecarlo ... --n 200 --spread 0 --seed 0
#     --noise 1e-7 1e-6 3e-6 1e-5; std on q, theta, theta_k, 10x on the velocities):
#     1e-07 rad: 100.0 %; 1e-06 rad: 100.0 %; 3e-06 rad: 94.0 %; 1e-05 rad: 0.0 %.
# This does not meet the tuner's spec (every run at +-20 % holds) by 3 plants of 1000.
# The gains of commit 289f2ee, verified the same way: 0.5140 / 0.5054; +-20 %: 94.0 %,
# +-30 %: 75.6 %; 13 of 48; noise 1e-6: 44 %, 3e-6: 0 %.
# 250 Hz is not reached (docs/studies.md section 4).
# Not a guarantee outside what was simulated.
# Every number is a float so that ROS 2 types the parameters as double.
vsj_ppc:
  ros__parameters:
    q:
      rho_0: 0.1
      rho_inf: 0.01
      l: 4.0
      M: 1.0
      a: 0.002826476288031306
      kappa: 446.5067367258223
      widen_margin: 0.1
    v_q:
      rho_0: 29.53771247434459
      rho_inf: 11.631759596461167
      l: 4.353278867317158
      M: 1.0
      a: 24.8614168313447
      kappa: 0.002471089394838094
      widen_margin: 0.1
    theta:
      rho_0: 3.151951495368739
      rho_inf: 2.0269495595133757
      l: 4.511085055414562
      M: 0.0
      a: 0.3757161472825084
      kappa: 635.0838956803112
      widen_margin: 0.1
    v_theta:
      rho_0: 65.60877135823017
      rho_inf: 31.6791863254148
      l: 4.091007941403664
      M: 1.0
      a: 4.0539464352890375
      kappa: 25.293313447307856
      widen_margin: 0.1
    theta_k:
      rho_0: 0.1
      rho_inf: 0.01
      l: 4.0
      M: 1.0
      a: 0.012627919245354152
      kappa: 56.73530234978358
      widen_margin: 0.1
    v_k:
      rho_0: 57.46898923524031
      rho_inf: 19.4411602024883
      l: 24.08895157496085
      M: 1.0
      a: 26.69350006491833
      kappa: 0.4713984324092127
      widen_margin: 0.1
    funnel_init: neutral
    on_violation: continue
    voltage_limit: 24.0
    state_timeout: 0.1
    # The class of references this config is for (vsj_ppc_ros.envelope, the defaults);
    # reference_envelope_policy (default refuse) decides about a reference outside it.
    reference_envelope:
      q_range: [0.4, 1.5]
      dq_max: 0.5
      ddq_max: 1.5
      theta_k_range: [2.1, 2.3]
      dtheta_k_max: 0.8
      ddtheta_k_max: 6.0
