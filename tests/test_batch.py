"""The batch simulator (vsj_studies.batch) against the single loops it must reproduce.

Single loop 1: the scalar law path PPC(params) + model.rk4_step_scalar (ClosedLoop).
Single loop 2: the in-process ROS lockstep loop (vsj_bringup.harness.closed_loop).
The batch runs the vectorized law PPC(params, n=N) and model.rk4_step; the equations are the
same code, so the trajectories agree to rounding (math vs numpy transcendental functions)
as long as the closed loop does not amplify rounding (an unstable discrete loop does, by
its spectral radius per step: the paper's gains at 1 kHz without the voltage limit grow
an ulp to O(1) in ~20 steps, so those cases are compared only where they are defined).

Where a test expects a violation or none, the independent reason is
docs/findings.md#sampling-rate (measured with another implementation too): with the 24 V
supply and the default neutral activation the paper's gains hold at 10 kHz and break the
v_theta funnel at 1 kHz at tau ~ 0.41-0.48 s;
with the v_theta funnel widened at t0 ('widen') they break it at ~13 ms at every rate.
"""
import dataclasses
import os

import numpy as np
import pytest

from claims import PAPER_1KHZ_BREAK_S, PAPER_1KHZ_PAST_BREAK_S, within
from vsj_msgs_py.contract import PPC_LOOPS, STATE_LABELS
from vsj_ppc_ros.law import LoopParams, PPC, PPCParams
from vsj_ppc_ros.profiles import paper_reference
from vsj_sim_ros import model
from vsj_studies import batch, bench, streams
from vsj_studies.closed_loop import ClosedLoop

CONFIG = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), 'config')

X0 = model.PAPER_INITIAL_STATE
TRACE = list(STATE_LABELS) + ['u_m', 'u_k', 'q_d', 'theta_k_d'] + [f'ratio_{k}' for k in PPC_LOOPS]


def scalar_run(ppc, plant, rate_hz, duration, x0=X0, reference=paper_reference):
    """The scalar law + rk4_step_scalar, at the simulator's stamps; returns arrays and law."""
    loop = ClosedLoop(PPC(ppc), reference, rate_hz, plant)
    x = tuple(float(v) for v in x0)
    loop.activate(x)
    steps = int(round(duration * rate_hz))
    rec = {name: np.empty(steps) for name in TRACE}
    for k in range(steps):
        u, x_next = loop.step(x, k)
        snap = loop.law.snapshot
        for j, name in enumerate(STATE_LABELS):
            rec[name][k] = x[j]
        for name in TRACE[len(STATE_LABELS):]:
            rec[name][k] = getattr(snap, name)
        x = x_next
    return rec, loop.law, x


def first_violation(ctl):
    firsts = {}
    for ev in ctl.violation_events:
        firsts.setdefault(ev.loop, ev.tau)
    return firsts


def assert_same(rec, res, col=0, atol=1e-9):
    for name in TRACE:
        np.testing.assert_allclose(res.trace[name][:, col], rec[name], rtol=1e-9, atol=atol,
                                   err_msg=name)


@pytest.mark.parametrize('rate_hz, duration, funnel_init', [(1000.0, PAPER_1KHZ_PAST_BREAK_S,
                                                             'neutral'),
                                                            (10000.0, 0.2, 'neutral'),
                                                            (1000.0, 0.3, 'widen')])
def test_one_run_equals_the_scalar_law_and_scalar_model(rate_hz, duration, funnel_init):
    limit = 24.0
    ppc = PPCParams.paper(voltage_limit=limit, funnel_init=funnel_init)
    plant = model.TABLE_I.replace(voltage_limit=limit)
    rec, ctl, x_end = scalar_run(ppc, plant, rate_hz, duration)
    res = batch.simulate(ppc, plant, 'paper', rate_hz=rate_hz, duration=duration, trace=TRACE)
    assert res.n == 1 and res.steps == len(rec['q'])
    assert_same(rec, res)
    np.testing.assert_allclose(res.x_final[0], x_end, rtol=1e-9, atol=1e-9)
    for loop in PPC_LOOPS:
        assert res.violations[loop][0] == ctl.violations[loop], loop
    firsts = first_violation(ctl)
    for loop in PPC_LOOPS:
        if loop in firsts:
            assert res.first_violation[loop][0] == pytest.approx(firsts[loop], abs=1e-12)
        else:
            assert np.isnan(res.first_violation[loop][0])
    # Max ratios and voltages are those of the trace.
    for loop in PPC_LOOPS:
        assert res.max_ratio[loop][0] == pytest.approx(np.max(np.abs(rec[f'ratio_{loop}'])),
                                                       rel=1e-9)
    assert res.max_abs_u[0, 0] == pytest.approx(np.max(np.abs(rec['u_m'])), rel=1e-9)
    # docs/findings.md#sampling-rate at 24 V: neutral holds at 10 kHz and breaks v_theta at 1 kHz at a chaotic
    # time (the window of tests/claims.py; both paths agree past it); widen breaks at 13 ms.
    if funnel_init == 'widen':
        assert ctl.report.widened == ('v_theta',)
        assert res.first(0) == ('v_theta', pytest.approx(0.013, abs=1e-9))
        assert not res.ok[0]
    elif rate_hz == 1000.0:
        assert ctl.report.neutral == ('theta',) and ctl.report.widened == ()
        loop, tau = res.first(0)
        assert loop == 'v_theta' and within(tau, PAPER_1KHZ_BREAK_S) and not res.ok[0]
        assert tau == pytest.approx(firsts['v_theta'], abs=1e-12)
    else:
        assert ctl.report.neutral == ('theta',) and res.ok[0]
        assert res.max_abs_u[0, 0] <= limit


def _mixed_batch():
    """Four different runs: two controllers x two plants, different references and x(0)."""
    paper = PPCParams.paper()
    loops = dict(paper.loops)
    loops['v_theta'] = LoopParams(20.0, 15.0, 13.4, 1.0, 12.0, 8.0)
    loops['theta'] = LoopParams(2.3, 2.06, 16.26, 0.0, 13.5, 0.4)
    loops['theta_k'] = LoopParams(0.1, 0.01, 4.0, 1.0, 0.02, 15.0)
    other = PPCParams(loops)
    ppcs = [paper, other, paper, other]
    plants = [model.TABLE_I, model.TABLE_I, model.TABLE_I.replace(M=0.2, B_theta=6.5, K_E=1.8e-4),
              model.TABLE_I.replace(J_k=0.007, k_theta=1.3)]
    refs = [batch.References.paper(), batch.References(q_off=0.9, q_amp=0.2, q_freq=1.5),
            batch.References(tk_off=2.0, tk_amp=0.2, tk_freq=1.0, tk_step=0.0),
            batch.References.paper()]
    return ppcs, plants, refs


def _mixed_batch_thrice(limits):
    """The plants and references of `_mixed_batch` three times over (12 runs) with the
    paper's gains, run i at the voltage limit limits[i] [V]: (references, gains, plants)."""
    _, plants, refs = _mixed_batch()
    fam = batch.References.concat(refs * 3)
    ppc = PPCParams.paper(voltage_limit=limits)
    stacked = model.VSAParams(**{**{f: np.array([getattr(p, f) for p in plants * 3])
                                    for f in model.PARAM_SPECS}, 'voltage_limit': limits})
    return fam, ppc, stacked


def test_heterogeneous_batch_equals_each_run_alone():
    ppcs, plants, refs = _mixed_batch()
    fam = batch.References.concat(refs)
    x0 = batch.scenario_states(fam)
    assert np.array_equal(x0[0], X0) and not np.array_equal(x0[1], X0)
    stacked_plants = model.VSAParams(**{f: np.array([getattr(p, f) for p in plants])
                                        for f in model.PARAM_SPECS})
    # 0.12 s: the runs of the other set violate v_theta within it (56 and 67 ms), and the
    # comparison stays inside the span where the 1 kHz loops do not yet amplify rounding
    # (with the paper's gains the two paths part by more than 1e-9 from ~0.36 s on).
    res = batch.simulate(batch.stack_ppc(ppcs), stacked_plants, fam, rate_hz=1000.0,
                         duration=0.12, x0=x0, trace=TRACE)
    assert res.n == 4
    for i in range(4):
        ref = refs[i]
        rec, ctl, _ = scalar_run(ppcs[i], plants[i], 1000.0, 0.12, x0[i],
                                 reference=lambda t, r=ref: tuple(float(v) for v in r(t)))
        assert_same(rec, res, col=i)
        for loop in PPC_LOOPS:
            assert res.violations[loop][i] == ctl.violations[loop], (i, loop)
        firsts = first_violation(ctl)
        if i in (0, 2):
            # The paper's gains, neutral theta start (both plants): no violation in 0.12 s
            # (docs/findings.md#sampling-rate: at 1 kHz the first one comes at ~0.4-0.5 s).
            assert ctl.report.neutral == ('theta',) and ctl.report.widened == ()
            assert firsts == {} and res.ok[i]
        else:
            # The other set: 2 e_theta(0) <= rho_theta,inf = 2.06 (run 3: 2.0496) leaves no
            # neutral start for theta, so at x = 1.0248 / 2.3 eq (16) gives v_theta(0) =
            # -0.4 (vT + 1/vT) 13.5 ln(x / (1 - x)) = 28.1 rad/s > rho_vtheta(0) = 20: v_theta
            # widened, and it breaks within 0.1 s.
            assert ctl.report.neutral == () and ctl.report.widened == ('v_theta',)
            assert res.first(i) == ('v_theta', pytest.approx(firsts['v_theta'], abs=1e-12))
            assert 0.05 < res.first(i)[1] < 0.07 and not res.ok[i]


def test_references_match_the_profiles():
    t = np.linspace(0.0, 10.0, 1001)
    q, tk = batch.References.paper().sample(t)
    q_p, tk_p = paper_reference(t)
    np.testing.assert_allclose(q[:, 0], q_p, atol=1e-14)
    np.testing.assert_allclose(tk[:, 0], tk_p, atol=1e-14)
    fam = batch.reference_family('standard')
    assert fam.n == 48 and batch.is_paper_member(fam).tolist().count(True) == 1
    _, tk_all = fam.sample(t)
    assert tk_all.min() >= 1.6 - 1e-9 and tk_all.max() <= 2.35 + 1e-9   # inside the stops
    lo, hi = batch.feasible_theta_k_range()
    assert 1.3 < lo < 1.5 and hi == pytest.approx(2.35)


def test_early_stop_and_workers_do_not_change_the_surviving_runs():
    # 12 runs at 10 kHz, mixed plants and references: the paper's gains hold with the 24 V
    # supply (docs/findings.md#sampling-rate) and break v_theta within 20 ms with 3 V or 1 V,
    # less than the g_l sin(1) / k_theta = 3.50 V the link motor needs to hold the link at q = 1.
    limits = np.array([24.0, 3.0, 1.0] * 4)
    fam, ppc, stacked = _mixed_batch_thrice(limits)
    kw = dict(rate_hz=10000.0, duration=0.05, x0=batch.scenario_states(fam), t_converged=0.02)
    full = batch.simulate(ppc, stacked, fam, **kw)
    early = batch.simulate(ppc, stacked, fam, early_stop=True, **kw)
    par = batch.simulate(ppc, stacked, fam, workers=2, **kw)
    alive = full.ok
    np.testing.assert_array_equal(alive, limits == 24.0)
    assert all(full.first(i)[0] == 'v_theta' and full.first(i)[1] < 0.02
               for i in np.flatnonzero(~alive))
    for name in ('max_abs_e_after', 'max_abs_u_demand', 'x_final'):
        np.testing.assert_array_equal(getattr(early, name)[alive], getattr(full, name)[alive])
        np.testing.assert_array_equal(getattr(par, name), getattr(full, name))
    for loop in PPC_LOOPS:
        np.testing.assert_array_equal(early.max_ratio[loop][alive], full.max_ratio[loop][alive])
        np.testing.assert_array_equal(par.max_ratio[loop], full.max_ratio[loop])
        np.testing.assert_array_equal(early.first_violation[loop], full.first_violation[loop])
    # A stopped run stops at its first violation and reports exactly one violating step.
    dead = ~alive
    t_first = np.array([full.first(i)[1] for i in np.flatnonzero(dead)])
    np.testing.assert_array_equal(early.stopped_at[dead], t_first)
    assert np.all(np.isnan(early.stopped_at[alive]))
    assert np.all(early.violations_total[dead] >= 1)
    assert np.all(full.violations_total[dead] >= early.violations_total[dead])


def test_early_stop_with_the_integral_extension_does_not_change_the_surviving_runs():
    """The integral extension's theta_i is state beyond the activation, which a compaction
    (re-activation of the survivors at t0) would reset, so with it the batch does not compact.
    config/ppc_1khz_encoder.yaml without its velocity filter, setpoints held from rest: at
    q0 = 0.4, 0.6 rad the theta loop cannot start neutral with theta_i(t0) = 0 and v_theta
    breaks early (tests/test_bumpless.py); the runs at 1.0, 1.2, 1.4 rad hold."""
    q0 = np.array([0.4, 1.0, 0.6, 1.2, 1.4])
    refs = batch.References(q_off=q0, q_amp=0.0, tk_off=2.15, tk_step=0.0)
    x0, _ = model.gravity_equilibrium(q0, 2.15)
    ppc = dataclasses.replace(PPCParams.from_yaml(os.path.join(CONFIG, 'ppc_1khz_encoder.yaml')),
                              velocity_filter='none')
    kw = dict(rate_hz=1000.0, duration=0.5, voltage_limit=24.0, x0=x0)
    full = batch.simulate(ppc, model.TABLE_I, refs, **kw)
    early = batch.simulate(ppc, model.TABLE_I, refs, early_stop=True, **kw)
    np.testing.assert_array_equal(full.ok, q0 > 0.8)
    alive = full.ok
    np.testing.assert_array_equal(early.ok, full.ok)
    np.testing.assert_array_equal(early.x_final[alive], full.x_final[alive])
    for loop in PPC_LOOPS:
        np.testing.assert_array_equal(early.max_ratio[loop][alive], full.max_ratio[loop][alive])
    assert np.all(~np.isnan(early.stopped_at[~alive]))


def test_noise_is_seeded_and_independent_of_batching():
    fam = batch.References.concat([batch.References.paper()] * 4)
    plants, _ = batch.perturbed_plants(4, 0.2, seed=3)
    kw = dict(rate_hz=1000.0, duration=0.3, noise_std=[1e-4, 1e-3, 1e-4, 1e-3, 1e-4, 1e-3])
    ppc = PPCParams.paper(voltage_limit=24.0)
    a = batch.simulate(ppc, plants, fam, noise_seed=1, **kw)
    b = batch.simulate(ppc, plants, fam, noise_seed=1, workers=2, **kw)
    c = batch.simulate(ppc, plants, fam, noise_seed=2, **kw)
    clean = batch.simulate(ppc, plants, fam, **{k: v for k, v in kw.items() if k != 'noise_std'})
    np.testing.assert_array_equal(a.x_final, b.x_final)
    assert not np.array_equal(a.x_final, c.x_final)
    assert not np.array_equal(a.x_final, clean.x_final)
    # With noise the law's view (max_ratio) and the true error differ by at most the noise
    # over rho: |max|a| - max|b|| <= max|a - b| = max|w_q| / rho_q, and rho_q >= rho_q(0.3 s)
    # = 0.09 exp(-1.2) + 0.01 = 0.0371 rad; 5 sigma of the 1e-4 rad q noise gives 0.0135.
    diff = np.abs(a.max_true_ratio[:, 0] - a.max_ratio['q'])
    assert np.all(diff < 5e-4 / (0.09 * np.exp(-1.2) + 0.01)) and np.all(diff > 0.0)


def _assert_identical(a, b):
    """Every result of two BatchResults is the same bits (nan where nan); wall time aside."""
    for f in dataclasses.fields(a):
        if f.name == 'wall_time_s':
            continue
        va, vb = getattr(a, f.name), getattr(b, f.name)
        if isinstance(va, dict):
            assert va.keys() == vb.keys(), f.name
            for key in va:
                np.testing.assert_array_equal(va[key], vb[key], err_msg=f'{f.name}[{key}]')
        else:
            np.testing.assert_array_equal(va, vb, err_msg=f.name)


def test_results_are_the_same_bits_for_any_workers_and_shards():
    """Noise, late commands, early stops, envelope and trace: one run's draws come from its
    own streams, so 1 or 2 workers and any split of the runs give bit-identical results."""
    fam, ppc, stacked = _mixed_batch_thrice(np.array([24.0, 1000.0, 1000.0] * 4))
    spec = batch.BatchSpec(rate_hz=2000.0, duration=0.1, x0=batch.scenario_states(fam),
                           t_converged=0.05, noise_std=[1e-4, 1e-3] * 3, noise_seed=4,
                           late_commands=(0.05, 0.02, 5.0, 0.5), late_seed=9, early_stop=True,
                           envelope=('e_q_true', 'u_m'), trace=('q', 'ratio_v_theta'),
                           trace_runs=[0, 5, 11], trace_every=3)
    one = batch.simulate(ppc, stacked, fam, spec)
    assert 0 < np.sum(np.isnan(one.stopped_at)) < one.n     # some runs stopped, some ran on
    for workers, shards in ((2, None), (1, 3), (2, 5)):
        _assert_identical(one, batch.simulate(ppc, stacked, fam, spec, workers=workers,
                                              shards=shards))


def test_each_run_draws_from_its_own_stream():
    """Run i's draws are those of SeedSequence(seed).spawn(N)[i].spawn(2)[purpose], whatever
    the other runs and the block size are."""
    every = streams.RunDraws(3, range(10), streams.NOISE, 6, 'standard_normal', steps=50)
    some = streams.RunDraws(3, [7, 2], streams.NOISE, 6, 'standard_normal', steps=3)
    all_steps = np.array([every.next() for _ in range(50)])          # (50, 10, 6)
    np.testing.assert_array_equal(np.array([some.next() for _ in range(50)]),
                                  all_steps[:, [7, 2]])
    child = np.random.SeedSequence(3).spawn(10)[7].spawn(2)[streams.NOISE]
    np.testing.assert_array_equal(np.random.default_rng(child).standard_normal((50, 6)),
                                  all_steps[:, 7])
    some.keep([1])
    np.testing.assert_array_equal(some.next(), np.random.default_rng(
        np.random.SeedSequence(3).spawn(3)[2].spawn(2)[streams.NOISE]).standard_normal(
        (51, 6))[50:])


def test_perturbed_plants_leave_geometry_and_are_seeded():
    p, factors = batch.perturbed_plants(500, 0.3, seed=0)
    q, _ = batch.perturbed_plants(500, 0.3, seed=0)
    assert 'Delta' not in factors and 'n' not in factors and len(factors) == 11
    assert np.all(p.Delta == model.TABLE_I.Delta) and np.all(p.n == model.TABLE_I.n)
    for name, f in factors.items():
        assert 0.7 <= f.min() < 0.75 and 1.25 < f.max() <= 1.3, name
        np.testing.assert_array_equal(getattr(p, name), getattr(q, name))
    np.testing.assert_allclose(p.g_l, p.m * p.g * p.l_c)


def test_benchmark_function_prints_a_table(capsys):
    rows = bench.benchmark([10, 20], duration=0.05)
    out = capsys.readouterr().out
    assert len(rows) == 2 and 'ns/loop-step' in out
    assert all(r['wall_s'] > 0 for r in rows)


def test_matches_the_ros_lockstep_loop():
    """One run of the in-process ROS loop (simulator + controller nodes, lockstep) equals the
    batch with the node's own reference (the JointTrajectory the harness publishes), over
    0.7 s at 1 kHz: past the first violation (v_theta, in the window of tests/claims.py)."""
    pytest.importorskip('rclpy')
    from vsj_bringup.harness import closed_loop, paper_trajectory_msg
    from vsj_msgs_py.views import trajectory_from_msg
    from vsj_ppc_ros.reference import Trajectory

    msg = paper_trajectory_msg(2.0)
    _, _, times, pos, vel = trajectory_from_msg(msg)
    traj = Trajectory(0.0, times, pos, vel)
    seconds = PAPER_1KHZ_PAST_BREAK_S          # past the first violation
    with closed_loop(sim={'rate_hz': 1000.0}, ppc={}, reference=msg) as loop:
        run = loop.run(seconds=seconds)
    res = batch.simulate(PPCParams.paper(), model.TABLE_I, traj.sample,
                         rate_hz=1000.0, duration=seconds, trace=TRACE)
    k = res.steps
    for j, name in enumerate(STATE_LABELS):
        np.testing.assert_allclose(run.x[:k, j], res.trace[name][:, 0], rtol=1e-9, atol=1e-9,
                                   err_msg=name)
    np.testing.assert_allclose(run.u[:k], np.column_stack((res.trace['u_m'][:, 0],
                                                           res.trace['u_k'][:, 0])),
                               rtol=1e-9, atol=1e-8)
    s = run.signals
    assert res.violations['v_theta'][0] == int(np.sum(s['violated_v_theta'][:k])) > 0
    assert res.first(0)[0] == 'v_theta' and within(res.first(0)[1], PAPER_1KHZ_BREAK_S)
    assert res.first(0)[1] == pytest.approx(s['t'][int(np.argmax(s['violations_total'] > 0))])


def test_late_commands_hold_the_previous_voltages_seeded_and_independent_of_batching():
    """late_commands: a late step keeps the previous step's voltages (checked against the
    scalar law + model with the same late pattern); p = 0 is the in-time loop; the pattern
    is seeded and does not depend on workers or early stops."""
    ppc = PPCParams.from_yaml(os.path.join(CONFIG, 'ppc_1khz_exact.yaml'))
    kw = dict(rate_hz=1000.0, duration=0.3, voltage_limit=24.0)
    none = batch.simulate(ppc, model.TABLE_I, 'paper', **kw)
    zero = batch.simulate(ppc, model.TABLE_I, 'paper', late_commands=(0.0, 0.0, 1.0, 0.0), **kw)
    assert np.array_equal(none.x_final, zero.x_final)
    # One run, late with p = 0.2: rebuild the pattern from the same generator and replay.
    late = (0.2, 0.0, 1.0, 0.0)
    one = batch.simulate(ppc, model.TABLE_I, 'paper', late_commands=late, late_seed=5, **kw)
    rng = streams.run_generator(5, 0, streams.LATE)     # run 0's stream of late draws
    loop = ClosedLoop(PPC(ppc), paper_reference, 1000.0)
    x = X0
    loop.activate(x)
    u_prev = None
    for k in range(300):
        u = loop.command(x, loop.stamp(k))
        draw = rng.random(2)
        if u_prev is not None and draw[1] < 0.2:
            u = u_prev
        u_prev = u
        x = loop.advance(x, u)
    assert np.allclose(one.x_final[0], x, rtol=0.0, atol=1e-9)
    assert not np.allclose(one.x_final[0], none.x_final[0], atol=1e-6)
    # Many runs with bursts: same results with 2 workers and with early stop.
    n = 8
    args = (ppc, batch.broadcast_plant(model.TABLE_I, n), batch.References.paper().tile(n))
    kw8 = dict(kw, duration=1.0, x0=np.tile(X0, (n, 1)),
               late_commands=(0.01, 0.01, 20.0, 0.5), late_seed=3)
    a = batch.simulate(*args, **kw8)
    b = batch.simulate(*args, workers=2, **kw8)
    assert np.array_equal(a.x_final, b.x_final)
    assert len({tuple(np.round(r, 9)) for r in a.x_final}) == n      # a pattern per run
