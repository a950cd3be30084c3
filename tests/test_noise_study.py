"""`vsj-noise-study`: sensor settings x velocity filters x configs, and the delay margin."""
import json
import math
import os

import numpy as np

from cliutil import assert_written
from vsj_studies import noise_study

CONFIG = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), 'config')


def test_sensor_settings_are_the_issue_s_list():
    f = noise_study.sensor_fields('enc14 diff')
    assert f['velocity_source'] == 'difference'
    np.testing.assert_allclose(f['encoder_resolution'], [2 * math.pi / 16384] * 3)
    assert np.array_equal(noise_study.sensor_fields('noise 1e-5')['noise_std'],
                          [1e-5, 1e-4, 1e-5, 1e-4, 1e-5, 1e-4])
    assert noise_study.sensor_fields('ideal') == {'velocity_source': 'model'}


def test_cli_tables_and_files(tmp_path, capsys):
    out = tmp_path / 'ns'
    rc = noise_study.main(['--configs', os.path.join(CONFIG, 'ppc_paper.yaml'), '--rate', '2000',
                           '--duration', '0.1', '--sensors', 'ideal,enc14 diff',
                           '--delays', '0,0.25e-3', '--out', str(out)])
    assert rc == 0
    doc = json.loads((out / 'noise_study.json').read_text())
    ideal, noisy = doc['rows']
    # The paper's gains at 2 kHz / 24 V hold the paper scenario
    # (docs/findings.md#sampling-rate); a 14-bit
    # encoder (3.8e-4 rad) with differenced velocities breaks v_theta within milliseconds.
    assert ideal['paper_held'] and ideal['family_n'] == 48
    assert not noisy['paper_held'] and noisy['family_held'] == 0
    assert noisy['paper_first_violation'][0] == 'v_theta'
    assert noisy['paper_first_violation'][1] < 0.01
    (delay,) = doc['delays']
    assert delay['delays_s'] == [0.0, 0.00025] and delay['held'][0]
    assert (out / 'noise_study.png').stat().st_size > 5000
    printed = capsys.readouterr()
    text = printed.out
    assert '| ppc_paper.yaml | none | held, ' in text and 'largest constant command delay' in text
    assert_written(printed.err, [out / 'noise_study.png'],
                   [out / 'noise_study.json', out / 'noise_study.md'])
