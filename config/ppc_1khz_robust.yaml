# PPC gains for 1 kHz control under +-24 V, tuned for robustness to the plant and to sensor
# noise (the alternative to ppc_1khz.yaml, which covers more references). Found by vsj-tune
# from config/ppc_1khz.yaml with noise in training (reproducible from this repository):
#   vsj-tune --rate 1000 --out config/ppc_1khz_robust.yaml --start config/ppc_1khz.yaml
#     --stages 14 --rounds 1 --train-family paper --train-plants 5 --corners
#     --verify-family paper --verify-plants 100 --popsize 40 --maxiter 60 --patience 25
#     --seed 31 --noise 1e-6 --workers 2
# Output funnels q, theta_k: exactly Table II; M of every loop as Table II.
# Verified (README "Discrete time and the voltage limit"; tests/test_studies.py):
#   * paper scenario, nominal plant, 1 kHz, 24 V: every funnel held, max |e_q|/rho 0.454,
#     max |e_thetak|/rho 0.125;
#   * Monte Carlo of plants, paper reference (--n 1000 --seed 0): +-20 %: 100 %, +-30 %: 100 %
#     hold every funnel (worst output ratio 0.48 / 0.50);
#   * sensor noise (nominal plant, 200 runs; std on positions, 10x on velocities): 1e-6 rad:
#     100 %; 3e-6: 45.5 %; 1e-5: 0 %;
#   * reference family 'standard', nominal plant: 16 of 48 members hold (ppc_1khz.yaml: 33).
# Every number is a float so that ROS 2 types the parameters as double.
vsj_ppc:
  ros__parameters:
    q:
      rho_0: 0.1
      rho_inf: 0.01
      l: 4.0
      M: 1.0
      a: 0.00755414332919668
      kappa: 171.80801198827484
    v_q:
      rho_0: 26.86640244030564
      rho_inf: 12.302679003962599
      l: 3.8846401272440967
      M: 1.0
      a: 60.59985690135787
      kappa: 0.0005687128348661948
    theta:
      rho_0: 2.076516806372339
      rho_inf: 2.0358007905611166
      l: 1.6217938808710288
      M: 0.0
      a: 0.3380591315340623
      kappa: 880.2661799136961
    v_theta:
      rho_0: 55.04157207922017
      rho_inf: 31.00175023900794
      l: 3.5408556043278967
      M: 1.0
      a: 5.704310706703783
      kappa: 45.67735967018198
    theta_k:
      rho_0: 0.1
      rho_inf: 0.01
      l: 4.0
      M: 1.0
      a: 0.003494912229933253
      kappa: 489.6472487518829
    v_k:
      rho_0: 10.98673000810773
      rho_inf: 4.597609606584214
      l: 4.590737970648989
      M: 1.0
      a: 4.8284870432396785
      kappa: 1.4709244378688386
    funnel_init: neutral
    on_violation: continue
    voltage_limit: 24.0
    state_timeout: 0.1
