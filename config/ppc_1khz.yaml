# PPC gains for 1 kHz control under +-24 V that tolerate command delay: the set for a
# real-time simulator (command_timing: arrival) or hardware, where a command acts from the
# instant it arrives. Found by vsj-tune against a constant delay of one full period (each
# command arrives at the end of its period), from config/ppc_1khz_robust.yaml at commit 2d05096:
#   vsj-tune --rate 1000 --out config/ppc_1khz.yaml --start config/ppc_1khz_robust.yaml
#     --stages 4 --rounds 2 --train-family paper --train-plants 3 --corners
#     --verify-family paper --verify-plants 30 --popsize 40 --maxiter 60 --patience 25
#     --seed 41 --command-delay 0.001 --workers 1
# Output funnels q, theta_k: exactly Table II; M of every loop as Table II; widen_margin 0.1.
# funnel_init neutral. Verified (docs/studies.md "Command delay"; tests/test_studies.py),
# paper reference and x(0), 1 kHz, +-24 V, 10 s:
#   * lockstep, nominal plant: every funnel held, max |e_q|/rho 0.6415, max |e_thetak|/rho
#     0.5776; after 2 s |e_q| <= 6.33e-03 rad, |e_thetak| <= 2.90e-03 rad;
#   * delay margin: constant command delays up to 1.1 ms hold every funnel (1.25 ms breaks
#     v_theta at 3.62 s, 1.5 ms at 0.52 s). Same table for the other sets: ppc_1khz_exact.yaml 0 ms,
#     ppc_1khz_robust.yaml 0.35 ms, the paper's gains at 10 kHz 0.1 ms;
#   * Monte Carlo of plants (vsj-montecarlo --config config/ppc_1khz.yaml --rate 1000
#     --n 1000 --spread S --seed 0): +-20 %: 97.5 % hold every funnel noise-free (worst output
#     ratio 0.733), but 85 % with 1e-9 rad of measurement noise (scripts/claim_spreads.py,
#     docs/studies.md "Shipped sets under perturbation"); +-30 %: 88.9 % / 74 %;
#   * reference family 'standard', nominal plant: 10 of 48 members hold with max output
#     |e|/rho <= 0.8 (9 with 1e-9 rad of noise);
#   * emulated real time (vsj_studies.delays.DelayModel of the recorded runs in
#     docs/performance.md, 8 runs of 60 s): composed (vsj-loop) 3 of 8 hold, the others break
#     v_theta at 0.6-59 s; two processes 0 of 8 (0.01-1.8 s).
# Real-time runs of 10 minutes, 1 kHz, SCHED_FIFO 50, 2-core VM (docs/performance.md): two
# processes held every funnel with no violation in 3 consecutive runs on the quiet VM, in 1 of
# 3 while it was shared (the others lost v_theta at 71.6 s and 512 s in bursts of answers
# 1-2.4 ms late); composed (vsj-loop) kept both output funnels in 3 of 3 on the shared VM (2
# without any violation). The lockstep set with the most margin in the Monte Carlo and over
# references is config/ppc_1khz_exact.yaml (no delay margin).
# Every number is a float so that ROS 2 types the parameters as double.
vsj_ppc:
  ros__parameters:
    q:
      rho_0: 0.1
      rho_inf: 0.01
      l: 4.0
      M: 1.0
      a: 0.0024166035105917956
      kappa: 229.14852541325496
      widen_margin: 0.1
    v_q:
      rho_0: 25.102785585311597
      rho_inf: 10.754531464325126
      l: 3.3172466766206163
      M: 1.0
      a: 168.5268355743807
      kappa: 0.00010498649559706377
      widen_margin: 0.1
    theta:
      rho_0: 2.988182231560348
      rho_inf: 2.0416581217149266
      l: 13.3096978749823
      M: 0.0
      a: 0.0633762752430325
      kappa: 391.4838733235408
      widen_margin: 0.1
    v_theta:
      rho_0: 3.5781750140071766
      rho_inf: 1.6487316981213116
      l: 0.9294306687555755
      M: 1.0
      a: 0.12984210214573946
      kappa: 36.55553658883413
      widen_margin: 0.1
    theta_k:
      rho_0: 0.1
      rho_inf: 0.01
      l: 4.0
      M: 1.0
      a: 0.07442701898245414
      kappa: 1.370801089478507
      widen_margin: 0.1
    v_k:
      rho_0: 14.073950814381385
      rho_inf: 5.6342330146400945
      l: 11.177223842141684
      M: 1.0
      a: 0.1432769216414635
      kappa: 5.217417237231288
      widen_margin: 0.1
    funnel_init: neutral
    # A broken inner loop is re-armed keeping the output funnels that hold (docs/ppc.md,
    # Runtime violations): real time on a host that stalls recovers instead of losing
    # the joint for good (docs/performance.md "Recovering in real time"). A study's hold share
    # counts runs without any violation: the same with continue.
    on_violation: recover
    voltage_limit: 24.0
    violation_margin: 0.001
    velocity_filter: none
    velocity_filter_hz: 100.0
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
