"""Random references over an envelope (vsj_studies.random_refs) and the joint Monte Carlo
(vsj_studies.envelope_mc) on small batches."""
import math

import numpy as np
import pytest

from vsj_ppc_ros.envelope import Envelope
from vsj_sim_ros import model
from vsj_studies import envelope_mc as em
from vsj_studies.delays import DelayModel
from vsj_studies.random_refs import (PAPER_START, SHAPES, TRAINING_SEED, VERIFICATION_SEED,
                                     random_references)


@pytest.fixture(scope='module')
def refs():
    return random_references(60, VERIFICATION_SEED)


def test_every_member_is_inside_the_envelope_on_the_interpolant_the_controller_follows(refs):
    env = Envelope()
    for i in range(refs.n):
        t, pos, vel = refs.points(i)
        assert env.check_points(t, pos, vel) == [], refs.describe(i)


def test_a_narrower_envelope_is_honoured_too():
    env = Envelope(q_range=(0.8, 1.2), dq_max=0.2, ddtheta_k_max=2.0)
    r = random_references(20, 5, env)
    for i in range(r.n):
        assert env.check_points(*r.points(i)) == [], r.describe(i)


def test_members_at_the_edge_touch_their_binding_bound(refs):
    """fill is the share of the bound that binds first: the largest of the six ratios of a
    member (value / bound) equals its fill to the 2-ms grid's resolution: a maximum between
    grid points is higher by O((h/T)^2), up to ~3e-4 for the shortest smoothstep (T = 0.2 s)
    and (w h)^2 / 8 = 3.2e-5 for the fastest sinusoid (w = 8 rad/s)."""
    env = Envelope()
    t = np.arange(10001) * 1e-3
    d = refs.derivatives(t)
    for i in range(refs.n):
        ratios = []
        for c, (rng, vmax, amax) in enumerate(((env.q_range, env.dq_max, env.ddq_max),
                                               (env.theta_k_range, env.dtheta_k_max,
                                                env.ddtheta_k_max))):
            if refs.scale[i, c] == 0.0:
                continue
            c0 = refs.start[i, c]
            dev = d[0, :, i, c] - c0
            up, down = dev.max(), -dev.min()
            ratios += [up / (rng[1] - c0) if up > 0 else 0.0,
                       down / (c0 - rng[0]) if down > 0 else 0.0,
                       np.abs(d[1, :, i, c]).max() / vmax, np.abs(d[2, :, i, c]).max() / amax]
        if ratios:
            assert max(ratios) == pytest.approx(refs.fill[i], rel=1e-3)


def test_derivatives_are_those_of_the_values(refs):
    t = np.linspace(0.0, 10.0, 2001)
    h = 1e-5
    d = refs.derivatives(t)
    dp, dm = refs.derivatives(t + h, 0)[0], refs.derivatives(t - h, 0)[0]
    np.testing.assert_allclose(d[1], (dp - dm) / (2 * h), atol=1e-6)
    vp, vm = refs.derivatives(t + h, 1)[1], refs.derivatives(t - h, 1)[1]
    np.testing.assert_allclose(d[2], (vp - vm) / (2 * h), atol=1e-4)


def test_a_member_does_not_depend_on_how_many_are_drawn_and_seeds_differ(refs):
    small = random_references(7, VERIFICATION_SEED)
    np.testing.assert_array_equal(small.table([0.0, 1.5, 9.9]), refs.subset(np.arange(7)).table(
        [0.0, 1.5, 9.9]))
    train = random_references(7, TRAINING_SEED)
    assert not np.allclose(train.start, small.start) or not np.allclose(train.scale,
                                                                        small.scale)


def test_table_is_the_callable_sampled(refs):
    t = np.array([0.0, 0.001, 3.3, 10.0])
    tab = refs.table(t)
    for k, tk in enumerate(t):
        q, th = refs(tk)
        np.testing.assert_array_equal(tab[:, k, 0], q)
        np.testing.assert_array_equal(tab[:, k, 1], th)


def test_the_draws_cover_the_shapes_and_starts():
    r = random_references(200, VERIFICATION_SEED)
    assert set(np.unique(r.shape)) == set(range(len(SHAPES)))
    at_paper = np.all(r.start == PAPER_START, axis=1)
    assert 0.35 < at_paper.mean() < 0.65
    env = Envelope()
    assert np.any(r.start[:, 0] > env.q_range[1] - 0.25 * (env.q_range[1] - env.q_range[0]))
    edge = r.fill >= 0.9
    assert 0.2 < edge.mean() < 0.45
    q0, _ = r(0.0)
    np.testing.assert_array_equal(q0, r.start[:, 0])


def test_initial_states_are_at_rest_at_the_gravity_equilibrium(refs):
    x = refs.initial_states()
    assert np.all(x[:, [1, 3, 5]] == 0.0)
    # (6) at rest: tau_E = m g l_c sin q
    p = model.TABLE_I
    sigma = model.stiffness(x[:, 4], p.K_E, p.Delta, p.n)
    np.testing.assert_allclose(sigma * (x[:, 2] - x[:, 0]), p.g_l * np.sin(x[:, 0]), rtol=1e-12)


def test_wilson_interval_against_the_textbook_values():
    lo, hi = em.wilson(95, 100)
    assert lo == pytest.approx(0.8882, abs=1e-4) and hi == pytest.approx(0.9784, abs=1e-4)
    assert em.wilson(0, 10)[0] == 0.0 and em.wilson(10, 10)[1] == 1.0


def test_joint_monte_carlo_runs_every_corner_and_the_paper_check():
    """Small and short: the machinery (corners, delays, sensing), not the verdict."""
    from vsj_ppc_ros.law import PPCParams
    rng = np.random.default_rng(0)
    mdl = DelayModel([rng.uniform(2e-4, 1.5e-3, 3000)], 1000.0, block_s=0.5)
    ppc = PPCParams.from_yaml('config/ppc_1khz_encoder.yaml')
    out = em.run(ppc, 8, duration=0.3, model=mdl, workers=1)
    assert set(out) == set(em.CORNERS)
    assert sum(res.n for res, _, _ in out.values()) == 8
    for (delay, _), (res, ids, const) in out.items():
        assert (const is None) == (delay == 'model')
        if const is not None:
            assert np.all((const >= 0.0) & (const <= 2.5e-3))
        assert np.all(np.isfinite(res.worst_output_ratio))
    total = em.merged_summary(out)
    assert total['runs'] == 8 and 0.0 <= total['fraction_held'] <= 1.0
    paper = em.paper_check(ppc, runs=2, model=mdl, duration=0.3)
    assert set(paper) == set(em.CORNERS) and all(r.n == 2 for r in paper.values())
    assert not math.isnan(em.summarize(paper[('constant', 'exact')])['fraction_held'])


def test_shipped_delay_model_is_the_recorded_one():
    mdl = em.shipped_delay_model()
    assert mdl.rate_hz == 1000.0 and len(mdl.sequences) >= 2
    st = mdl.stats()
    # composed real-time answers: most within a period, a tail of late and lost ones
    assert 2e2 < st['p50_us'] < 1e3 and st['p99_us'] < 1e4 and 0.0 < st['lost_fraction'] < 0.05


def test_cli_writes_its_report_and_says_whether_the_target_is_met(tmp_path, capsys):
    out = tmp_path / 'mc'
    rc = em.main(['--config', 'config/ppc_1khz_encoder.yaml', '--n', '8', '--duration', '0.3',
                  '--paper-runs', '1', '--workers', '1', '--no-progress', '--out', str(out),
                  '--envelope', 'dq_max=0.3', 'q_range=0.8,1.2'])
    text = capsys.readouterr().out
    assert rc in (0, 1) and ('meets' in text) == (rc == 0)
    import json
    doc = json.loads((out / 'envelope_mc.json').read_text())
    assert doc['envelope']['reference_envelope.dq_max'] == 0.3
    assert doc['envelope']['reference_envelope.q_range'] == [0.8, 1.2]
    assert doc['all']['runs'] == 8 and set(doc['paper']) == {f'{d}/{s}' for d, s in em.CORNERS}
    assert (out / 'envelope_mc.png').read_bytes().startswith(b'\x89PNG')


def test_the_envelope_set_holds_the_envelope_far_better_than_the_real_time_set():
    """The joint Monte Carlo's claim for config/ppc_1khz_envelope.yaml against
    config/ppc_1khz.yaml (docs/studies.md "Toward a deployable set": 75.0 % and 9.4 % of
    2,000 runs). On 200 runs a share's binomial spread is at most 3.5 %: the bounds below
    are 4.5 spreads from the measured shares, the same runs for both sets."""
    from vsj_ppc_ros.law import PPCParams
    shares = {}
    for name in ('ppc_1khz_envelope', 'ppc_1khz'):
        ppc = PPCParams.from_yaml(f'config/{name}.yaml')
        with_engine = em.batch.using_engine('kernel')
        with with_engine:
            out = em.run(ppc, 200, workers=2)
        shares[name] = em.merged_summary(out)['fraction_held']
    assert shares['ppc_1khz_envelope'] >= 0.6, shares
    assert shares['ppc_1khz'] <= 0.25, shares


def test_paper_start_is_the_pose_given_and_must_lie_inside_the_ranges():
    """paper_start moves the 'paper pose' (the arm's joint 2 starts at 0.5 rad); a pose on or
    outside a range is refused naming it (a member there could not move into the range)."""
    env = Envelope().scaled(q_range=(0.2, 1.0))
    r = random_references(8, seed=TRAINING_SEED, envelope=env, start_mode='paper',
                          paper_start=(0.5, 2.15))
    assert np.all(r.start == (0.5, 2.15))
    q = np.array([r(t)[0] for t in np.linspace(0.0, 10.0, 501)])      # (501, 8)
    assert q.min() >= 0.2 - 1e-9 and q.max() <= 1.0 + 1e-9
    with pytest.raises(ValueError, match=r'paper_start q = 1.0 rad is not inside'):
        random_references(2, envelope=env)
