"""vsj-delay-study on made-up recordings: what it reads from a recording, and that a replay
of zero delays is the lockstep run (the paper's gains at 1 kHz break v_theta near 0.43 s)."""
import numpy as np

from claims import PAPER_1KHZ_BREAK_S, within

from vsj_msgs_py.contract import PPC_LOOPS, PPC_SIGNAL_LABELS
from vsj_ppc_ros.law import PPCParams
from vsj_sim_ros import model
from vsj_studies import batch, delay_study


def _recording(path, steps, delay, violated_at=None):
    labels = list(PPC_SIGNAL_LABELS)
    sig = np.zeros((steps, len(labels)))
    sig[:, labels.index('t')] = np.arange(steps) * 1e-3
    if violated_at is not None:
        sig[int(violated_at * 1e3):, labels.index('violated_v_theta')] = 1.0
    np.savez_compressed(path, answer_delay=np.full(steps, delay), rate_hz=1000.0,
                        signals=sig, labels=np.array(labels))
    return str(path)


def test_observed_reads_first_violations_and_rates(tmp_path):
    path = _recording(tmp_path / 'composed_0.npz', 600, 0.0, violated_at=0.45)
    obs = delay_study.observed(path)
    assert obs['first']['v_theta'] == 0.45 and obs['any_first'] == (0.45, 'v_theta')
    assert obs['outputs_first'] is None
    assert obs['per_minute'] == 150 / 0.01                 # 150 steps in 0.6 s
    assert set(obs['first']) == set(PPC_LOOPS)


def test_a_replay_of_zero_delays_is_the_lockstep_run(tmp_path):
    paths = [_recording(tmp_path / 'composed_0.npz', 600, 0.0, violated_at=0.45),
             _recording(tmp_path / 'two-process_0.npz', 600, 0.0, violated_at=0.45)]
    lock = batch.simulate(PPCParams.paper(), model.TABLE_I, 'paper', rate_hz=1000.0,
                          duration=0.6)
    res = delay_study.study(paths, PPCParams.paper(), draws=2)
    loop, tau = lock.first(0)
    assert loop == 'v_theta' and within(tau, PAPER_1KHZ_BREAK_S)   # the paper's gains, 1 kHz
    for row in res['rows']:
        assert row['replayed_first'] == (tau, 'v_theta')
        assert row['model_hold_all_share'] == 0.0 and row['model_median_first_s'] == tau
    assert res['model']['p50_us'] == 0.0 and res['model']['lost_fraction'] == 0.0
    assert '| composed_0.npz | v_theta @ 0.450 s | v_theta @' in delay_study.table(res)


def test_run_time_places_each_rearm_after_the_previous_segment():
    tau = np.r_[np.arange(5) * 1e-3, np.arange(3) * 1e-3]          # re-armed after step 4
    t, rearms = delay_study.run_time(tau)
    assert rearms == 1
    np.testing.assert_allclose(t, np.arange(8) * 1e-3, atol=1e-15)
    # Several re-arms, the later ones within a step of each other: one step per row.
    tau = np.r_[np.arange(3), np.arange(2), [0.0], np.arange(4)] * 1e-3
    t, rearms = delay_study.run_time(tau)
    assert rearms == 3
    np.testing.assert_allclose(t, np.arange(10) * 1e-3, atol=1e-15)
