"""The metrics of a run beside the claims of the paper's Section IV (Fig. 5-7).

`paper_claims` gives one row a claim: what the run measured, what the paper states, and
whether it holds; `format_paper_claims` prints those rows as a table. The paper's figures
are written here from the paper, not read from the controller.

See Also
--------
vsj_bringup.bag_metrics : the metrics these rows read (`compute_metrics`).
"""
from vsj_msgs_py import contract

PAPER_SUPPLY_V = 24.0         # "the maximum motor power supply voltage ... is 24V" (Sec. IV)
PAPER_STEADY_STATE_RAD = 0.01     # "a steady state of no more than 0.01 rad" (Sec. IV)
PAPER_DESIRED_STIFFNESS = (170.0, 582.0)   # [Nm/rad] "between the values of 170 and 582"
PAPER_INITIAL_STIFFNESS = 200.0   # [Nm/rad] "The initial value of theta_k corresponds to ..."
STIFFNESS_RTOL = 0.01         # a stiffness figure of the paper holds within 1 %


def _num(value, digits=3):
    return 'null' if value is None else f'{value:.{digits}g}'


def paper_claims(metrics, supply_v=PAPER_SUPPLY_V):
    """The run beside the claims of the paper's Section IV (Figs. 5-7).

    Returns rows {'claim', 'measured', 'paper', 'holds'}; holds is True / False, or None
    where the run cannot tell (e.g. shorter than the 2 s of the steady-state window).
    Criteria: output ratios over Table II's rho(t) < 1 (Fig. 6); no violation of any of the
    six funnels (Theorem 1); max |e| after 2 s <= 0.01 rad; voltages strictly below the
    24 V supply (Fig. 7, "well beneath"), over the whole run and after 0.1 s; the stiffness
    figures within 1 % (STIFFNESS_RTOL) of the paper's.
    """
    m = metrics
    rows = []

    def add(claim, measured, paper, holds, note=''):
        rows.append({'claim': claim, 'measured': measured, 'paper': paper,
                     'holds': holds, 'note': note})

    def below(value, bound, strict=True):
        if value is None:
            return None
        return value < bound if strict else value <= bound

    first = m.get('first_violation')
    for out, sym, fig in (('q', 'e_q', 'Fig. 6'), ('theta_k', 'e_theta_k', 'Fig. 6')):
        ratio = m.get(f'max_ratio_e_{out}_table_ii')
        add(f'{sym} inside its Table II funnel ({fig}): max |{sym}|/rho', _num(ratio), '< 1',
            below(ratio, 1.0))
    v = m.get('funnel_violations')
    add('every funnel of the cascade (Theorem 1): violating steps', _num(v), '0',
        None if v is None else v == 0,
        '' if not first else f'first: {first["loop"]} at {first["t"]:.4g} s')
    for out, sym in (('q', 'e_q'), ('theta_k', 'e_theta_k')):
        value = m.get(f'max_abs_e_{out}_after_2s')
        add(f'steady state: max |{sym}| after 2 s [rad]', _num(value),
            f'<= {PAPER_STEADY_STATE_RAD:g}', below(value, PAPER_STEADY_STATE_RAD, False),
            '' if value is not None else 'run shorter than 2 s')
    sat = m.get('saturation') or {}
    for u in ('u_m', 'u_k'):
        value = m.get(f'max_abs_{u}')
        s_u = sat.get(u) or {}
        note = (f'at the supply limit: demand clipped on {s_u["steps"]} steps, the last at '
                f't = {s_u["last_t"]:.4g} s' if s_u.get('steps') else '')
        add(f'control effort (Fig. 7): max |{u}| [V]', _num(value),
            f'well beneath {supply_v:g}', below(value, supply_v), note)
    for u in ('u_m', 'u_k'):
        value = m.get(f'max_abs_{u}_after_0_1s')
        add(f'control effort (Fig. 7): max |{u}| after 0.1 s [V]', _num(value),
            f'well beneath {supply_v:g}', below(value, supply_v))
    lo, hi = m.get('desired_stiffness_min_nm_per_rad'), m.get('desired_stiffness_max_nm_per_rad')
    p_lo, p_hi = PAPER_DESIRED_STIFFNESS
    holds = None
    if lo is not None and hi is not None:
        holds = (abs(lo - p_lo) <= STIFFNESS_RTOL * p_lo
                 and abs(hi - p_hi) <= STIFFNESS_RTOL * p_hi)
    add('desired stiffness sigma(theta_kd), eq (9) [Nm/rad]',
        f'{_num(lo, 4)} .. {_num(hi, 4)}', f'{p_lo:g} .. {p_hi:g}', holds)
    first_sigma = m.get('stiffness_initial_nm_per_rad')
    add('stiffness at x(0), eq (9) [Nm/rad]', _num(first_sigma, 4),
        f'{PAPER_INITIAL_STIFFNESS:g}',
        None if first_sigma is None else
        abs(first_sigma - PAPER_INITIAL_STIFFNESS) <= STIFFNESS_RTOL * PAPER_INITIAL_STIFFNESS,
        '' if first_sigma is None else
        f'eq (9), Table I: sigma(2.15 rad) = {contract.stiffness(2.15):.1f}')
    return rows


def format_paper_claims(rows):
    """paper_claims rows as an aligned text table: claim | measured | paper | holds."""
    head = ('claim (paper, Section IV)', 'measured', 'paper', 'holds')
    text = {True: 'holds', False: 'does not hold', None: 'n/a'}
    table = [head] + [(r['claim'], r['measured'], r['paper'], text[r['holds']]
                       + (f' ({r["note"]})' if r['note'] else '')) for r in rows]
    widths = [max(len(row[i]) for row in table) for i in range(3)]
    return '\n'.join(f'  {a:<{widths[0]}}  {b:<{widths[1]}}  {c:<{widths[2]}}  {d}'
                     for a, b, c, d in table)
