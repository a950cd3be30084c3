# PPC gains for 1 kHz control under +-24 V with real sensors: 14-bit encoders on q, theta,
# theta_k (2 pi / 2^14 = 3.83e-4 rad) and velocities by backward difference of the encoder
# readings, as a CompAct-VSA driver publishes them. Uses the integral extension of the law
# (theta_r_integral > 0: NOT the paper's law; docs/ppc.md "Integral extension") and a 50 Hz
# first-order low-pass on the measured velocities (velocity_filter lowpass, delay 3.2 ms).
# Found by vsj-tune against those sensors, in two steps from config/ppc_1khz_robust.yaml:
#   vsj-tune --rate 1000 --out runs/enc/s1_lp50.yaml --start config/ppc_1khz_robust.yaml
#     --stages 1 --popsize 30 --maxiter 40 --patience 15 --encoder-bits 14
#     --velocity-source difference --velocity-filter lowpass --filter-hz 50
#     --theta-r-integral 10 --search-integral --init-scale 1.0 --seed 1 --workers 1
#   vsj-tune --rate 1000 --out config/ppc_1khz_encoder.yaml --start runs/enc/s1_lp50.yaml
#     --stages 234 --rounds 2 --train-family paper --train-plants 3 --corners
#     --verify-family paper --verify-plants 30 --popsize 30 --maxiter 40 --patience 15
#     --encoder-bits 14 --velocity-source difference --search-integral --seed 2 --workers 1
# Output funnels q, theta_k: exactly Table II; M of every loop as Table II; widen_margin 0.1.
# funnel_init neutral. Verified (docs/studies.md "Real sensors"; tests/test_studies.py,
# tests/test_encoder_loop.py), paper reference and x(0), 1 kHz, +-24 V, 10 s:
#   * lockstep, nominal plant, exact sensors: every funnel held, max |e_q|/rho 0.4910,
#     max |e_thetak|/rho 0.1926; after 2 s |e_q| <= 4.91e-03 rad, |e_thetak| <= 1.93e-03 rad;
#     14-bit encoders + differenced velocities: held, 0.5127 / 0.2237 (also through vsj-sim and
#     vsj-ppc as separate processes in lockstep: tests/test_encoder_loop.py);
#   * Monte Carlo of plants (vsj-montecarlo --config config/ppc_1khz_encoder.yaml --rate 1000
#     --n 1000 --spread S --seed 0 [--sensor "enc14 diff"]): +-20 %: 100 % hold every funnel
#     with exact sensors (worst output ratio 0.601), 99.5 % with 14-bit encoders + differenced
#     velocities (worst 0.621); +-30 %: 99.2 % and 93.1 %; unchanged with 1e-9 rad of
#     measurement noise added (docs/studies.md "Shipped sets under perturbation");
#   * reference family 'standard', nominal plant: 29 of 48 members hold with max output
#     |e|/rho <= 0.8 (exact sensors), 23 of 48 with 14-bit encoders;
#   * every sensor setting of vsj-noise-study (noise 1e-6..1e-4 rad, 18/16/14-bit encoders with
#     differenced velocities) holds the paper scenario; the same gains with the paper's law
#     (theta_r_integral 0) hold none, not even with exact sensors;
#   * delay margin: constant command delays up to 0.5 ms hold every funnel (0.75 ms breaks);
#     config/ppc_1khz.yaml holds 1.1 ms but no encoder.
# Every number is a float so that ROS 2 types the parameters as double.
vsj_ppc:
  ros__parameters:
    q:
      rho_0: 0.1
      rho_inf: 0.01
      l: 4.0
      M: 1.0
      a: 0.002224311893425455
      kappa: 82.36762941244186
      widen_margin: 0.1
    v_q:
      rho_0: 5.471807182315009
      rho_inf: 4.099088175048498
      l: 0.5723915530510577
      M: 1.0
      a: 3.2041512685813913
      kappa: 0.011919764762329295
      widen_margin: 0.1
    theta:
      rho_0: 2.2549790608289446
      rho_inf: 1.5449393980480082
      l: 2.249059749218151
      M: 0.0
      a: 7.029551435234669
      kappa: 1.6645336751705857
      widen_margin: 0.1
    v_theta:
      rho_0: 18.584882775575867
      rho_inf: 13.621391496903215
      l: 0.8592223344506703
      M: 1.0
      a: 3.770463337000074
      kappa: 14.669398816225234
      widen_margin: 0.1
    theta_k:
      rho_0: 0.1
      rho_inf: 0.01
      l: 4.0
      M: 1.0
      a: 0.0013782100600474043
      kappa: 778.144358914098
      widen_margin: 0.1
    v_k:
      rho_0: 85.9352042075513
      rho_inf: 30.19193985238777
      l: 3.1798687795509504
      M: 1.0
      a: 42.45795411181172
      kappa: 0.1709401833508471
      widen_margin: 0.1
    funnel_init: neutral
    on_violation: continue
    voltage_limit: 24.0
    violation_margin: 0.001
    velocity_filter: lowpass
    velocity_filter_hz: 50.0
    theta_r_integral: 22.343154119154104
    theta_r_integral_limit: 3.0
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
