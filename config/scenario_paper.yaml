# Section IV of the paper, end to end (vsj-demo; `make demo` runs it into runs/paper/).
# Parameter files are relative to this file; the values below override them.
# The paper's gains (ppc_paper.yaml, default activation funnel_init neutral: rho_theta(0) at
# the neutral point, 2.0496) with the CompAct-VSA's 24 V supply hold every funnel for 10 s at
# 10 kHz (docs/findings.md#what-holds). At 2 kHz they hold only with u_m at the 24 V rail
# 41 % of the time; at 1 kHz the v_theta funnel breaks at 0.27-0.51 s (scenario_1khz.yaml).
# vsj-demo prints the run beside the paper's claims for Figs. 5-7 (paper_claims).
scenario:
  name: paper
  duration: 10.0            # [s] simulated
  rate_hz: 10000.0          # [Hz] the paper's gains need fast sampling (docs/findings.md)
  voltage_limit: 24.0       # [V] simulator and controller: the supply of Section IV
  sim_params: compact_vsa.yaml
  ppc_params: ppc_paper.yaml
  paper_claims: true        # print measured | paper | holds for the claims of Section IV
  reference:                # vsj-reference parameters
    profile: paper
