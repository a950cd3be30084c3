# Section IV of the paper, end to end (vsj-demo; `make demo` runs it into runs/paper/).
# Parameter files are relative to this file; the values below override them.
# The paper's gains (ppc_paper.yaml, default activation funnel_init neutral) with the
# CompAct-VSA's 24 V supply hold every funnel for 10 s at 10 kHz (NOTES item 4; at 2 kHz too,
# at 1 kHz the v_theta funnel breaks at ~0.48 s: scenario_1khz.yaml). vsj-demo prints the run
# beside the paper's claims for Figs. 5-7 (paper_claims).
scenario:
  name: paper
  duration: 10.0            # [s] simulated
  rate_hz: 10000.0          # [Hz] the paper's gains need fast sampling (NOTES item 4)
  voltage_limit: 24.0       # [V] simulator and controller: the supply of Section IV
  sim_params: compact_vsa.yaml
  ppc_params: ppc_paper.yaml
  paper_claims: true        # print measured | paper | holds for the claims of Section IV
  reference:                # vsj-reference parameters
    profile: paper
