# The two-joint arm (issue 24), end to end (vsj-demo; `make demo-arm` runs it into runs/arm/):
# vsj-sim with config/arm_2dof.yaml (joints: 2) and vsj-ppc with config/ppc_arm_2dof.yaml
# (decentralized PPC, joint_<i>.* gains) in lockstep at 1 kHz with the 24 V supply, on the arm
# reference (vsj-reference -p profile:=arm), 10 s; the case tests/test_ppc_arm.py checks.
# The bag holds the per-joint topics (/vsj/stiffness_i, /vsj/ppc/signals_i); metrics.json
# has one entry per joint under `joints`, the figures one set per joint (*_joint<i>.png).
scenario:
  name: arm
  duration: 10.0            # [s] simulated
  rate_hz: 1000.0           # [Hz]
  voltage_limit: 24.0       # [V] simulator and controller
  sim_params: arm_2dof.yaml
  ppc_params: ppc_arm_2dof.yaml
  paper_claims: false       # the paper's claims are one joint's
  reference:                # vsj-reference parameters
    profile: arm
