# PPC gains for 1 kHz control under +-24 V, found by vsj-tune (differential evolution on the
# batch simulator: the nodes' own law and model code, zero-order hold, 10 s per run).
# Output funnels q, theta_k: exactly Table II (rho_0 0.1, rho_inf 0.01, l 4, M 1); M of every
# loop as Table II. Searched: kappa, a of all six loops; rho_0, rho_inf, l of v_q, theta,
# v_theta, v_k.
# Last search (the start point was the best of earlier vsj-tune runs, which were started from
# tune.bandwidth_start; those intermediate files are not kept):
#   vsj-tune --rate 1000 --out config/ppc_1khz.yaml --start <previous best> --stages 4
#     --rounds 2 --train-family mixed-small --train-plants 30 --corners
#     --verify-family mixed-standard --verify-plants 300 --popsize 40 --maxiter 60
#     --patience 20 --seed 11
# Verified (README "Discrete time and the voltage limit"; tests/test_studies.py):
#   * paper scenario, nominal plant, 1 kHz, 24 V: every funnel held, max |e_q|/rho 0.236,
#     max |e_thetak|/rho 0.054 (vsj-demo --config config/scenario_1khz.yaml);
#   * Monte Carlo of plants, paper reference (vsj-montecarlo --n 1000 --seed 0):
#     +-20 %: 1000/1000 hold every funnel, worst output ratio 0.26; +-30 %: 95.2 %;
#   * reference family 'standard', nominal plant: 33 of 48 members hold; the others
#     (q_off 0.4-0.6 rad, stiffness near the hard stop 2.35 rad, fast stiffness sweeps)
#     break the v_theta funnel after 1-7 s. Not a guarantee outside what was simulated.
# Every number is a float so that ROS 2 types the parameters as double.
vsj_ppc:
  ros__parameters:
    q:
      rho_0: 0.1
      rho_inf: 0.01
      l: 4.0
      M: 1.0
      a: 0.011765154641889736
      kappa: 168.04647864244743
    v_q:
      rho_0: 33.51935872082266
      rho_inf: 16.98182554425563
      l: 3.5056106212637346
      M: 1.0
      a: 157.93138411729296
      kappa: 0.0001933909444308214
    theta:
      rho_0: 2.079701343161969
      rho_inf: 2.0374145661031875
      l: 1.894503909622492
      M: 0.0
      a: 0.4586734020938132
      kappa: 1092.7725209799673
    v_theta:
      rho_0: 74.97592488510766
      rho_inf: 28.53979052530714
      l: 3.287009434944366
      M: 1.0
      a: 5.090757273206153
      kappa: 46.34791595971229
    theta_k:
      rho_0: 0.1
      rho_inf: 0.01
      l: 4.0
      M: 1.0
      a: 0.008783697548460288
      kappa: 410.8074986982994
    v_k:
      rho_0: 4.594733299660374
      rho_inf: 2.118745705879038
      l: 13.320924459706223
      M: 1.0
      a: 1.0408479242741528
      kappa: 5.724551408234819
    funnel_init: neutral
    on_violation: continue
    voltage_limit: 24.0
    state_timeout: 0.1
