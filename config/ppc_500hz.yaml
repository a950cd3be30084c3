# PPC gains for 500 Hz control under +-24 V, found by vsj-tune (as config/ppc_1khz.yaml).
# Output funnels q, theta_k: exactly Table II; M of every loop as Table II.
#   vsj-tune --rate 500 --out config/ppc_500hz.yaml --start <the 1 kHz search's start>
#     --stages 14 --rounds 2 --train-family paper --train-plants 30 --corners
#     --verify-family paper --verify-plants 300 --popsize 40 --maxiter 60 --patience 20 --seed 5
# Verified (README; tests/test_studies.py):
#   * paper scenario, nominal plant, 500 Hz, 24 V: every funnel held, max |e_q|/rho 0.513,
#     max |e_thetak|/rho 0.505;
#   * Monte Carlo of plants, paper reference (--n 1000 --seed 0): +-20 %: 94.0 % hold every
#     funnel (the failures break v_theta); +-30 %: 76.4 %. This does NOT meet the tuner's
#     spec (robust at +-20 %): 500 Hz is reached for the nominal plant, not with margin;
#   * reference family 'standard', nominal plant: 13 of 48 members hold.
# 250 Hz was not reached: no candidate held even the paper scenario on the nominal plant.
# Every number is a float so that ROS 2 types the parameters as double.
vsj_ppc:
  ros__parameters:
    q:
      rho_0: 0.1
      rho_inf: 0.01
      l: 4.0
      M: 1.0
      a: 0.005436934618457674
      kappa: 223.9822164210349
    v_q:
      rho_0: 22.32735240759503
      rho_inf: 9.577076966876357
      l: 16.383385659983638
      M: 1.0
      a: 6.470210365856179
      kappa: 0.021842783871551835
    theta:
      rho_0: 2.064143190279963
      rho_inf: 2.011070265764003
      l: 1.8557298271279565
      M: 0.0
      a: 6.177698235587493
      kappa: 6.4502001792666315
    v_theta:
      rho_0: 58.794224213002856
      rho_inf: 17.081730783495654
      l: 20.446123224134507
      M: 1.0
      a: 11.61476957531487
      kappa: 9.670991594718263
    theta_k:
      rho_0: 0.1
      rho_inf: 0.01
      l: 4.0
      M: 1.0
      a: 0.008350967068365366
      kappa: 50.9086571660877
    v_k:
      rho_0: 3.6341493252805215
      rho_inf: 1.8498974118345992
      l: 4.336956933536768
      M: 1.0
      a: 0.25458981447306156
      kappa: 6.17721707444523
    funnel_init: neutral
    on_violation: continue
    voltage_limit: 24.0
    state_timeout: 0.1
