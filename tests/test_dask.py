"""Batch shards on a Dask distributed cluster (a LocalCluster of 2 worker processes here)
give the same bits as the local run: one random stream per run, whatever runs where, on
either engine."""
import dataclasses

import numpy as np
import pytest

from vsj_ppc_ros.law import PPCParams
from vsj_sim_ros import model
from vsj_studies import batch

distributed = pytest.importorskip('dask.distributed')


@pytest.mark.parametrize('engine', ['numpy', 'kernel'])
def test_local_cluster_equals_the_local_run(engine):
    plants, _ = batch.perturbed_plants(12, 0.2, seed=3)
    kw = dict(rate_hz=2000.0, duration=0.2, noise_std=[1e-6, 1e-5] * 3, noise_seed=5,
              early_stop=True, engine=engine)
    local = batch.simulate(PPCParams.paper(), plants, 'paper', **kw)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  host='127.0.0.1', dashboard_address=None) as cluster:
        with distributed.Client(cluster) as client:
            assert len(client.scheduler_info()['workers']) == 2
            remote = batch.simulate(PPCParams.paper(), plants, 'paper', backend='dask',
                                    scheduler=cluster.scheduler_address, shards=5, **kw)
    for f in dataclasses.fields(local):
        if f.name == 'wall_time_s':
            continue
        a, b = getattr(local, f.name), getattr(remote, f.name)
        if isinstance(a, dict):
            for k in a:
                np.testing.assert_array_equal(a[k], b[k], err_msg=f'{f.name}[{k}]')
        elif isinstance(a, np.ndarray):
            np.testing.assert_array_equal(a, b, err_msg=f.name)
        else:
            assert a == b or (a != a and b != b), f.name


def test_unknown_backend_is_refused():
    with pytest.raises(ValueError, match='backend'):
        batch.simulate(PPCParams.paper(), model.TABLE_I, 'paper', duration=0.01,
                       backend='ray')
