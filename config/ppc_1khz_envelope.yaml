# PPC gains for 1 kHz under +-24 V over the reference envelope: the best set so far on the
# joint Monte Carlo of docs/studies.md ("The reference envelope and the joint Monte Carlo"),
# and NOT a deployable one (95 % is the target). Integral extension (theta_r_integral, not
# the paper's law) started bumpless (theta_r_integral_init), 150-Hz velocity low-pass.
# Found by vsj-tune in three steps (docs/studies.md "Toward a deployable set"):
#   1. START = config/ppc_1khz_encoder.yaml with theta_r_integral_init: bumpless and
#      velocity_filter_hz: 150 (dataclasses.replace of PPCParams, PPCParams.to_yaml);
#   2. vsj-tune --rate 1000 --out STEP2 --start START --stages 234 --rounds 1
#        --train-family envelope --verify-family envelope --train-plants 1 --verify-plants 1
#        --joint-corners --search-integral --popsize 24 --maxiter 30 --patience 10
#        --init-scale 0.4 --workers 2 --seed 11     (440 s; 62.6 % of the Monte Carlo below)
#   3. vsj-tune --rate 1000 --out FILE --start STEP2 --stages 4 --rounds 1
#        --train-family envelope --verify-family envelope --train-plants 3 --corners
#        --verify-plants 1 --joint-corners --search-integral --popsize 24 --maxiter 30
#        --patience 10 --init-scale 0.25 --workers 2 --seed 13   (505 s; its verification:
#        244 of 320 runs held)
# Output funnels q, theta_k: exactly Table II; M of every loop as Table II; funnel_init
# neutral. Measured (vsj-envelope-mc --config config/ppc_1khz_envelope.yaml --n 2000
# --workers 2; references of the verification seed over the envelope below, +-20 % plants,
# 1 kHz, +-24 V, 10 s), share holding every funnel [95 % interval]:
#   * constant delay U[0, 2.5 ms]: exact + 1e-6 rad 82.0 % [78.4, 85.1], 14-bit encoders
#     63.8 % [59.5, 67.9]; recorded delay model: exact 89.0 % [86.0, 91.5], encoders 65.0 %
#     [60.7, 69.1]; all 2,000: 75.0 % [73.0, 76.8] (config/ppc_1khz.yaml: 9.4 %, the best
#     of the sets tuned before 19.2 %); first broken: v_k 13 %, v_theta 9 %, v_q 3 %;
#   * the same on 10,000 runs (--n 10000): 82.5 / 65.7 / 90.5 / 64.7 %, all 75.8 %
#     [75.0, 76.7];
#   * the paper's reference from the paper's x(0), nominal plant, 25 runs per corner:
#     88 / 80 / 100 / 60 % (same order).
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
      a: 0.003299849194738064
      kappa: 70.33256006948176
      widen_margin: 0.1
    v_q:
      rho_0: 18.452663575637455
      rho_inf: 6.80897523277202
      l: 5.612480180950587
      M: 1.0
      a: 0.7306290489282058
      kappa: 0.03554624406725537
      widen_margin: 0.1
    theta:
      rho_0: 1.4009984325025004
      rho_inf: 1.2903481563126322
      l: 1.0849532469807768
      M: 0.0
      a: 5.485021128517862
      kappa: 1.4464116286298583
      widen_margin: 0.1
    v_theta:
      rho_0: 87.56496997637592
      rho_inf: 33.163894700139465
      l: 36.79389746332822
      M: 1.0
      a: 43.45205973337478
      kappa: 1.6708506045472222
      widen_margin: 0.1
    theta_k:
      rho_0: 0.1
      rho_inf: 0.01
      l: 4.0
      M: 1.0
      a: 0.004294938806530476
      kappa: 156.66819703211172
      widen_margin: 0.1
    v_k:
      rho_0: 7.590948649667407
      rho_inf: 3.4461570499054073
      l: 2.07229709806344
      M: 1.0
      a: 1.1325832286581576
      kappa: 1.4189742168663557
      widen_margin: 0.1
    funnel_init: neutral
    funnel_init_outputs: configured
    # A broken inner loop is re-armed keeping the output funnels that hold (docs/ppc.md,
    # Runtime violations): real time on a host that stalls recovers instead of losing
    # the joint for good (docs/performance.md "Recovering in real time"). A study's hold share
    # counts runs without any violation: the same with continue.
    on_violation: recover
    voltage_limit: 24.0
    violation_margin: 0.001
    velocity_filter: lowpass
    velocity_filter_hz: 150.0
    theta_r_integral: 16.218668409095585
    theta_r_integral_limit: 3.0
    theta_r_integral_init: bumpless
    state_timeout: 0.1
    # Activation far from the reference enters it from the measured outputs, at most
    # 0.2 rad/s fast: from rest at q0 = 0 ... 1.6 rad into (1, 2.15) rad every run held every
    # funnel at 0.2 and 0.3 rad/s, none at 0.5 (scripts/blend_entry.py, docs/studies.md
    # "Entering the reference from elsewhere"); mid-run reference switches blend as fast.
    # staged: a joint with theta_k outside reference_envelope.theta_k_range (fallen, the
    # stiffness motor on its stop) first gets theta_k into it, link motor at 0 V, at most
    # dtheta_k_max fast (4.34 s from the stop); 30 of 30 fallen starts then held every funnel
    # (scripts/staged_entry.py, docs/performance.md "Starting a fallen joint").
    # The re-entry (staged: the law re-armed an output funnel at an error outside the blend
    # margin; also the re-arm after a stale state) blends at the envelope's own rate bounds
    # (dq_max, dtheta_k_max; fraction 1, the default): every second of it is outside the
    # specification. Replaying four busy runs' recorded delays (scripts/node_replay.py, 2
    # seeds) 0.2 rad/s gave 74.0-96.1 % within spec, (0.5, 0.8) 83.3-96.2 %; pushes
    # (scripts/pushed_reentry.py) came back sooner, none lost that 0.2 brought back.
    activation_entry: staged
    reference_blend_rate: [0.2, 0.2]
    reentry_blend_fraction: 1.0
    reference_envelope:
      q_range: [0.4, 1.5]
      dq_max: 0.5
      ddq_max: 1.5
      theta_k_range: [2.1, 2.3]
      dtheta_k_max: 0.8
      ddtheta_k_max: 6.0
