"""What the tests claim about the paper's scenario, and where each bound comes from.

Two kinds of numbers live here, and no test pins a figure of a chaotic closed loop to one
machine's digits:

* Independent values: measured by an implementation that shares no code with this one
  (docs/findings.md#what-holds, "Independent check"), or derived by hand. A test may compare to them
  with the tolerance their precision gives.
* Windows: a run that breaks breaks when its unstable motion has grown from the size of
  its perturbation to the edge of a funnel, so the break time follows the last bits of
  libm and of numpy's SIMD kernels (they differ between CPUs) and any noise. A window
  covers the spread measured over seeded perturbations (scripts/claim_spreads.py and the
  commands of docs/findings.md#sampling-rate), with a margin.
"""

# The paper's gains at 10 kHz, +-24 V, neutral activation, 10 s: max |e|/rho of both
# outputs, as the independent implementation measured them (0.65, 0.06: two digits).
PAPER_10KHZ_RATIO_Q = (0.65, 0.01)              # (value, tolerance)
PAPER_10KHZ_RATIO_THETA_K = (0.06, 0.005)
# Section IV's steady state: |e_q|, |e_theta_k| after 2 s within the output funnels' rho_inf
# (Table II: 0.01 rad), which is what the specification asks.
RHO_INF_OUTPUTS = 0.01                           # [rad]

# The paper's gains at 1 kHz, +-24 V, neutral: v_theta breaks first. Measured: 0.482 s
# unperturbed on an AMD EPYC (0.429-0.430 s on Xeons; 0.430 s through vsj-rate-study's
# shorter run), 0.400-0.511 s with theta(0) moved by +-1e-12 / 1e-9 / 1e-6 rad, 0.269-0.503 s
# over 80 seeds of 1e-9 rad measurement noise (docs/findings.md#sampling-rate).
PAPER_1KHZ_BREAK_S = (0.25, 0.60)
# A run over this long contains the break wherever the window puts it.
PAPER_1KHZ_PAST_BREAK_S = 0.7

# Without a voltage limit (1000 V) the breaks are of a linearly unstable v_theta loop
# (tests/test_studies.py derives where it becomes unstable): its mode grows from the size
# of the perturbation, so the unperturbed run (round-off only) breaks last. Measured
# unperturbed / over 10 seeds of 1e-9 rad noise: 1 kHz widen 0.134 / 0.110-0.114 s;
# 2 kHz neutral 0.0975 / 0.0795-0.090 s; 2 kHz widen 0.256 / 0.229-0.231 s. 1 kHz neutral
# breaks at 4 ms in every case (unstable from t0), widen at 24 V at 13 ms.
UNLIMITED_BREAK_S = {(1000.0, 'neutral'): (0.003, 0.006), (1000.0, 'widen'): (0.09, 0.16),
                     (2000.0, 'neutral'): (0.07, 0.12), (2000.0, 'widen'): (0.20, 0.29)}
WIDEN_24V_BREAK_S = (0.011, 0.016)


def within(value, window):
    """value lies in the closed window (lo, hi)."""
    lo, hi = window
    return lo <= value <= hi


def paper_10khz_ratio(output):
    """pytest.approx of the independent max |e|/rho of `output` ('q' or 'theta_k')."""
    import pytest

    value, tol = {'q': PAPER_10KHZ_RATIO_Q, 'theta_k': PAPER_10KHZ_RATIO_THETA_K}[output]
    return pytest.approx(value, abs=tol)
