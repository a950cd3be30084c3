# PPC gains for 1 kHz control under +-24 V with exact sampling (lockstep, or a real-time
# simulator with command_timing: retroactive): they hold no command delay (constant-delay
# margin 0 ms, 0.05 ms breaks them; docs/studies.md "Gains for a delayed loop"); for real time
# and hardware timing use config/ppc_1khz.yaml. Found by vsj-tune
# (differential evolution on the batch simulator: the nodes' own law and model code,
# zero-order hold, 10 s per run).
# Output funnels q, theta_k: exactly Table II (rho_0 0.1, rho_inf 0.01, l 4, M 1); M of every
# loop as Table II. Searched: kappa, a of all six loops; rho_0, rho_inf, l of v_q, theta,
# v_theta, v_k; widen_margin 0.1 in every loop (not searched).
# Search (run with funnel_init widen; its start was the best of earlier vsj-tune runs from
# tune.bandwidth_start, those files are not kept):
#   vsj-tune --rate 1000 --out config/ppc_1khz_exact.yaml --start <previous best> --stages 4
#     --rounds 2 --train-family mixed-small --train-plants 30 --corners
#     --verify-family mixed-standard --verify-plants 300 --popsize 40 --maxiter 60
#     --patience 20 --seed 11
# Three vsj-tune searches under funnel_init neutral from this file (--stages 4, --corners,
# --popsize 40 --maxiter 60; (a) --rounds 2 --train-family mixed-small --train-plants 30
# --verify-family mixed-standard --verify-plants 300 --patience 20 --seed 11; (b) the same
# with --train-plants 10 --verify-plants 100 --patience 15 --seed 12; (c) --rounds 1
# --train-family small --train-plants 0 --verify-family mixed-standard --verify-plants 100
# --patience 15 --seed 13) moved the best training score only from 1.777 to 1.750, 1.886 to
# 1.843 and 2.028 to 1.963 (a score <= 1 passes every training run) and were stopped after
# 19, 24 and 51 generations; the gains here are kept.
# funnel_init neutral. Verified with it (docs/studies.md section 3; tests/test_studies.py),
# paper reference and x(0), 1 kHz, +-24 V, 10 s:
#   * nominal plant (vsj-rate-study --config config/ppc_1khz_exact.yaml --rates 1000): every funnel
#     held, max |e_q|/rho 0.2372, max |e_thetak|/rho 0.0540; after 2 s |e_q| <= 2.30e-3 rad,
#     |e_thetak| <= 5.12e-4 rad; after 0.1 s |u_m| <= 5.60 V, |u_k| <= 1.31 V;
#   * Monte Carlo of plants (vsj-montecarlo --config config/ppc_1khz_exact.yaml --rate 1000 --n 1000
#     --spread S --seed 0): +-20 %: 100 % hold every funnel (worst output ratio 0.261);
#     +-30 %: 95.3 % (first violations: v_theta 46, v_k 1); with 1e-9 rad of measurement
#     noise 99.9-100 % and 93.2-93.8 % (docs/studies.md "Shipped sets under perturbation");
#   * reference family 'standard', nominal plant (vsj-rate-study ... --rates 1000 --reference
#     standard): 33 of 48 members hold with max output |e|/rho <= 0.8 (32 with 1e-9 rad of noise);
#   * sensor noise, nominal plant, 200 runs (vsj-montecarlo ... --n 200 --spread 0 --seed 0
#     --noise 1e-7 1e-6 3e-6 1e-5; std on q, theta, theta_k, 10x on the velocities):
#     1e-7 rad: 100 %; 1e-6, 3e-6, 1e-5: 0 %.
# With funnel_init widen the same gains give 0.2358 / 0.0540, +-20 %: 100 %, +-30 %: 95.2 %,
# 33 of 48, the same noise fractions. Not a guarantee outside what was simulated.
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
    # The class of references this config is for (vsj_ppc_ros.envelope, the defaults);
    # reference_envelope_policy (default refuse) decides about a reference outside it.
    reference_envelope:
      q_range: [0.4, 1.5]
      dq_max: 0.5
      ddq_max: 1.5
      theta_k_range: [2.1, 2.3]
      dtheta_k_max: 0.8
      ddtheta_k_max: 6.0
