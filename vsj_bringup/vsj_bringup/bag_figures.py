"""Figures of a run from the arrays of its bag (matplotlib Agg `Figure`, PNG).

`build_figures` draws, on one time axis (seconds since the first activation when there are
signals, else simulation time), the panels of the paper's Section IV and the funnels of
every loop:

* fig5_angles: Fig. 5, link and motor angles: q with q_d, theta, theta_k with theta_kd [rad];
* fig6_output_errors: Fig. 6, the output errors e_q, e_theta_k [rad] (solid) inside their
  shaded funnels with the performance bounds dashed;
* fig7_voltages: Fig. 7, the control inputs u_m, u_k [V] (applied; the unsaturated demand
  dotted where the controller sends it);
* funnels: the six errors e_i [rad or rad/s] of the cascade, each inside its own shaded
  funnel;
* normalized_errors: the six e_i/rho_i [-], each inside its own shaded band;
* stiffness: sigma(theta_k) actual and desired sigma(theta_kd) [Nm/rad].

The funnel of loop i is (lo_i rho_i, hi_i rho_i) with (lo_i, hi_i) = `law.band(M_i, branch)`
(eq (1): (-M_i, 1) when e_i(t0) >= 0, else (-1, M_i)), rho_i from the signals, the branch
from the sign of e_i at the first row of each activation, M_i from the controller's
parameters (`ppc`, default Table II). `make_figures` writes them as PNG. A figure whose data
is not in the bag is skipped.

See Also
--------
vsj_bringup.bag_arrays : the arrays (`load_bag`).
"""
from pathlib import Path

import numpy as np

from vsj_bringup.bag_arrays import activation_segments, signal_columns
from vsj_msgs_py import contract
from vsj_ppc_ros.law import PPCParams, band
from vsj_studies.report import new_figure, save_figure

# Per loop: symbol of its error (mathtext) and unit of e_i.
LOOP_SYMBOLS = {'q': ('q', 'rad'), 'v_q': ('v_q', 'rad/s'), 'theta': (r'\theta', 'rad'),
                'v_theta': (r'v_\theta', 'rad/s'), 'theta_k': (r'\theta_k', 'rad'),
                'v_k': ('v_k', 'rad/s')}
FUNNEL_COLOR = 'C0'
FUNNEL_ALPHA = 0.18


def _plot_axes(data):
    """Shared time axis [s since the first activation] of signal rows and states.

    Rows: t, shifted per later activation so that the axis stays continuous. States: stamp
    minus the first activation stamp, restricted to the controlled span when there are
    signals; otherwise stamp minus the first stamp.
    """
    sig = signal_columns(data)
    order = np.argsort(data['state_t'], kind='stable')
    idx = data['signal_state']
    if len(data['signals']) and 't' in sig and (idx >= 0).any():
        first = int(np.argmax(idx >= 0))
        t0 = data['state_t'][idx[first]] - sig['t'][first]
        rows_t = np.where(idx >= 0, data['state_t'][np.maximum(idx, 0)] - t0, np.nan)
        states_t = data['state_t'][order] - t0
        span = (states_t >= np.nanmin(rows_t)) & (states_t <= np.nanmax(rows_t))
        return rows_t, order[span], states_t[span]
    rows_t = sig['t'] if 't' in sig else np.zeros(0)
    states_t = data['state_t'][order] - (data['state_t'][order][0] if len(order) else 0.0)
    return rows_t, order, states_t


def _desired(sig, x_rows):
    """(q_d, theta_kd) per signals row [rad]: the labels q_d / theta_k_d when the controller
    sends them, else state minus error at the matched state; (None, None) without either."""
    if {'q_d', 'theta_k_d'} <= set(sig):
        return sig['q_d'], sig['theta_k_d']
    if x_rows is not None and {'e_q', 'e_theta_k'} <= set(sig):
        return x_rows[:, 0] - sig['e_q'], x_rows[:, 4] - sig['e_theta_k']
    return None, None


def loop_band(sig, loop, M):
    """(lo, hi) per signals row [-]: `law.band(M, branch)` of loop `loop`, the branch of each
    activation from the sign of e_loop at its first row (+1: e(t0) >= 0)."""
    e = sig[f'e_{loop}']
    branch = np.ones(len(e))
    for seg in activation_segments(sig['t']):
        branch[seg] = 1.0 if not e[seg.start] < 0.0 else -1.0
    lo, hi = band(float(M), branch)
    return np.broadcast_to(lo, e.shape), np.broadcast_to(hi, e.shape)


def _shade(ax, t, lo, hi, label):
    """The funnel (lo, hi) over t, shaded and edged dashed (the paper's bounds)."""
    ax.fill_between(t, lo, hi, color=FUNNEL_COLOR, alpha=FUNNEL_ALPHA, lw=0, label=label)
    ax.plot(t, lo, 'k--', lw=0.8)
    ax.plot(t, hi, 'k--', lw=0.8)


def _finish(axes, title, time_label):
    axes[0].set_title(title)
    axes[-1].set_xlabel(time_label)
    for ax in axes:
        ax.grid(True, alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(loc='best', fontsize=8)


def _panels(rows, height_in=2.6):
    fig, axes = new_figure(rows, 1, (8.0, height_in * rows), sharex=True)
    return fig, axes[:, 0]


def _funnel_figure(t, sig, loops, M, normalized, title, time_label):
    """One panel per loop: e_i (or e_i/rho_i) inside its shaded funnel (or band)."""
    fig, axes = _panels(len(loops), 1.9 if len(loops) > 2 else 2.8)
    for ax, loop in zip(axes, loops):
        sym, unit = LOOP_SYMBOLS[loop]
        lo, hi = loop_band(sig, loop, M[loop])
        rho = sig[f'rho_{loop}']
        if normalized:
            ratio = sig[f'ratio_{loop}'] if f'ratio_{loop}' in sig else sig[f'e_{loop}'] / rho
            _shade(ax, t, lo, hi, f'band ($M$ = {M[loop]:g})')
            ax.plot(t, ratio, color='C1', lw=1.0, label=f'$e_{{{sym}}}/\\rho_{{{sym}}}$')
            ax.set_ylabel(f'$e_{{{sym}}}/\\rho_{{{sym}}}$ [-]')
        else:
            _shade(ax, t, lo * rho, hi * rho,
                   f'funnel $(-M\\rho, \\rho)$, $M$ = {M[loop]:g}' if loop in ('q', 'theta_k')
                   else f'funnel, $M$ = {M[loop]:g}')
            ax.plot(t, sig[f'e_{loop}'], color='C1', lw=1.0, label=f'$e_{{{sym}}}$')
            ax.set_ylabel(f'$e_{{{sym}}}$ [{unit}]')
    _finish(axes, title, time_label)
    return fig


def build_figures(data, ppc=None):
    """The figures of the module docstring, as Agg Figures.

    Parameters
    ----------
    data : dict
        `load_bag` arrays (states and/or signals).
    ppc : PPCParams, optional
        The controller's parameters: M of each loop for the funnels (default Table II).

    Returns
    -------
    dict of str to matplotlib.figure.Figure
        File stem -> figure, in drawing order; figures whose data is not in the bag are left
        out.
    """
    ppc = PPCParams.paper() if ppc is None else ppc
    M = {loop: float(np.asarray(ppc.loops[loop].M).reshape(-1)[0]) for loop in contract.PPC_LOOPS}
    sig = signal_columns(data)
    rows_t, states, states_t = _plot_axes(data)
    idx = data['signal_state']
    x = data['x']
    matched = idx >= 0
    figs = {}
    x_rows = np.where(matched[:, None], x[np.maximum(idx, 0)], np.nan) if len(x) else None
    has = set(sig) if len(data['signals']) else set()
    time_label = 'time since activation [s]' if 't' in has else 'simulation time [s]'

    if len(states):
        q_d, theta_kd = _desired(sig, x_rows)
        fig, (ax_q, ax_m, ax_k) = _panels(3)
        ax_q.plot(states_t, x[states, 0], label='$q$ (link)')
        ax_m.plot(states_t, x[states, 2], label=r'$\theta$ (motor)')
        ax_k.plot(states_t, x[states, 4], label=r'$\theta_k$ (stiffness motor)')
        if q_d is not None:
            ax_q.plot(rows_t, q_d, '--', label='$q_d$')
            ax_k.plot(rows_t, theta_kd, '--', label=r'$\theta_{kd}$')
        ax_q.set_ylabel('$q$ [rad]')
        ax_m.set_ylabel(r'$\theta$ [rad]')
        ax_k.set_ylabel(r'$\theta_k$ [rad]')
        _finish((ax_q, ax_m, ax_k), 'Fig. 5: link and motor angles', time_label)
        figs['fig5_angles'] = fig

        fig, (ax,) = _panels(1, 3.5)
        ax.plot(states_t, data['stiffness'][states], label=r'actual $\sigma(\theta_k)$')
        if theta_kd is not None:
            ax.plot(rows_t, contract.stiffness(theta_kd), '--',
                    label=r'desired $\sigma(\theta_{kd})$ (eq 9)')
        ax.set_ylabel(r'stiffness $\sigma$ [Nm/rad]')
        _finish((ax,), 'Joint stiffness', time_label)
        figs['stiffness'] = fig

    if 't' not in has:
        return figs
    t = rows_t
    outputs = [loop for loop in ('q', 'theta_k') if {f'e_{loop}', f'rho_{loop}'} <= has]
    if len(outputs) == 2:
        figs['fig6_output_errors'] = _funnel_figure(
            t, sig, outputs, M, False, 'Fig. 6: output errors (solid) and performance bounds '
            '(dashed), funnels shaded', time_label)
    if {'u_m', 'u_k'} <= has:
        fig, axes = _panels(2)
        for ax, u in zip(axes, ('u_m', 'u_k')):
            ax.plot(t, sig[u], label=f'${u}$ (applied)')
            if f'{u}_demand' in has:
                ax.plot(t, sig[f'{u}_demand'], ':', lw=1.0, label=f'${u}$ demand')
            ax.set_ylabel(f'${u}$ [V]')
        _finish(axes, 'Fig. 7: control inputs (motor voltages)', time_label)
        figs['fig7_voltages'] = fig
    loops = [loop for loop in contract.PPC_LOOPS if {f'e_{loop}', f'rho_{loop}'} <= has]
    if loops:
        figs['funnels'] = _funnel_figure(
            t, sig, loops, M, False, r'Errors $e_i$ of the cascade inside their funnels '
            r'$(\mathrm{lo}_i\,\rho_i, \mathrm{hi}_i\,\rho_i)$', time_label)
        figs['normalized_errors'] = _funnel_figure(
            t, sig, loops, M, True, r'Normalized errors $e_i/\rho_i$ inside their bands '
            r'$(-M_i, 1)$ or $(-1, M_i)$', time_label)
    return figs


def make_figures(data, out_dir, ppc=None, suffix=''):
    """`build_figures` as PNG into out_dir (created); returns the paths in drawing order.

    Parameters
    ----------
    data : dict
        `load_bag` arrays.
    out_dir : str or Path
        Directory of the PNG files (FILE_STEM.png).
    ppc : PPCParams, optional
        M of each loop for the funnels (default Table II).
    suffix : str
        Appended to each file stem (FILE_STEM + suffix + '.png'; '_joint2' for one joint
        of an arm).

    Returns
    -------
    list of str
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    return [save_figure(fig, out_dir / f'{name}{suffix}.png')
            for name, fig in build_figures(data, ppc).items()]
