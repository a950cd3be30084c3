# Decentralized PPC of the two-joint CompAct-VSA arm (config/arm_2dof.yaml): joints: 2,
# joint i's gains joint_<i>.<loop>.<field>, the policies shared (docs/ppc.md "N joints").
# Gains: the differential-evolution search on the arm batch (vsj_studies batch.simulate with
# arm.ArmParams, the arm reference scenarios.PAPER_ARM_REFERENCE, 1 kHz, +-24 V):
#   scripts/arm_tune.py --maxiter 60 --popsize 32 --seed 1 --payloads 0,0.1,0.2
# started from config/ppc_1khz_envelope.yaml (its policies: integral extension started
# bumpless, 150-Hz velocity low-pass, funnel_init neutral, on_violation recover), best score
# 0.6455; output funnels q, theta_k of both joints exactly Table II.
# Holds (scripts/arm_check.py with these gains, joint 1 / joint 2): every funnel of both joints
# for 10 s at 1 kHz, +-24 V, payload 0 ... 0.5 kg, on the arm reference from rest at
# q = (1.0, 0.5) rad, theta_k = 2.15 rad; and in lockstep with vsj-sim
# (tests/test_ppc_arm.py, the same trajectory as the batch).
# Each joint's envelope (joint_<i>.reference_envelope.*): joint 1 q_d in [0.3, 1.5] rad,
# joint 2 q_d in [0.3, 0.8] rad (around its pose of the arm reference, 0.5 rad), the other
# bounds the target's. Over random references in them (scripts/arm_envelope_mc.py --runs 1000
# --q-range 2:0.3,0.8; links and motors +-20 %, payload 0-0.2 kg, 1e-9 rad noise) 96.6 % of
# the arms hold every funnel (docs/studies.md "Per-joint gains for the arm": with joint 2
# over [0.3, 1.5] 94.0 %, joint 2's v_theta first). activation_entry: off, the default (the
# entry blend is one joint's: refused for joints >= 2).
# Usage: vsj-ppc --ros-args --params-file config/ppc_arm_2dof.yaml
# Every number is a float so that ROS 2 types the parameters as double.
vsj_ppc:
  ros__parameters:
    joints: 2
    joint_1:
      q:
        rho_0: 0.1
        rho_inf: 0.01
        l: 4.0
        M: 1.0
        a: 0.005521916563711149
        kappa: 41.65923274386631
        widen_margin: 0.1
      v_q:
        rho_0: 11.130512454343735
        rho_inf: 6.264363467420106
        l: 4.798444867180322
        M: 1.0
        a: 2.5108130428252755
        kappa: 0.04960747105464616
        widen_margin: 0.1
      theta:
        rho_0: 1.6144131764702472
        rho_inf: 1.5418922812287739
        l: 0.705740200459092
        M: 0.0
        a: 0.07618523932044964
        kappa: 740.5396530407703
        widen_margin: 0.1
      v_theta:
        rho_0: 8.501237055332728
        rho_inf: 5.944882246369428
        l: 7.006569696018611
        M: 1.0
        a: 3.505406892743495
        kappa: 18.293253886698277
        widen_margin: 0.1
      theta_k:
        rho_0: 0.1
        rho_inf: 0.01
        l: 4.0
        M: 1.0
        a: 0.0002598480481813053
        kappa: 378.88124256085524
        widen_margin: 0.1
      v_k:
        rho_0: 43.00095217655237
        rho_inf: 14.35292862607366
        l: 8.76944158427123
        M: 1.0
        a: 1.9199896611752687
        kappa: 8.690915624831035
        widen_margin: 0.1
      reference_envelope:
        q_range: [0.3, 1.5]
        dq_max: 0.5
        ddq_max: 1.5
        theta_k_range: [2.1, 2.3]
        dtheta_k_max: 0.8
        ddtheta_k_max: 6.0
    joint_2:
      q:
        rho_0: 0.1
        rho_inf: 0.01
        l: 4.0
        M: 1.0
        a: 0.001846662438871182
        kappa: 452.4137286522986
        widen_margin: 0.1
      v_q:
        rho_0: 39.55766377653798
        rho_inf: 31.305271800749097
        l: 0.6169722387190618
        M: 1.0
        a: 1.561365487934122
        kappa: 0.005449763823474689
        widen_margin: 0.1
      theta:
        rho_0: 1.074660558505673
        rho_inf: 1.0515970170460598
        l: 4.283791634047927
        M: 0.0
        a: 0.07259918746704926
        kappa: 901.0096549477328
        widen_margin: 0.1
      v_theta:
        rho_0: 6.4151702091720875
        rho_inf: 3.404913929977383
        l: 5.942807434030195
        M: 1.0
        a: 9.153927202637824
        kappa: 1.5854836861464514
        widen_margin: 0.1
      theta_k:
        rho_0: 0.1
        rho_inf: 0.01
        l: 4.0
        M: 1.0
        a: 0.002455942107018601
        kappa: 137.99102920796506
        widen_margin: 0.1
      v_k:
        rho_0: 15.046837107637126
        rho_inf: 12.040758300268768
        l: 4.892046522014201
        M: 1.0
        a: 1.7250984887547411
        kappa: 14.09496009935178
        widen_margin: 0.1
      reference_envelope:
        q_range: [0.3, 0.8]
        dq_max: 0.5
        ddq_max: 1.5
        theta_k_range: [2.1, 2.3]
        dtheta_k_max: 0.8
        ddtheta_k_max: 6.0
    funnel_init: neutral
    funnel_init_outputs: configured
    on_violation: recover
    voltage_limit: 24.0
    violation_margin: 0.001
    velocity_filter: lowpass
    velocity_filter_hz: 150.0
    theta_r_integral: 16.218668409095585
    theta_r_integral_limit: 3.0
    theta_r_integral_init: bumpless
    state_timeout: 0.1
