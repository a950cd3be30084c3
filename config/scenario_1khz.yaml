# The paper's scenario (Section IV: x(0), reference, 10 s) at the rate and supply a ROS node
# actually has: 1 kHz control and simulation, +-24 V. The paper's gains break the v_theta
# funnel here (at 0.482 s; the break time is chaotic, 0.27-0.51 s under 1e-12-1e-6 rad
# perturbations: docs/findings.md#sampling-rate); ppc_1khz_exact.yaml is the vsj-tune set for
# 1 kHz / 24 V with exact sampling, as here (ppc_1khz.yaml: the set for real time).
#   vsj-demo --config config/scenario_1khz.yaml --rate 1000 --out runs/paper_1khz
scenario:
  name: paper_1khz
  duration: 10.0            # [s] simulated
  rate_hz: 1000.0           # [Hz]
  voltage_limit: 24.0       # [V] simulator and controller (the CompAct-VSA's supply)
  sim_params: compact_vsa.yaml
  ppc_params: ppc_1khz_exact.yaml
  paper_claims: true        # print measured | paper | holds for the claims of Section IV
  reference:                # vsj-reference parameters
    profile: paper
