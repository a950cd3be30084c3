# Gains for the soak (tests/test_soak.py) when config/ppc_1khz_exact.yaml does not exist:
# a 1 kHz / 24 V candidate from the first stage of `vsj-tune --rate 1000` (paper reference,
# nominal plant; output funnels q, theta_k exactly Table II). Verified for the soak only:
# batch.simulate over 600 s of the soak's periodic reference at 1 kHz / 24 V holds every
# funnel (max |e/rho| q 0.371, theta_k 0.138; max |e_q| after 2 s 0.0027 rad). NOT robust:
# a 5 Nm link pulse, 10 % message loss or a 10 ms outage at 0 V breaks it (measured), so it
# is no substitute for the tuned gains of config/ppc_1khz_exact.yaml.
vsj_ppc:
  ros__parameters:
    q:
      rho_0: 0.1
      rho_inf: 0.01
      l: 4.0
      M: 1.0
      a: 0.02733209254370337
      kappa: 34.077032865330025
    v_q:
      rho_0: 23.130085758351406
      rho_inf: 13.696411256364817
      l: 2.0254575990110837
      M: 1.0
      a: 0.6662182838344219
      kappa: 0.10437542155143652
    theta:
      rho_0: 2.043759911862521
      rho_inf: 1.8297727174324296
      l: 18.095507365011418
      M: 0.0
      a: 26.40064091136466
      kappa: 0.4996368064414876
    v_theta:
      rho_0: 53.595391254138676
      rho_inf: 17.612268410297638
      l: 13.566119885392851
      M: 1.0
      a: 9.966779922058032
      kappa: 27.618504415407585
    theta_k:
      rho_0: 0.1
      rho_inf: 0.01
      l: 4.0
      M: 1.0
      a: 0.027002584670964162
      kappa: 28.902202040176547
    v_k:
      rho_0: 41.727488780699176
      rho_inf: 12.64737238773649
      l: 5.555639067805494
      M: 1.0
      a: 1.0247242181490437
      kappa: 2.4752801071373765
    funnel_init: widen
    on_violation: continue
    voltage_limit: 24.0
    state_timeout: 0.1
