"""The compiled engine (vsj_studies.kernel) against the numpy batch, the reference.

Both run the same equations on the same numbers (the law of vsj_ppc_ros, the model of
vsj_sim_ros, the same per-run random streams); they differ by the rounding of exp, log,
sin and tanh (libm or kernel_math in the kernel, numpy's vector loops in the batch).
Through a stable closed loop an ulp stays an ulp-sized error: the states agree to ~1e-10
over 10^3 steps, so 1e-9 [rad, rad/s] is the bound asserted up to each run's first
violation, and the verdicts (held, first loop, first violation step, stop) must be the
same. A run that amplifies rounding (found by nudging x(0) by 2 ulps, vsj_studies.agreement)
is held to its own sensitivity instead. The policy cases are short runs with the paper's
gains widened at t0, which break v_theta at 13 ms at 1 kHz (tests/test_batch.py), so every
violation policy acts within the run.
"""
import dataclasses

import numpy as np
import pytest

from vsj_ppc_ros.law import PPCParams
from vsj_ppc_ros.profiles import paper_reference
from vsj_sim_ros import model
from vsj_studies import batch, kernel
from vsj_studies.agreement import AGREEMENT_TRACE, NUDGES, STATE_TOL, compare, nudged
from vsj_studies.delays import DelayModel
from vsj_studies.montecarlo import noise_vector
from vsj_studies.plants import perturbed_plants
from vsj_studies.scenarios import References, reference_family, scenario_states


def both(ppc, plant=model.TABLE_I, reference='paper', **spec):
    """(numpy result, kernel result, comparison) of the same runs."""
    spec.setdefault('trace', AGREEMENT_TRACE)
    a = batch.simulate(ppc, plant, reference, engine='numpy', **spec)
    b = batch.simulate(ppc, plant, reference, engine='kernel', **spec)
    x0 = spec.get('x0', model.PAPER_INITIAL_STATE)
    c = [batch.simulate(ppc, plant, reference, engine='kernel',
                        **dict(spec, x0=nudged(x0, a.n, j)))
         for j in range(len(NUDGES))]
    return a, b, compare(a, b, c)


def assert_agree(a, b, c, after=True, sensitive=None, breaks=0):
    """States up to the first violation (STATE_TOL, or a sensitive run's own rounding
    sensitivity: at most `sensitive` such runs, None: any) and verdicts (at most `breaks`
    runs break at a time set by rounding); with `after`, also the counts and maxima over the
    whole run (else only of the runs that held or stopped at a violation: past a violation a
    loop kept near its stability edge amplifies an ulp)."""
    assert sensitive is None or len(c['sensitive']) <= sensitive, c['sensitive']
    assert len(c['chaotic_break']) <= breaks, c['chaotic_break']
    assert c['max_state_diff'] <= STATE_TOL and c['state_differs'] == [], c
    assert c['verdict_differs'] == [], c['verdict_differs']
    calm = np.ones(a.n, dtype=bool)
    calm[c['sensitive'] + c['chaotic_break']] = False
    if after:
        assert [i for i in c['counts_differ'] if calm[i]] == []
    rows = (calm if after else a.ok | ~np.isnan(a.stopped_at)) & calm
    for k in a.max_ratio:
        np.testing.assert_allclose(b.max_ratio[k][rows], a.max_ratio[k][rows], rtol=1e-7,
                                   atol=1e-12, err_msg=k)
    np.testing.assert_allclose(b.max_abs_u_demand[rows], a.max_abs_u_demand[rows], rtol=1e-7,
                               atol=1e-9)
    np.testing.assert_array_equal(np.isnan(b.max_abs_e_after[calm]),
                                  np.isnan(a.max_abs_e_after[calm]))
    np.testing.assert_array_equal(np.isnan(b.stopped_at[calm]), np.isnan(a.stopped_at[calm]))
    np.testing.assert_allclose(b.stopped_at[calm], a.stopped_at[calm], atol=1e-12)


@pytest.fixture(params=['lanes', 'one-by-one'])
def kernel_path(request, monkeypatch):
    """Both compiled paths: runs side by side (kernel_lanes) and one by one (kernel_core)."""
    monkeypatch.setattr(kernel, 'LANES_ENABLED', [request.param == 'lanes'])
    return request.param


def test_paper_scenario_with_perturbed_plants(kernel_path):
    ppc = PPCParams.from_yaml('config/ppc_1khz_exact.yaml')
    plants, _ = perturbed_plants(12, 0.2, seed=3)
    a, b, c = both(ppc, plants, duration=2.0, voltage_limit=24.0)
    # Some of these runs move by ~1e-8 rad/s after a 2-ulp nudge of theta(0) (through the
    # neutral activation), yet the engines agree to STATE_TOL on every run.
    assert_agree(a, b, c)
    assert c['max_state_diff_sensitive'] <= STATE_TOL
    assert c['held'] >= 1 and c['chaotic_break'] == []
    np.testing.assert_allclose(b.x_final, a.x_final, atol=STATE_TOL)
    np.testing.assert_allclose(b.max_abs_e_after, a.max_abs_e_after, rtol=1e-6, atol=1e-12)


@pytest.mark.parametrize('funnel_init', ['neutral', 'widen'])
@pytest.mark.parametrize('on_violation', ['continue', 'zero_output', 'rearm', 'recover'])
def test_policies_and_activation_modes(funnel_init, on_violation, kernel_path):
    ppc = PPCParams.paper(funnel_init=funnel_init, on_violation=on_violation)
    a, b, c = both(ppc, duration=0.6, voltage_limit=24.0)
    assert not a.ok[0]                    # 1 kHz: the paper's gains break v_theta
    # Latched at 0 V after the violation the plant is open-loop stable: all agrees after it.
    # Neutral: the loop reaches its stability edge before the break at ~0.48 s; the states
    # there and the step of the break are set by rounding (chaotic).
    edge = int(funnel_init == 'neutral')
    assert_agree(a, b, c, after=on_violation == 'zero_output', sensitive=edge, breaks=edge)


def test_reference_family_with_per_run_gains_early_stop_and_ratio_stop(kernel_path):
    refs = reference_family('small')
    x0 = scenario_states(refs)
    ppc = PPCParams.from_yaml('config/ppc_1khz_exact.yaml')
    k = np.linspace(0.8, 1.2, refs.n)
    loops = dict(ppc.loops)
    loops['q'] = dataclasses.replace(loops['q'], kappa=loops['q'].kappa * k)
    ppc = dataclasses.replace(ppc, loops=loops, voltage_limit=np.linspace(20.0, 24.0, refs.n))
    a, b, c = both(ppc, model.TABLE_I, refs, x0=x0, duration=3.0, early_stop=True,
                   stop_output_ratio=0.9, t_converged=0.5)
    # Members 1, 2 (q = 0.4 + 0.1 sin 2t, 0.6 + 0.3 sin 2t) run at their stability edge
    # under these gains (the numpy batch departs from the scalar law path there too, test
    # below) and their ratio stop comes at a step set by rounding; members 6 and 10
    # transiently amplify rounding ~1e6-fold (sensitive: compared to their own sensitivity).
    assert_agree(a, b, c, breaks=2)


def test_strict_activation_is_refused_as_the_law_refuses():
    ppc = PPCParams.paper(funnel_init='strict')
    with pytest.raises(ValueError) as numpy_error:
        batch.simulate(ppc, duration=0.01, engine='numpy')
    with pytest.raises(ValueError) as kernel_error:
        batch.simulate(ppc, duration=0.01, engine='kernel')
    assert str(kernel_error.value) == str(numpy_error.value)


def test_sensors_filters_and_the_integral_extension():
    """Noise (per-run streams), encoders, differenced velocities, both velocity filters and
    the integral extension (config/ppc_1khz_encoder.yaml: low-pass 50 Hz, k_I > 0)."""
    robust = PPCParams.from_yaml('config/ppc_1khz_robust.yaml')
    encoder = PPCParams.from_yaml('config/ppc_1khz_encoder.yaml')
    noise = np.array([1e-6, 1e-5] * 3)                                  # [rad, rad/s]
    enc14 = 2 * np.pi / 2 ** 14                                          # [rad]
    for p, sensing in [
            (robust, dict(noise_std=np.outer(np.linspace(0.5, 1.5, 4), noise))),
            (encoder, dict(noise_std=noise / 10, encoder_resolution=(enc14 / 4,) * 3)),
            (dataclasses.replace(robust, velocity_filter='differentiator',
                                 velocity_filter_hz=150.0),
             dict(encoder_resolution=(enc14 / 4,) * 3, velocity_source='difference')),
            (encoder, dict(encoder_resolution=(enc14,) * 3, velocity_source='difference')),
            (encoder, dict(noise_std=noise / 10, velocity_source='difference'))]:
        a, b, c = both(p, duration=1.0, voltage_limit=24.0, n=4, noise_seed=7, **sensing)
        assert_agree(a, b, c)
        # An encoder count flipped by rounding (a sensitive run) moves the maxima a little.
        calm = np.setdiff1d(np.arange(a.n), c['sensitive'])
        np.testing.assert_allclose(b.max_true_ratio[calm], a.max_true_ratio[calm], rtol=1e-7)
        np.testing.assert_allclose(b.max_true_ratio, a.max_true_ratio, rtol=1e-2)


def test_bumpless_activation_of_the_integral_extension(monkeypatch):
    """theta_r_integral_init 'bumpless' (theta_i(t0) by kernel_core.bumpless_theta_i):
    setpoints held from rest at poses 0.4 ... 1.5 rad. The encoder set (low-pass, integral,
    1e-9 rad of noise) runs one by one (kernel_core); without its filter and noise, and with
    k_I = 0 in one run (no integral there: theta_i = 0; it breaks v_theta), the runs go one
    by one when traced and side by side (kernel_lanes) when not."""
    q0 = np.array([0.4, 0.6, 0.8, 1.0, 1.2, 1.4, 1.5])
    refs = References(q_off=q0, q_amp=0.0, tk_off=2.15, tk_step=0.0)
    x0, _ = model.gravity_equilibrium(q0, 2.15)
    enc = dataclasses.replace(PPCParams.from_yaml('config/ppc_1khz_encoder.yaml'),
                              theta_r_integral_init='bumpless')
    k_i = np.full(len(q0), enc.theta_r_integral)
    k_i[3] = 0.0
    plain = dataclasses.replace(enc, velocity_filter='none', theta_r_integral=k_i)
    spec = dict(x0=x0, duration=1.0, voltage_limit=24.0)
    for p, sensing in [(enc, dict(noise_std=noise_vector(1e-9), noise_seed=3)), (plain, {})]:
        a, b, c = both(p, model.TABLE_I, refs, **spec, **sensing)
        assert_agree(a, b, c)
        assert c['sensitive'] == [] and c['max_state_diff'] <= STATE_TOL
        assert a.ok.sum() >= len(q0) - 1
    from vsj_studies import kernel_lanes
    calls = []
    run_lanes = kernel_lanes.run_lanes
    monkeypatch.setattr(kernel, 'LANES_ENABLED', [True])
    monkeypatch.setattr(kernel_lanes, 'run_lanes',
                        lambda *args: calls.append(1) or run_lanes(*args))
    lanes = batch.simulate(plain, model.TABLE_I, refs, engine='kernel', **spec)
    assert calls
    assert [lanes.first(i)[0] for i in range(a.n)] == [a.first(i)[0] for i in range(a.n)]
    assert a.first(3)[0] == 'v_theta' and not a.ok[3]
    np.testing.assert_array_equal(lanes.ok, a.ok)
    np.testing.assert_allclose(lanes.x_final[a.ok], a.x_final[a.ok], rtol=0, atol=STATE_TOL)
    for k in a.max_ratio:
        np.testing.assert_allclose(lanes.max_ratio[k], a.max_ratio[k], rtol=1e-7, atol=1e-12)


def test_late_commands_delays_and_delay_models():
    ppc = PPCParams.from_yaml('config/ppc_1khz.yaml')
    rng = np.random.default_rng(1)
    steps = 1000
    seq = np.where(rng.random((3, steps)) < 0.02, 1.7e-3, 2e-4)          # [s]
    seq[1, 500] = np.inf                                                   # one lost
    dm = DelayModel([seq[0], seq[2]], 1000.0, block_s=0.1)
    for spec in [dict(late_commands=(0.01, 0.002, 5.0, 0.5), late_seed=4),
                 dict(command_delay=np.array([0.0, 3e-4, 1.2e-3])),
                 dict(command_delay=seq, hold_until_command=True),
                 dict(command_delay=dm, late_seed=2)]:
        a, b, c = both(ppc, duration=1.0, voltage_limit=24.0, n=3, **spec)
        assert_agree(a, b, c)


def test_a_sampled_reference_and_envelopes():
    """A reference sampled at the stamps; with envelopes the runs go one by one."""
    def ref(t):
        q, tk = paper_reference(t)
        return q + 0.05 * np.sin(3.0 * t), tk

    ppc = PPCParams.from_yaml('config/ppc_1khz_exact.yaml')
    plants, _ = perturbed_plants(3, 0.1, seed=5)
    a, b, c = both(ppc, plants, ref, duration=1.0, voltage_limit=24.0,
                   envelope=('e_q_true', 'u_m', 'ratio_v_theta'))
    assert_agree(a, b, c)
    for name in a.envelope:
        for j in (0, 1):
            np.testing.assert_allclose(b.envelope[name][j], a.envelope[name][j], rtol=1e-6,
                                       atol=1e-9, err_msg=name)


def test_kernel_results_are_the_same_bits_for_any_workers_and_shards():
    refs = reference_family('small')
    ppc = PPCParams.from_yaml('config/ppc_1khz_exact.yaml')
    spec = dict(x0=scenario_states(refs), duration=0.5, voltage_limit=24.0,
                noise_std=(1e-4, 1e-3) * 3, engine='kernel')
    one = batch.simulate(ppc, model.TABLE_I, refs, workers=1, **spec)
    split = batch.simulate(ppc, model.TABLE_I, refs, workers=2, shards=5, **spec)
    np.testing.assert_array_equal(one.x_final, split.x_final)
    for k in one.max_ratio:
        np.testing.assert_array_equal(one.max_ratio[k], split.max_ratio[k])


def test_unknown_engine_is_refused():
    with pytest.raises(ValueError, match='engine'):
        batch.simulate(duration=0.01, engine='fortran')


def test_output_loops_kept_as_configured_run_on_the_numpy_engine_loudly():
    """M_q = 0.9 under funnel_init 'neutral': the law keeps the output funnel as configured
    (funnel_init_outputs 'configured'), which the kernel's activation does not do, so
    engine='kernel' warns and gives the numpy engine's result."""
    paper = PPCParams.paper()
    loops = dict(paper.loops, q=dataclasses.replace(paper.loops['q'], M=0.9))
    p = dataclasses.replace(paper, loops=loops)
    ref = batch.simulate(p, rate_hz=1000.0, duration=0.05, engine='numpy')
    with pytest.warns(batch.KernelFallbackWarning, match='output loops'):
        got = batch.simulate(p, rate_hz=1000.0, duration=0.05, engine='kernel')
    np.testing.assert_array_equal(got.x_final, ref.x_final)
    allowed = dataclasses.replace(p, funnel_init_outputs='neutral')
    assert kernel.unsupported(allowed) == '' and kernel.unsupported(paper) == ''


def test_the_kernel_is_the_scalar_law_path_of_the_nodes():
    """On the run where the numpy batch amplifies its own rounding, the kernel follows the
    scalar law + rk4_step_scalar (libm, as the kernel) to rounding for the whole run."""
    from vsj_ppc_ros.law import PPC
    from vsj_studies.closed_loop import ClosedLoop
    refs = reference_family('small').subset([1])
    x0 = scenario_states(refs)
    ppc = dataclasses.replace(PPCParams.from_yaml('config/ppc_1khz_exact.yaml'), voltage_limit=24.0)
    b = batch.simulate(ppc, model.TABLE_I, refs, engine='kernel', x0=x0, duration=2.0,
                       voltage_limit=24.0, trace=AGREEMENT_TRACE)
    ref = lambda t: tuple(float(np.reshape(v, -1)[0]) for v in refs(t))    # noqa: E731
    loop = ClosedLoop(PPC(ppc), ref, 1000.0, model.TABLE_I.replace(voltage_limit=24.0))
    x = tuple(float(v) for v in x0[0])
    loop.activate(x)
    worst = 0.0
    for k in range(b.steps):
        worst = max(worst, max(abs(x[j] - b.trace[s][k, 0]) for j, s in
                               enumerate(AGREEMENT_TRACE[:6])))
        _, x = loop.step(x, k)
    assert worst <= 1e-12


def test_a_sampled_reference_side_by_side():
    def ref(t):
        return 1.0 + 0.1 * np.sin(2.0 * t), 2.2 + 0.05 * np.cos(t)

    plants, _ = perturbed_plants(20, 0.1, seed=6)
    a, b, c = both(PPCParams.from_yaml('config/ppc_1khz_exact.yaml'), plants, ref,
                   duration=1.0, voltage_limit=24.0)
    assert_agree(a, b, c)


def test_vectorized_exp_log_sin_are_within_an_ulp_of_libm():
    import math
    from numba import njit
    from vsj_studies import kernel_math as km
    rng = np.random.default_rng(0)

    def ulps(got, want):
        return np.max(np.abs(got - want) / np.spacing(np.abs(want)))

    x = np.concatenate([rng.uniform(-60.0, 0.0, 20000), rng.uniform(-708.0, 709.0, 20000)])
    y = x.copy()
    scratch = np.empty(len(x))
    km.vexp(y, scratch, scratch.view(np.int64), len(y))
    assert ulps(y, np.array([math.exp(v) for v in x])) <= 1.0
    x = np.exp(rng.uniform(-16.0, 16.0, 40000))          # (x - lo)/(hi - x) and wider
    y = x.copy()
    km.vlog(y, y.view(np.int64), np.empty(len(x)), len(y))
    want = np.array([math.log(v) for v in x])
    assert np.all(np.abs(y - want) <= 2.3e-16 * np.maximum(1.0, np.abs(want)))
    sin = njit(lambda v: np.array([km.sin1(e) for e in v]))
    x = np.concatenate([rng.uniform(-3.5, 3.5, 20000), rng.uniform(-100.0, 100.0, 20000)])
    assert np.max(np.abs(sin(x) - np.array([math.sin(v) for v in x]))) <= 1.2e-16
