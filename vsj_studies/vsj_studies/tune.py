"""`vsj-tune`: gains and intermediate funnels of the PPC for a control rate under +-24 V.

    vsj-tune --rate 1000 --voltage-limit 24 --out config/ppc_1khz.yaml

Writes the params file --out, beside it FILE_score.png (best score per generation over the
stages; `plot_scores`), with --report the JSON report, and names them on stderr.

What is searched (24 numbers, log-scaled): kappa and a of all six loops, and rho_0, rho_inf,
l of the four intermediate loops (v_q, theta, v_theta, v_k). The output funnels q and
theta_k stay exactly Table II (rho_0 0.1, rho_inf 0.01, l 4, M 1): they are the
specification. M of every loop stays as in Table II (theta: M = 0) unless `--search-M`
names loops whose M is then searched in [0, 1] too.

Specification a candidate must meet, at the given rate under the voltage limit, in the
batch simulator (vsj_studies.batch: the node's law and model code), for 10 s:
  * no funnel violation in any of the six loops;
  * max |e|/rho <= 0.8 for both outputs (margin);
  * for every (reference, plant) pair of the training set, then of a verification set:
    the reference family of docs/findings.md#gains-and-references (`batch.reference_family`) times plants with
    every Table I parameter except Delta, n perturbed uniformly by +-spread (>= 0.2).

Every candidate is activated as the node activates it, with the law's default funnel_init
(law.PPCParams: 'neutral') and the start file's per-loop widen_margin (`--start`; else the
law's default 0.1); neither is searched.

Search: scipy.optimize.differential_evolution (best1bin, deferred updating) with a
vectorized objective: one generation = one batch simulation of (population x scenarios)
closed loops with early stop (a run stops at its first violation, so bad candidates cost
little). The paper's gains are in the initial population. Score of a run: 2 + (1 - t_v/T)
if a loop is violated at t_v, else max(out/0.8, inter/0.95) (out: worst output |e|/rho,
inter: worst intermediate |e|/rho), so <= 1 meets the spec with margin (survival times are
compared on a log scale from 1 ms, since most bad candidates break in the first 100 ms); a
candidate's score is the max over its scenarios if all pass, else 1 + their mean. After a search, the best candidate is
verified on the full family x fresh plants; failing pairs are added to the training set and
the search continues from its last population (at most --rounds rounds).
"""
import argparse
import json
import math
import os
import sys
import time

import numpy as np
from scipy.optimize import differential_evolution

from vsj_studies import batch, streams
from vsj_studies.delays import DelayModel
from vsj_studies.report import (add_backend_arguments, add_progress_argument, new_figure,
                                print_written, progress_bar, save_figure)
from vsj_studies.montecarlo import noise_vector
from vsj_studies.random_refs import TRAINING_SEED, random_references
from vsj_studies.scenarios import start_states
from vsj_msgs_py.contract import PPC_LOOPS, VOLTAGE_LIMIT
from vsj_ppc_ros import schema
from vsj_ppc_ros.envelope import Envelope
from vsj_ppc_ros.law import PPCParams
from vsj_studies.tune_space import (INTEGRAL_BOUNDS, INTERMEDIATE, OUTPUT_LOOPS,
                                    SENSING_POLICIES, Space,
                                    bandwidth_start, space_bounds)

__all__ = ['tune', 'main', 'evaluate', 'Scenarios', 'Space', 'space_bounds',
           'bandwidth_start', 'training_set', 'verification_set', 'corner_plant',
           'run_scores', 'candidate_score', 'header_text', 'plot_scores', 'score_figure_path',
           'OUTPUT_LOOPS', 'INTERMEDIATE', 'FAMILIES', 'CORNERS', 'CHAINS', 'INTEGRAL_BOUNDS',
           'conditions_from_args']

FAMILIES = ('paper', 'small', 'standard', 'mixed-small', 'mixed-standard', 'envelope')
# 'envelope' (`training_set`): references of random_refs in training and in the tuner's
# verification.
ENVELOPE_REFS = (12, 40)
RATIO_OUT = 0.8          # spec: max |e|/rho of both outputs
RATIO_INTER = 0.95       # soft margin of the intermediate loops in the score


T_MIN = 1e-3     # [s] survival times are compared on a log scale from here


def run_scores(res, duration, loops=PPC_LOOPS):
    """Score per run (see the module docstring) from a BatchResult, judged on `loops`."""
    t_first = np.full(res.n, np.inf)
    violated = res.diverged.copy()
    for k in loops:
        t_first = np.fmin(t_first, np.where(np.isnan(res.first_violation[k]), np.inf,
                                            res.first_violation[k]))
        violated |= res.violations[k] > 0
    t_first = np.where(np.isfinite(t_first), t_first, np.nan_to_num(res.stopped_at, nan=0.0))
    survived = np.log(np.maximum(t_first, T_MIN) / T_MIN) / math.log(duration / T_MIN)
    fail = 2.0 + (1.0 - np.clip(survived, 0.0, 1.0))
    outs = [k for k in loops if k in OUTPUT_LOOPS]
    inters = [k for k in loops if k not in OUTPUT_LOOPS]
    out = np.max([res.max_ratio[k] for k in outs], axis=0) if outs else np.zeros(res.n)
    inter = np.max([res.max_ratio[k] for k in inters], axis=0) if inters else np.zeros(res.n)
    ok = np.maximum(out / RATIO_OUT, inter / RATIO_INTER)
    return np.where(violated, fail, ok)


class Scenarios:
    """Training/verification set: reference family members x plants, as run arrays."""

    def __init__(self, refs, plants, n_plants):
        self.refs, self.plants, self.x0 = batch.cross(refs, plants, n_plants)
        self.n = self.refs.n

    @classmethod
    def from_lists(cls, ref_list, plant_list):
        refs = type(ref_list[0]).concat(ref_list)
        plants = batch.model.VSAParams(**{
            f: np.array([float(np.asarray(getattr(p, f)).reshape(-1)[0]) for p in plant_list])
            for f in batch.model.PARAM_SPECS})
        obj = cls.__new__(cls)
        obj.refs = refs
        obj.plants = plants
        obj.x0 = start_states(refs, plants)
        obj.n = refs.n
        return obj

    @classmethod
    def union(cls, *sets):
        """The runs of every set, in order."""
        refs, plants = [], []
        for sc in sets:
            for i in range(sc.n):
                r, p = sc.pair(i)
                refs.append(r)
                plants.append(p)
        return cls.from_lists(refs, plants)

    def pair(self, i):
        return (self.refs.subset([i]), batch.subset_plant(self.plants, [i]))


def evaluate(ppc, scen, rate_hz, duration, voltage_limit, workers=1, early_stop=True,
             desc=None, progress=False, loops=PPC_LOOPS, noise_seed=0, command_delay=None,
             corners=None, **conditions):
    """Simulate candidates ppc (fields float or (P,)) on every scenario.

    conditions: what the runs meet besides plant and reference, as `BatchSpec` fields
    (noise_std, late_commands, encoder_resolution, velocity_source); command_delay as
    BatchSpec's, an (S,) array (one constant per scenario) or a DelayModel (one draw per
    scenario), the same for every candidate. corners: a list of functions m -> (BatchSpec
    fields, _) (`envelope_mc.corner_fields` with all but m bound): every scenario is run
    under each, in turn, on top of `conditions`.
    Returns (BatchResult over P*S runs, candidate-major, scores (P, S)) judged on `loops`;
    with early_stop a run stops at its first violation of one of `loops`. With C corners:
    scores (P, C*S), corner-major, and the result of the runs corner after corner (for one
    candidate, run i is scenario i mod S)."""
    if corners:
        parts = [evaluate(ppc, scen, rate_hz, duration, voltage_limit, workers, early_stop,
                          desc, progress, loops, noise_seed,
                          **{**conditions, **corner(scen.n)[0]}) for corner in corners]
        total = sum(r.n for r, _ in parts)
        return (batch.merge([r for r, _ in parts], np.arange(total)),
                np.concatenate([sc for _, sc in parts], axis=1))
    p_count = max(np.size(getattr(lp, f)) for lp in ppc.loops.values()
                  for f in ('rho_0', 'rho_inf', 'l', 'M', 'a', 'kappa'))
    s = scen.n
    if np.ndim(command_delay) == 1:
        command_delay = np.tile(command_delay, p_count)        # per scenario, every candidate
    if isinstance(command_delay, DelayModel):
        # Common random numbers: every candidate meets the same delays on a scenario.
        steps = int(round(duration * rate_hz))
        command_delay = np.array([command_delay.draw(streams.run_generator(
            noise_seed, j, streams.DELAY), steps) for j in range(s)])
    if np.ndim(command_delay) == 2:
        command_delay = np.tile(command_delay, (p_count, 1))
    ppc_runs = batch.tile_ppc(ppc, s)
    refs = scen.refs.repeat(p_count)
    plant = batch.subset_plant(scen.plants, np.tile(np.arange(s), p_count))
    x0 = np.tile(scen.x0, (p_count, 1))
    res = batch.simulate(ppc_runs, plant, refs, rate_hz=rate_hz, duration=duration, x0=x0,
                         voltage_limit=voltage_limit, early_stop=early_stop, workers=workers,
                         desc=desc, progress=progress, stop_loops=loops,
                         noise_seed=noise_seed, late_seed=noise_seed,
                         command_delay=command_delay, **conditions)
    return res, run_scores(res, duration, loops).reshape(p_count, s)


def candidate_score(scores):
    """max over scenarios when every scenario passes (<= 1: spec met with margin), else
    1 + the mean (so that surviving longer on more scenarios is progress)."""
    worst = scores.max(axis=1)
    return np.where(worst <= 1.0, worst, 1.0 + scores.mean(axis=1))


CORNERS = {
    # The inner loops' discrete stability margin shrinks with the motor's gain/inertia
    # ratio k/J and its damping B (K_stab ~ B (1 + alpha) / (k (1 - alpha))); the link
    # loops get faster with the stiffness K_E and a lighter link M. 'fast' takes every one
    # of these to the unfavourable end of +-spread, 'slow' to the other end.
    'fast': {'J_theta': -1, 'J_k': -1, 'k_theta': +1, 'k_k': +1, 'B_theta': -1, 'B_k': -1,
             'K_E': +1, 'M': -1},
    'slow': {'J_theta': +1, 'J_k': +1, 'k_theta': -1, 'k_k': -1, 'B_theta': +1, 'B_k': +1,
             'K_E': -1, 'M': +1},
}


def corner_plant(name, spread, base=None):
    base = batch.model.TABLE_I if base is None else base
    return base.replace(**{k: getattr(base, k) * (1.0 + sign * spread)
                           for k, sign in CORNERS[name].items()})


def training_set(spread, n_plants, seed, kind='small', corners=False, role='train'):
    """Family `kind` x (nominal plant, the two corner plants if `corners`, n_plants random
    plants at +-spread).

    kind 'mixed-small' / 'mixed-standard': the union of the paper's reference x those
    plants (the Monte Carlo of the issue's spec) and the family 'small' / 'standard' x
    the nominal (and corner) plants only, so that plant and reference robustness are
    asked for at the cost of (plants + family) runs instead of (plants x family).

    kind 'envelope': ENVELOPE_REFS references of random_refs over the default envelope,
    seed TRAINING_SEED (role 'train') or TRAINING_SEED + 1 (role 'verify'): never its
    VERIFICATION_SEED, on which the joint Monte Carlo (vsj-envelope-mc) verifies."""
    if kind == 'envelope':
        verify = role == 'verify'
        refs = random_references(ENVELOPE_REFS[int(verify)], TRAINING_SEED + int(verify))
        return _with_plants(refs, spread, n_plants, seed, corners)
    if kind.startswith('mixed-'):
        fam = training_set(spread, 0, seed, kind.split('-', 1)[1], corners)
        mc = training_set(spread, n_plants, seed, 'paper', corners)
        return Scenarios.union(mc, fam)
    return _with_plants(batch.reference_family(kind), spread, n_plants, seed, corners)


def _with_plants(refs, spread, n_plants, seed, corners):
    """Scenarios of refs x (nominal plant, corners if asked, n_plants random plants)."""
    plants, _ = batch.perturbed_plants(n_plants, spread, seed)
    fixed = [batch.model.TABLE_I] + ([corner_plant(c, spread) for c in CORNERS]
                                     if corners else [])
    plants = batch.model.VSAParams(**{
        f: np.concatenate(([float(getattr(p, f)) for p in fixed],
                           np.broadcast_to(getattr(plants, f), (n_plants,))))
        for f in batch.model.PARAM_SPECS})
    return Scenarios(refs, plants, n_plants + len(fixed))


def verification_set(spread, n_plants, seed, kind='standard'):
    """Family `kind` x (nominal plant + n_plants fresh random plants at +-spread)."""
    return training_set(spread, n_plants, seed + 1000, kind, corners=False, role='verify')


def _population(space, start, size, scale, seed):
    """Latin hypercube of `size` points in a box of half-width scale/2 around `start`."""
    from scipy.stats import qmc
    pts = qmc.LatinHypercube(d=space.n, seed=seed).random(size)
    pop = np.clip(start + (pts - 0.5) * scale, 0.0, 1.0)
    pop[0] = start
    return pop


CHAINS = {'stiffness': ('theta_k', 'v_k'), 'link': ('q', 'v_q', 'theta', 'v_theta'),
          'all': PPC_LOOPS}


def _de(space, scen, rate_hz, duration, voltage_limit, workers, init, maxiter, seed,
        target, desc, loops=PPC_LOOPS, base=None, patience=20, on_best=None, conditions=None,
        progress=True, trace=None):
    """One differential evolution run over the dimensions of `loops` (the others fixed at
    `base`), from population `init` (rows: points in those dimensions); scores judged on
    `loops`. Stops at `target`, after `maxiter` generations, or when the best score has not
    improved by 1e-3 in `patience` generations. `on_best(z_full, score)` is called when the
    best improves. `conditions`: `evaluate`'s. `progress`: one progress line (generations,
    best score) on stderr;
    `trace`: a list that gets the best score after every generation. Returns (best full z,
    final population in those dims, best score, nit)."""
    dims = np.array([i for i, d in enumerate(space.dims) if d[0] in loops])
    base = np.zeros(space.n) if base is None else np.asarray(base, dtype=float)
    bar = progress_bar(maxiter, desc, 'gen', progress)
    state = {'best': math.inf, 'z': None, 'gen': 0, 'improved_at': 0, 'mark': math.inf}

    def full(zs):
        z = np.repeat(base[:, None], zs.shape[1], axis=1)
        z[dims] = zs
        return z

    def objective(zs):
        zs = np.atleast_2d(zs)
        if zs.shape[0] != len(dims):
            zs = zs.T
        _, sc = evaluate(space.params(full(zs), voltage_limit), scen, rate_hz, duration,
                         voltage_limit, workers, loops=loops, **(conditions or {}))
        f = candidate_score(sc)
        i = int(np.argmin(f))
        if f[i] < state['best']:
            state['best'] = float(f[i])
            state['z'] = full(zs[:, i:i + 1])[:, 0]
            if on_best is not None:
                on_best(state['z'], state['best'])
        return f

    def callback(intermediate_result):
        state['gen'] += 1
        if trace is not None:
            trace.append(state['best'])
        if state['best'] < state['mark'] - 1e-3:
            state['mark'] = state['best']
            state['improved_at'] = state['gen']
        bar.update(1)
        bar.set_postfix(best=f'{state["best"]:.3f}', scenarios=scen.n)
        return (state['best'] <= target
                or state['gen'] - state['improved_at'] >= patience)

    init = np.asarray(init)[:, dims] if np.shape(init)[1] == space.n else np.asarray(init)
    res = differential_evolution(
        objective, [(0.0, 1.0)] * len(dims), popsize=max(1, len(init) // len(dims)),
        maxiter=maxiter, tol=0.0, atol=0.0, mutation=(0.5, 1.0), recombination=0.7,
        polish=False, updating='deferred', vectorized=True, rng=seed, init=init,
        callback=callback)
    bar.close()
    if state['z'] is not None and state['best'] < float(res.fun):
        return state['z'], res.population, state['best'], int(res.nit)
    return full(res.x[:, None])[:, 0], res.population, float(res.fun), int(res.nit)


def _embed(space, pop, loops, base):
    """Population rows in the `loops` dimensions -> full-dimension rows around `base`."""
    dims = [i for i, d in enumerate(space.dims) if d[0] in loops]
    out = np.repeat(np.asarray(base, float)[None, :], len(pop), axis=0)
    out[:, dims] = pop
    return out


def tune(rate_hz, voltage_limit=VOLTAGE_LIMIT, duration=10.0, spread=0.2, train_plants=4,
         verify_plants=6, popsize=60, maxiter=80, rounds=3, seed=0, workers=1, search_m=(),
         x0=None, log=print, verify_kind='standard', train_kind='small', init_scale=0.3,
         checkpoint=None, stages='1234', patience=20, corners=False, conditions=None,
         widen_margin=None, policies=None, search_integral=False, progress=True):
    """The search of the module docstring. Returns a dict with the best params and reports
    (`history`: one record per stage or round, with its `best_per_generation` scores).

    Curriculum (each stage a differential evolution from the previous stage's result):
      1. all 24 numbers on the paper's reference, nominal plant (one run per candidate),
         from `x0` (default `bandwidth_start`);
      2. the link chain (q gains; v_q, theta, v_theta funnels and gains: 17 numbers) on the
         training family x plants, judged on the link loops only (the two chains are
         coupled only through sigma(theta_k) and tau_R);
      3. the stiffness chain (kappa, a of theta_k; v_k funnel and gains: 7 numbers), judged
         on the stiffness loops;
      4. all 24 numbers together, from a population around the result;
      then verification on the verification family x fresh plants; failing pairs are added
      to the training set and stage 4 repeats (at most `rounds` times).

    widen_margin: {loop: value} kept in every candidate (`Space`), e.g. the start file's.
    policies: PPCParams policies kept in every candidate (e.g. velocity_filter,
    theta_r_integral); search_integral: search theta_r_integral too (`Space`).
    conditions: sensors and command timing of every run (`evaluate`).
    progress: one progress line per stage on stderr.
    """
    conditions = dict(conditions or {})
    space = Space(search_m, rate_hz=rate_hz, widen_margin=widen_margin, policies=policies,
                  search_integral=search_integral)
    start = space.encode(bandwidth_start(rate_hz) if x0 is None else x0)
    pop = _population(space, start, popsize, init_scale, seed)
    paper = Scenarios.from_lists([batch.References.paper()], [batch.model.TABLE_I])
    train = training_set(spread, train_plants, seed, train_kind, corners)
    verify = verification_set(spread, verify_plants, seed, verify_kind)
    history = []
    trace = []                  # best score after each generation of the running stage
    t_start = time.perf_counter()

    def save(z_now, stage, score=None):
        if checkpoint:
            with open(checkpoint, 'w', encoding='utf-8') as fh:
                json.dump(batch.json_safe({'z': z_now, 'stage': stage, 'score': score,
                                           'history': history,
                                           'params': space.params(z_now, voltage_limit)
                                           .to_flat_dict()}), fh, indent=1)

    def record(stage, score, nit, **extra):
        history.append(batch.json_safe({'stage': stage, 'score': score, 'generations': nit,
                                        'elapsed_s': time.perf_counter() - t_start, **extra,
                                        'best_per_generation': list(trace)}))
        trace.clear()
        log(json.dumps({k: v for k, v in history[-1].items() if k != 'best_per_generation'}))
        save(z, stage, score)

    z = start
    if '1' in stages:
        z, _, f, nit = _de(space, paper, rate_hz, duration, voltage_limit, workers, pop,
                           maxiter, seed, 0.8, f'DE {rate_hz:g} Hz 1/4 paper reference',
                           patience=patience, on_best=lambda zb, fb: save(zb, 'running 1', fb),
                           conditions=conditions, progress=progress, trace=trace)
        record('1 paper reference, nominal plant, all loops', f, nit)
    for k, (name, loops) in enumerate((('link', CHAINS['link']),
                                       ('stiffness', CHAINS['stiffness']))):
        if str(2 + k) not in stages:
            continue
        n_dim = sum(1 for d in space.dims if d[0] in loops)
        sub = _population(space, z, max(10 * n_dim // 3, 20), init_scale, seed + 1 + k)
        z, _, f, nit = _de(space, train, rate_hz, duration, voltage_limit, workers, sub,
                           maxiter, seed + 1 + k, 0.85, f'DE {rate_hz:g} Hz {2 + k}/4 {name} '
                           f'chain', loops=loops, base=z, patience=patience,
                           on_best=lambda zb, fb: save(zb, f'running {2 + k}', fb),
                           conditions=conditions, progress=progress, trace=trace)
        record(f'{2 + k} training family x plants, {name} chain', f, nit,
               train_scenarios=train.n)
    for rnd in range(rounds if '4' in stages else 0):
        pop = _population(space, z, popsize, init_scale / 3, seed + 10 + rnd)
        z, _, f, nit = _de(space, train, rate_hz, duration, voltage_limit, workers, pop,
                           maxiter, seed + 10 + rnd, 0.8, f'DE {rate_hz:g} Hz 4/4 all loops, '
                           f'round {rnd + 1}', base=z, patience=patience,
                           on_best=lambda zb, fb: save(zb, 'running 4', fb),
                           conditions=conditions, progress=progress, trace=trace)
        vres, vsc = evaluate(space.params(z, voltage_limit), verify, rate_hz, duration,
                             voltage_limit, workers, early_stop=False,
                             noise_seed=seed + 1000, **conditions)
        meets = vres.meets(RATIO_OUT)
        record(f'4 training family x plants, all loops, round {rnd + 1}', f, nit,
               train_scenarios=train.n, verify_runs=int(vres.n),
               verify_held=int(np.sum(vres.ok)), verify_meet_spec=int(np.sum(meets)),
               verify_worst_output_ratio=float(np.max(vres.worst_output_ratio)),
               verify_worst_intermediate_ratio=float(np.max(vres.worst_intermediate_ratio)),
               verify_failures=[[i, *vres.first(i)] for i in np.flatnonzero(~meets)][:20])
        if np.all(meets):
            break
        # Add the worst verification pairs to the training set.
        order = np.argsort(-vsc[0])
        bad = [i for i in order if not meets[i]][:6]
        refs = [train.refs.subset([i]) for i in range(train.n)]
        plants = [batch.subset_plant(train.plants, [i]) for i in range(train.n)]
        for i in bad:
            r, p = verify.pair(i % verify.n)          # with corners: run i is scenario i mod S
            refs.append(r)
            plants.append(p)
        train = Scenarios.from_lists(refs, plants)
    params = space.params(z, voltage_limit)
    last = history[-1]
    return {'params': params, 'z': z, 'history': history,
            'verified': bool(last.get('verify_meet_spec', -1) == last.get('verify_runs'))}


def score_figure_path(out):
    """Where the score figure of a tuner run writing `out` goes: beside it, FILE_score.png."""
    root, _ = os.path.splitext(os.fspath(out))
    return root + '_score.png'


def plot_scores(history, path, title):
    """Best candidate score after every generation, stages and rounds one after the other
    (log scale; <= 1 meets the spec with margin, `candidate_score`). Written as PNG to
    `path`; returns the path."""
    fig, axes = new_figure(1, 1, (9.0, 4.0))
    ax = axes[0, 0]
    start = 0
    for j, h in enumerate(history):
        scores = np.array([np.nan if v is None else v for v in h.get('best_per_generation')
                           or ()], dtype=float)
        gens = start + 1 + np.arange(len(scores))
        if len(scores):
            ax.plot(gens, scores, '.-', color=f'C{j % 10}', label=h['stage'])
        if j:
            ax.axvline(start + 0.5, color='gray', lw=0.6)
        start += len(scores)
    ax.axhline(1.0, color='k', ls='--', lw=0.8, label='spec met with margin (score 1)')
    ax.set_yscale('log')
    ax.set_xlabel('generation (all stages) [-]')
    ax.set_ylabel('best candidate score [-]')
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7)
    ax.grid(True, alpha=0.3)
    return save_figure(fig, path, dpi=110)


def header_text(rate_hz, voltage_limit, result, command):
    h = result['history'][-1] if result['history'] else {}
    return (f'PPC gains tuned by vsj-tune for {rate_hz:g} Hz under +-{voltage_limit:g} V.\n'
            f'Command: {command}\n'
            f'Output funnels q, theta_k: exactly Table II (rho_0 0.1, rho_inf 0.01, l 4, M 1).\n'
            f'Activation: funnel_init {result["params"].funnel_init}.\n'
            f'Verification (batch simulator, 10 s, family x perturbed plants): '
            f'{h.get("verify_meet_spec")}/{h.get("verify_runs")} runs meet the spec '
            f'(no violation, max |e|/rho of outputs <= 0.8); worst output ratio '
            f'{h.get("verify_worst_output_ratio", float("nan")):.3f}, worst intermediate '
            f'{h.get("verify_worst_intermediate_ratio", float("nan")):.3f}.\n'
            f'Every number is a float so that ROS 2 types the parameters as double.')


def main(args=None):
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--rate', type=float, required=True, help='control rate [Hz]')
    ap.add_argument('--voltage-limit', type=float, default=VOLTAGE_LIMIT)
    ap.add_argument('--out', required=True, help='ROS params YAML to write (and beside it '
                    'FILE_score.png: best score per generation)')
    ap.add_argument('--duration', type=float, default=10.0)
    ap.add_argument('--spread', type=float, default=0.2, help='plant spread (>= 0.2)')
    ap.add_argument('--train-plants', type=int, default=4,
                    help='perturbed plants in training (plus the nominal one)')
    ap.add_argument('--verify-plants', type=int, default=6,
                    help='fresh perturbed plants in verification (plus the nominal one)')
    ap.add_argument('--popsize', type=int, default=60, help='DE population size')
    ap.add_argument('--maxiter', type=int, default=80, help='DE generations per stage/round')
    ap.add_argument('--train-family', default='small', choices=FAMILIES)
    ap.add_argument('--verify-family', default='standard', choices=FAMILIES)
    ap.add_argument('--rounds', type=int, default=3)
    ap.add_argument('--seed', type=int, default=0)
    add_backend_arguments(ap)
    ap.add_argument('--search-M', default='', help='comma list of intermediate loops whose M '
                    'is searched too (default none: Table II M)')
    ap.add_argument('--start', default=None, help='params YAML to put in the initial '
                    'population instead of the paper gains')
    ap.add_argument('--report', default=None, help='JSON report to write')
    ap.add_argument('--checkpoint', default=None, help='JSON written at every improvement')
    ap.add_argument('--stages', default='1234', help='which curriculum stages to run')
    ap.add_argument('--corners', action='store_true',
                    help='add the two corner plants (tune.CORNERS) to the training set')
    ap.add_argument('--noise', type=float, default=0.0,
                    help='sensor noise std [rad] on q, theta, theta_k (10x that in rad/s on '
                    'the velocities) seen by the controller in training and verification')
    ap.add_argument('--late', default=None, metavar='P,P_BURST,BURST_STEPS,P_IN_BURST',
                    help='late real-time commands in training and verification '
                    '(batch.simulate late_commands), e.g. 0.005,0.002,30,0.3')
    ap.add_argument('--command-delay', type=float, default=None, metavar='SECONDS',
                    help='hardware command timing in training and verification: every '
                    'command acts this long after its sample (BatchSpec.command_delay)')
    ap.add_argument('--delay-model', nargs='+', default=None, metavar='NPZ',
                    help='tune against command delays drawn from the DelayModel of these '
                    'recorded real-time runs (vsj-bench --save-dir); each scenario gets its '
                    'own draw, the same for every candidate')
    ap.add_argument('--joint-corners', action='store_true',
                    help='run every scenario in the four corners of vsj-envelope-mc (constant '
                    'delay U[0, --joint-delay-max-ms], the shipped delay model; exact + 1e-6 '
                    'rad, 14-bit encoders with differenced velocities) instead of one '
                    'condition')
    ap.add_argument('--joint-delay-max-ms', type=float, default=2.5)
    ap.add_argument('--encoder-bits', type=int, default=None, metavar='BITS',
                    help='encoders of this many bits on q, theta, theta_k (2 pi / 2^BITS '
                    'rad) in training and verification')
    ap.add_argument('--velocity-source', default='model', choices=('model', 'difference'),
                    help='velocities the controller gets: the model\'s, or the backward '
                    'difference of the measured positions (BatchSpec.velocity_source)')
    ap.add_argument('--velocity-filter', default=None,
                    choices=schema.SPECS['velocity_filter'].choices,
                    help='the controller\'s velocity filter in every candidate (default: the '
                    'start file\'s, else none)')
    ap.add_argument('--filter-hz', type=float, default=None,
                    help='its cut-off [Hz] (default: the start file\'s, else the schema\'s)')
    ap.add_argument('--theta-r-integral', type=float, default=None, metavar='K_I',
                    help='the integral extension of the law, k_I [1/s], in every candidate '
                    '(law module docstring; default: the start file\'s, else 0 = the paper)')
    ap.add_argument('--search-integral', action='store_true',
                    help='search k_I of the integral extension too (from --theta-r-integral)')
    ap.add_argument('--init-scale', type=float, default=0.3,
                    help='width of the initial population around the start point, as a '
                    'fraction of the unit search box (1: the whole box)')
    ap.add_argument('--patience', type=int, default=20,
                    help='stop a stage after this many generations without improvement')
    add_progress_argument(ap)
    a = ap.parse_args(args)
    if a.spread < 0.2:
        ap.error('--spread must be >= 0.2')
    x0 = None
    widen_margin = None
    policies = {}
    search_m = tuple(s for s in a.search_M.split(',') if s)
    if a.start and a.start.endswith('.json'):
        with open(a.start, encoding='utf-8') as fh:
            doc = json.load(fh)
        p = Space(search_m, rate_hz=a.rate, search_integral=a.search_integral).params(np.array(doc['z']), a.voltage_limit)
        x0 = {k: (lp.rho_0, lp.rho_inf, lp.l, lp.M, lp.a, lp.kappa) for k, lp in p.loops.items()}
        flat = doc.get('params') or {}
        widen_margin = {k: float(flat[f'{k}.widen_margin']) for k in PPC_LOOPS
                        if f'{k}.widen_margin' in flat}
        policies = {f: flat[f] for f in SENSING_POLICIES if f in flat}     # as a YAML start
    elif a.start:
        p = PPCParams.from_yaml(a.start)
        x0 = {k: (lp.rho_0, lp.rho_inf, lp.l, lp.M, lp.a, lp.kappa) for k, lp in p.loops.items()}
        widen_margin = {k: float(lp.widen_margin) for k, lp in p.loops.items()}
        policies = {f: getattr(p, f) for f in SENSING_POLICIES}
    for name, value in (('velocity_filter', a.velocity_filter),
                        ('velocity_filter_hz', a.filter_hz),
                        ('theta_r_integral', a.theta_r_integral)):
        if value is not None:
            policies[name] = value
    with batch.running_on(a.backend, a.scheduler, a.engine):
        result = _tune_from_args(a, search_m, x0, widen_margin, policies)
    command = 'vsj-tune ' + ' '.join(sys.argv[1:] if args is None else args)
    return _write_result(a, result, command)


def conditions_from_args(a):
    """The runs' conditions (`evaluate`) from the command line."""
    conditions = {
        'noise_std': noise_vector(a.noise) if a.noise > 0 else None,
        'late_commands': (tuple(float(v) for v in a.late.split(',')) if a.late else None),
        'command_delay': (DelayModel.from_recordings(a.delay_model) if a.delay_model
                          else a.command_delay),
        'velocity_source': a.velocity_source}
    if a.encoder_bits:
        conditions['encoder_resolution'] = [2.0 * math.pi / 2 ** a.encoder_bits] * 3
    if getattr(a, 'joint_corners', False):
        # The four corners of the joint Monte Carlo (vsj-envelope-mc), each scenario run in
        # every one: constant delays drawn per scenario, the shipped recorded delay model,
        # exact sensing with 1e-6 rad, 14-bit encoders with differenced velocities.
        from functools import partial
        from vsj_studies import envelope_mc
        model = envelope_mc.shipped_delay_model()
        conditions['corners'] = [
            partial(envelope_mc.corner_fields, d, s, seed=a.seed,
                    delay_max_s=a.joint_delay_max_ms * 1e-3, model=model, noise_std=1e-6,
                    encoder_bits=14)
            for d, s in envelope_mc.CORNERS]
    return conditions


def _tune_from_args(a, search_m, x0, widen_margin, policies):
    return tune(a.rate, a.voltage_limit, a.duration, a.spread, a.train_plants,
                a.verify_plants, a.popsize, a.maxiter, a.rounds, a.seed, a.workers,
                search_m, x0, verify_kind=a.verify_family, train_kind=a.train_family,
                checkpoint=a.checkpoint, stages=a.stages, patience=a.patience,
                init_scale=a.init_scale, corners=a.corners,
                conditions=conditions_from_args(a), widen_margin=widen_margin,
                policies=policies, search_integral=a.search_integral, progress=a.progress)


def _write_result(a, result, command):
    # The one params-file writer (PPCParams.to_yaml): every law parameter, read back exactly;
    # the default reference envelope as in every shipped config (not searched here).
    result['params'].to_yaml(a.out, header_text(a.rate, a.voltage_limit, result, command),
                             node_values={'state_timeout': 0.1, **Envelope().params()})
    print(f'verified: {result["verified"]}')
    data = [a.out]
    if a.report:
        with open(a.report, 'w', encoding='utf-8') as fh:
            json.dump(batch.json_safe({'rate_hz': a.rate, 'voltage_limit': a.voltage_limit,
                       'verified': result['verified'], 'history': result['history'],
                       'params': result['params'].to_flat_dict(),
                       'machine': batch.machine_info()}), fh, indent=2)
        data.append(a.report)
    figure = plot_scores(result['history'], score_figure_path(a.out),
                         f'vsj-tune {a.rate:g} Hz, +-{a.voltage_limit:g} V')
    print_written([figure], data)
    return 0 if result['verified'] else 1


if __name__ == '__main__':
    sys.exit(main())
