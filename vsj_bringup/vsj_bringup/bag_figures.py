"""Figures of a run from the arrays of its bag (matplotlib, PNG).

`make_figures` draws Fig. 5-7 of the paper (angles, output errors with their funnels,
voltages), the six normalized errors and the stiffness, on one time axis: seconds since the
first activation when there are signals, else simulation time. A figure whose data is not
in the bag is skipped.

See Also
--------
vsj_bringup.bag_arrays : the arrays (`load_bag`).
"""
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from vsj_bringup.bag_arrays import signal_columns
from vsj_msgs_py import contract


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


def _figure(rows, height=3.0):
    fig = Figure(figsize=(8.0, height * rows), layout='constrained')
    return fig, fig.subplots(rows, 1, sharex=True, squeeze=False)[:, 0]


def _save(fig, out_dir, name, paths):
    path = Path(out_dir) / name
    fig.savefig(path, dpi=120)
    paths.append(str(path))


def make_figures(data, out_dir):
    """PNG figures into out_dir; returns their paths. Needs states and/or signals.

    fig5_angles (q, theta, theta_k with q_d, theta_kd), fig6_output_errors (e_q, e_theta_k
    with +-rho dashed), fig7_voltages (u_m, u_k), normalized_errors (the six e_i/rho_i with
    the band +-1 dashed), stiffness (actual vs desired, Nm/rad). Figures whose data is not
    in the bag are skipped.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    sig = signal_columns(data)
    rows_t, states, states_t = _plot_axes(data)
    idx = data['signal_state']
    x = data['x']
    matched = idx >= 0
    paths = []
    x_rows = np.where(matched[:, None], x[np.maximum(idx, 0)], np.nan) if len(x) else None
    has = set(sig) if len(data['signals']) else set()
    time_label = 'time since activation [s]' if 't' in has else 'simulation time [s]'

    if len(states):
        fig, (ax_q, ax_k) = _figure(2)
        ax_q.plot(states_t, x[states, 0], label='q (link)')
        ax_q.plot(states_t, x[states, 2], label=r'$\theta$ (motor)')
        ax_k.plot(states_t, x[states, 4], label=r'$\theta_k$ (stiffness motor)')
        q_d, theta_kd = _desired(sig, x_rows)
        if q_d is not None:
            ax_q.plot(rows_t, q_d, '--', label='$q_d$')
            ax_k.plot(rows_t, theta_kd, '--', label=r'$\theta_{kd}$')
        ax_q.set_ylabel('angle [rad]')
        ax_k.set_ylabel('angle [rad]')
        ax_k.set_xlabel(time_label)
        ax_q.set_title('Link and motor angles (Fig. 5)')
        for ax in (ax_q, ax_k):
            ax.legend(loc='best')
            ax.grid(True, alpha=0.3)
        _save(fig, out_dir, 'fig5_angles.png', paths)

        fig, (ax,) = _figure(1, 3.5)
        ax.plot(states_t, data['stiffness'][states], label=r'actual $\sigma(\theta_k)$')
        if theta_kd is not None:
            ax.plot(rows_t, contract.stiffness(theta_kd), '--',
                    label=r'desired $\sigma(\theta_{kd})$ (eq 9)')
        ax.set_ylabel('stiffness [Nm/rad]')
        ax.set_xlabel(time_label)
        ax.set_title('Joint stiffness')
        ax.legend(loc='best')
        ax.grid(True, alpha=0.3)
        _save(fig, out_dir, 'stiffness.png', paths)

    if 't' not in has:
        return paths
    t = rows_t
    if {'e_q', 'rho_q', 'e_theta_k', 'rho_theta_k'} <= has:
        fig, axes = _figure(2)
        for ax, out, sym in zip(axes, ('q', 'theta_k'), ('q', r'\theta_k')):
            ax.plot(t, sig[f'e_{out}'], label=f'$e_{{{sym}}}$')
            rho = sig[f'rho_{out}']
            ax.plot(t, rho, 'k--', lw=1, label=rf'$\pm\rho_{{{sym}}}$')
            ax.plot(t, -rho, 'k--', lw=1)
            ax.set_ylabel(f'$e_{{{sym}}}$ [rad]')
            ax.legend(loc='best')
            ax.grid(True, alpha=0.3)
        axes[0].set_title('Output errors and performance bounds (Fig. 6)')
        axes[-1].set_xlabel(time_label)
        _save(fig, out_dir, 'fig6_output_errors.png', paths)
    if {'u_m', 'u_k'} <= has:
        fig, axes = _figure(2)
        for ax, u, sym in zip(axes, ('u_m', 'u_k'), ('u_m', 'u_k')):
            ax.plot(t, sig[u], label=f'${sym}$')
            ax.set_ylabel(f'${sym}$ [V]')
            ax.grid(True, alpha=0.3)
        axes[0].set_title('Input voltages (Fig. 7)')
        axes[-1].set_xlabel(time_label)
        _save(fig, out_dir, 'fig7_voltages.png', paths)
    loops = [loop for loop in contract.PPC_LOOPS if f'ratio_{loop}' in has]
    if loops:
        fig, axes = _figure(len(loops), 1.6)
        for ax, loop in zip(axes, loops):
            ax.plot(t, sig[f'ratio_{loop}'])
            for bound in (-1.0, 1.0):
                ax.axhline(bound, color='k', ls='--', lw=1)
            ax.set_ylabel(f'$e/\\rho$ {loop}\n[-]')
            ax.grid(True, alpha=0.3)
        axes[0].set_title(r'Normalized errors $e_i/\rho_i$ (dashed: $\pm 1$)')
        axes[-1].set_xlabel(time_label)
        _save(fig, out_dir, 'normalized_errors.png', paths)
    return paths
