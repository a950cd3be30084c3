# Section IV of the paper, end to end (vsj-demo; `make demo` runs it into runs/paper/).
# Parameter files are relative to this file; the values below override them.
scenario:
  name: paper
  duration: 10.0            # [s] simulated
  rate_hz: 10000.0          # [Hz] the paper's gains need fast sampling (NOTES item 4)
  # The paper's claim (funnels hold with its gains) needs far more than 24 V during the
  # first ~10 ms from x(0); with 24 V the v_theta funnel breaks at 13 ms at every rate
  # (README, "Findings"). 1000 V reproduces the paper; set 24.0 to see the hardware limit.
  voltage_limit: 1000.0     # [V] simulator and controller
  sim_params: compact_vsa.yaml
  ppc_params: ppc_paper.yaml
  reference:                # vsj-reference parameters
    profile: paper
