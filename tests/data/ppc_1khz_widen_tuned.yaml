# The 1 kHz gains config/ppc_1khz.yaml shipped before neutral activation (found by vsj-tune
# under funnel_init widen), kept as a fixture: an independent implementation of the law and
# plant measured on it, paper scenario, 24 V, a constant command delay d inside each period:
# holds at d = 0, v_theta breaks at 0.48 s with d = 0.2 ms, v_k at 0.09 s with d = 1 ms.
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
    funnel_init: widen
    on_violation: continue
    voltage_limit: 24.0
    state_timeout: 0.1
