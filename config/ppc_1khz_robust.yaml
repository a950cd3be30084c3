# PPC gains for 1 kHz control under +-24 V, tuned for robustness to the plant and to sensor
# noise (the alternative to ppc_1khz_exact.yaml, which covers more references); constant-delay
# margin 0.35 ms (0.5 ms breaks; docs/studies.md "Gains for a delayed loop"). Found by vsj-tune
# under funnel_init neutral with noise in training and verification, in two searches from the
# gains of config/ppc_1khz_robust.yaml at commit 289f2ee (git show
# 289f2ee:config/ppc_1khz_robust.yaml > robust_289f2ee.yaml):
#   vsj-tune --rate 1000 --out robust_a.yaml --start robust_289f2ee.yaml --stages 4 --rounds 2
#     --train-family paper --train-plants 5 --corners --verify-family paper --verify-plants 100
#     --popsize 40 --maxiter 60 --patience 25 --seed 31 --noise 3e-6 --workers 1
#   vsj-tune --rate 1000 --out config/ppc_1khz_robust.yaml --start robust_a.yaml --spread 0.3
#     --stages 4 --rounds 2 --train-family paper --train-plants 5 --corners --verify-family paper
#     --verify-plants 100 --popsize 40 --maxiter 60 --patience 25 --seed 32 --noise 3e-6
#     --workers 1
#   (second search: 101 of 101 verification runs, +-30 % plants with 3e-6 rad noise, hold.)
# Output funnels q, theta_k: exactly Table II; M of every loop as Table II; widen_margin 0.1 in
# every loop (not searched).
# funnel_init neutral. Verified with it (docs/studies.md section 3; tests/test_studies.py),
# paper reference and x(0), 1 kHz, +-24 V, 10 s:
#   * nominal plant (vsj-rate-study --config config/ppc_1khz_robust.yaml --rates 1000): every funnel
#     held, max |e_q|/rho 0.6042, max |e_thetak|/rho 0.1130; after 2 s |e_q| <= 6.04e-03 rad,
#     |e_thetak| <= 1.13e-03 rad; after 0.1 s |u_m| <= 7.50 V, |u_k| <= 1.34 V;
#   * Monte Carlo of plants (vsj-montecarlo --config config/ppc_1khz_robust.yaml --rate 1000
#     --n 1000 --spread S --seed 0): +-20 %: 100.0 % hold every funnel (worst output ratio 0.647);
#     +-30 %: 100.0 % hold every funnel (worst output ratio 0.672);
#   * reference family 'standard', nominal plant (vsj-rate-study ... --rates 1000 --reference
#     standard): 16 of 48 members hold with max output |e|/rho <= 0.8 (15 with 1e-9 rad of
#     measurement noise; the Monte Carlo shares unchanged: docs/studies.md "Shipped sets under
#     perturbation");
#   * sensor noise, nominal plant, 200 runs (vsj-montecarlo ... --n 200 --spread 0 --seed 0
#     --noise 1e-7 1e-6 3e-6 1e-5; std on q, theta, theta_k, 10x on the velocities):
#     1e-07 rad: 100.0 %; 1e-06 rad: 100.0 %; 3e-06 rad: 100.0 %; 1e-05 rad: 61.0 %.
# The gains of commit 289f2ee, verified the same way: 0.4556 / 0.1246; +-20 %: 100 %,
# +-30 %: 100 %; 16 of 48; noise 1e-6: 100 %, 3e-6: 47.5 %, 1e-5: 0 %.
# Not a guarantee outside what was simulated.
# Every number is a float so that ROS 2 types the parameters as double.
vsj_ppc:
  ros__parameters:
    q:
      rho_0: 0.1
      rho_inf: 0.01
      l: 4.0
      M: 1.0
      a: 0.0031287495860520954
      kappa: 259.0103952669248
      widen_margin: 0.1
    v_q:
      rho_0: 22.672172249740456
      rho_inf: 9.9566912068795
      l: 5.258242791809102
      M: 1.0
      a: 36.45194491989561
      kappa: 0.0013952398009456231
      widen_margin: 0.1
    theta:
      rho_0: 2.295933421216156
      rho_inf: 2.031603540606208
      l: 0.6406625628515231
      M: 0.0
      a: 0.0734626290564664
      kappa: 793.0377465841868
      widen_margin: 0.1
    v_theta:
      rho_0: 48.22846514264136
      rho_inf: 15.687356670372578
      l: 1.5631634228154239
      M: 1.0
      a: 2.9947468236609636
      kappa: 51.63916807032742
      widen_margin: 0.1
    theta_k:
      rho_0: 0.1
      rho_inf: 0.01
      l: 4.0
      M: 1.0
      a: 0.0031396319580656654
      kappa: 674.435248208955
      widen_margin: 0.1
    v_k:
      rho_0: 37.05211168282281
      rho_inf: 13.67663322661906
      l: 13.697645513780154
      M: 1.0
      a: 11.623327772939847
      kappa: 1.0451562255680422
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
