"""Compiled time-domain metrics: the loops behind :mod:`host.analysis.metrics`, and every time-domain metric
of a scenario's windows in one call (:func:`plan_metrics`) or of a whole batch of drives (:func:`batch_metrics`).

The public functions of :mod:`host.analysis.metrics` call these kernels, and :mod:`host.analysis.evaluate`
runs them through a window plan, so a metric has one implementation wherever it is computed (``simulate``,
the sweep's batch, a CAN log). The results equal numpy's bit for bit: sums are numpy's pairwise summation
(:func:`pairwise_sum`, the algorithm of ``np.add.reduce`` on contiguous float64), and every other step is the
same IEEE operation in the same order as the numpy expression it replaces (tests/test_metric_kernels.py
checks both against numpy). Undefined results are NaN here; the Python side turns them into None.

Plan layout (``PLAN_*``): one row per window, float64: the sample range bounds, the event kind and its
parameters, then one flag per :data:`~host.analysis.metrics.METRIC_KEYS` entry (1.0 = the window asks for it).
Built by :func:`host.analysis.evaluate.window_plan` from a scenario. Units: s, rad/s, A, N·m, %.
"""

from __future__ import annotations

import numba
import numpy as np

from firmware_sim._jit import jit, jit_inline, jit_nogil, jit_parallel
from host.analysis.metrics import METRIC_KEYS, SPECTRAL_KEYS

PW_BLOCK = 128
"""numpy's PW_BLOCKSIZE: below it a sum is 8 interleaved partial sums, above it split in halves."""

EVENT_NONE, EVENT_SPEED_STEP, EVENT_LOAD_STEP = 0, 1, 2
"""Event kinds of a plan row (other window events have no event-relative time-domain metric)."""

PLAN_T_LO = 0          # window start − tolerance (s): first sample with t >= this
PLAN_T_HI = 1          # window end + tolerance (s): last sample with t <= this
PLAN_EVENT = 2         # EVENT_*
PLAN_T_AFTER = 3       # event time − 1e-12 (s): samples "at or after the event" have t >= this
PLAN_T_EVENT = 4       # event time (s)
PLAN_Y_INITIAL = 5     # speed step: reference before the event (rad/s)
PLAN_Y_FINAL = 6       # speed step: target of the event (rad/s)
PLAN_SETTLING_BAND = 7   # % of |step|
PLAN_OMEGA_REF = 8     # load step: reference at the event (rad/s)
PLAN_DIRECTION = 9     # load step: +1 load added, −1 removed
PLAN_RECOVERY_BAND = 10  # % of |ω_ref|
PLAN_FLAGS = 11        # first of the 14 metric flags, in METRIC_KEYS order
N_METRICS = len(METRIC_KEYS)
PLAN_WIDTH = PLAN_FLAGS + N_METRICS

# positions in METRIC_KEYS (compile-time constants of the kernels)
OVERSHOOT = METRIC_KEYS.index("overshoot_pct")
RISE = METRIC_KEYS.index("rise_time_s")
SETTLING = METRIC_KEYS.index("settling_time_s")
DROP = METRIC_KEYS.index("speed_drop_rad_s")
DROP_PCT = METRIC_KEYS.index("speed_drop_pct")
RECOVERY = METRIC_KEYS.index("recovery_time_s")
IQ_PEAK = METRIC_KEYS.index("iq_peak_a")
IQ_RIPPLE = METRIC_KEYS.index("iq_ripple_pp_a")
SPEED_RIPPLE = METRIC_KEYS.index("speed_ripple_pp_rad_s")
TRACKING_STD = METRIC_KEYS.index("tracking_std_rad_s")
IAE = METRIC_KEYS.index("iae")
TORQUE_RIPPLE = METRIC_KEYS.index("torque_ripple_pct")
SPECTRAL = tuple(METRIC_KEYS.index(key) for key in SPECTRAL_KEYS)
"""Positions of the metrics left to numpy (metrics.SPECTRAL_KEYS): host.analysis.evaluate computes them."""


@jit
def _block_sum(x, a, n):
    """numpy's pairwise_sum for n <= PW_BLOCK: sequential below 8, else 8 interleaved partial sums."""
    if n < 8:
        res = 0.0
        for i in range(a, a + n):
            res += x[i]
        return res
    r0, r1, r2, r3 = x[a], x[a + 1], x[a + 2], x[a + 3]
    r4, r5, r6, r7 = x[a + 4], x[a + 5], x[a + 6], x[a + 7]
    i = 8
    while i < n - (n % 8):
        r0 += x[a + i]
        r1 += x[a + i + 1]
        r2 += x[a + i + 2]
        r3 += x[a + i + 3]
        r4 += x[a + i + 4]
        r5 += x[a + i + 5]
        r6 += x[a + i + 6]
        r7 += x[a + i + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        res += x[a + i]
        i += 1
    return res


@jit
def pairwise_sum(x, a, n):
    """Σ x[a:a+n], summed as numpy sums a contiguous float64 array (so the same bits as ``np.sum``).

    Above PW_BLOCK numpy splits the range at n2 = n/2 rounded down to a multiple of 8 and adds the sums of
    the halves; that recursion runs here on an explicit stack (numba's cached code of a self-recursive
    function crashes when loaded back from the cache).
    """
    if n <= PW_BLOCK:
        return _block_sum(x, a, n)
    depth = 64  # each level halves n: enough for any array
    start = np.empty(depth, np.int64)
    size = np.empty(depth, np.int64)
    half = np.empty(depth, np.int64)
    stage = np.zeros(depth, np.int64)
    left = np.empty(depth)
    start[0], size[0], top, ret = a, n, 1, 0.0
    while top > 0:
        f = top - 1
        if stage[f] == 0:
            if size[f] <= PW_BLOCK:
                ret = _block_sum(x, start[f], size[f])
                top -= 1
                continue
            n2 = size[f] // 2
            half[f] = n2 - n2 % 8
            stage[f] = 1
            start[top], size[top], stage[top] = start[f], half[f], 0
            top += 1
        elif stage[f] == 1:
            left[f] = ret
            stage[f] = 2
            start[top], size[top], stage[top] = start[f] + half[f], size[f] - half[f], 0
            top += 1
        else:
            ret = left[f] + ret
            top -= 1
    return ret


@jit
def nan_max(x, a, b):
    """max x[a:b] as ``np.max``: NaN if any sample is NaN; −inf if empty (callers check)."""
    m = -np.inf
    for i in range(a, b):
        v = x[i]
        if v != v:
            return np.nan
        if v > m:
            m = v
    return m


@jit
def nan_min(x, a, b):
    """min x[a:b] as ``np.min`` (NaN propagates); +inf if empty."""
    m = np.inf
    for i in range(a, b):
        v = x[i]
        if v != v:
            return np.nan
        if v < m:
            m = v
    return m


@jit
def first_at_or_after(t, a, b, t_min):
    """First index in [a, b) with t >= t_min (t increasing; b if none)."""
    for i in range(a, b):
        if t[i] >= t_min:
            return i
    return b


@jit
def first_reach(t, y, a, b, y0, delta, level):
    """First time u = (y − y0)/Δ reaches level over [a, b), linearly interpolated; NaN if never (s)."""
    for i in range(a, b):
        if (y[i] - y0) / delta >= level:
            if i == a:
                return t[a]
            u0 = (y[i - 1] - y0) / delta
            u1 = (y[i] - y0) / delta
            return t[i - 1] + (level - u0) / (u1 - u0) * (t[i] - t[i - 1])
    return np.nan


@jit
def stays_within_from(t, y, a, b, centre, tol):
    """Time after which |y − centre| <= tol up to sample b − 1 (interpolated), t[a] if always inside, NaN
    if the last sample is outside (s)."""
    k = -1
    for i in range(b - 1, a - 1, -1):
        if abs(y[i] - centre) > tol:
            k = i
            break
    if k < 0:
        return t[a]
    if k == b - 1:
        return np.nan
    d0 = abs(y[k] - centre)
    d1 = abs(y[k + 1] - centre)
    frac = (d0 - tol) / (d0 - d1) if d0 != d1 else 1.0
    return t[k] + frac * (t[k + 1] - t[k])


@jit
def overshoot(t, y, a, b, y0, y1):
    """Overshoot (%) over [a, b) for a step y0 → y1 (NaN if empty or y1 == y0); see metrics.overshoot_pct."""
    if b <= a or y1 == y0:
        return np.nan
    delta = y1 - y0
    sgn = np.sign(delta)
    peak = -np.inf
    for i in range(a, b):
        v = sgn * (y[i] - y1)
        if v != v:
            peak = np.nan
            break
        if v > peak:
            peak = v
    return (peak if peak > 0.0 else 0.0) / abs(delta) * 100.0


@jit
def rise_time(t, y, a, b, y0, y1, low, high):
    """Time (s) from the first reach of y0 + low·Δ to that of y0 + high·Δ over [a, b); NaN if undefined."""
    if b <= a or y1 == y0:
        return np.nan
    delta = y1 - y0
    return first_reach(t, y, a, b, y0, delta, high) - first_reach(t, y, a, b, y0, delta, low)


@jit
def settling_time(t, y, a, b, y0, y1, band_pct, t_start):
    """Settling time (s) from t_start into ±band_pct % of |Δ| around y1, over [a, b); NaN if undefined."""
    if b <= a or y1 == y0:
        return np.nan
    t_in = stays_within_from(t, y, a, b, y1, band_pct / 100.0 * abs(y1 - y0))
    if t_in != t_in:
        return np.nan
    d = t_in - t_start
    return d if d > 0.0 else 0.0


@jit
def speed_drop(y, a, b, omega_ref, direction):
    """Largest deviation (rad/s) of y from omega_ref in the direction of a load change, over [a, b)."""
    if b <= a:
        return np.nan
    sgn = 1.0 if direction >= 0 else -1.0
    peak = -np.inf
    for i in range(a, b):
        v = sgn * (omega_ref - y[i])
        if v != v:
            peak = np.nan
            break
        if v > peak:
            peak = v
    return peak if peak > 0.0 else 0.0


@jit
def recovery_time(t, y, a, b, omega_ref, band_pct, t_event):
    """Recovery time (s) after t_event into ±band_pct % of |omega_ref|, over [a, b); NaN if undefined."""
    if b <= a or omega_ref == 0:
        return np.nan
    t_in = stays_within_from(t, y, a, b, omega_ref, band_pct / 100.0 * abs(omega_ref))
    if t_in != t_in:
        return np.nan
    d = t_in - t_event
    return d if d > 0.0 else 0.0


@jit
def abs_peak(x, a, b):
    """max |x| over [a, b) (NaN if empty or any sample is NaN): the larger magnitude of the extremes."""
    if b <= a:
        return np.nan
    hi = abs(nan_max(x, a, b))
    lo = abs(nan_min(x, a, b))
    return hi if hi >= lo or hi != hi else lo


@jit
def peak_to_peak(x, a, b):
    """max − min of x over [a, b) (NaN if empty)."""
    if b <= a:
        return np.nan
    return nan_max(x, a, b) - nan_min(x, a, b)


@jit
def deviation_peak_to_peak(ref, y, a, b):
    """max − min of y − ref over [a, b) (NaN if empty)."""
    if b <= a:
        return np.nan
    hi = -np.inf
    lo = np.inf
    for i in range(a, b):
        v = y[i] - ref[i]
        if v != v:
            return np.nan
        if v > hi:
            hi = v
        if v < lo:
            lo = v
    return hi - lo


@jit
def error_std(ref, y, a, b):
    """Population standard deviation of e = ref − y over [a, b), as ``np.std`` computes it (NaN if empty)."""
    n = b - a
    if n <= 0:
        return np.nan
    e = np.empty(n)
    for i in range(n):
        e[i] = ref[a + i] - y[a + i]
    mean = pairwise_sum(e, 0, n) / n
    for i in range(n):
        d = e[i] - mean
        e[i] = d * d
    return np.sqrt(pairwise_sum(e, 0, n) / n)


@jit
def abs_error_integral(t, ref, y, a, b):
    """∫|ref − y| dt over [a, b), trapezoid rule as ``np.trapezoid`` computes it (NaN if < 2 samples)."""
    n = b - a
    if n < 2:
        return np.nan
    terms = np.empty(n - 1)
    prev = abs(ref[a] - y[a])
    for i in range(n - 1):
        cur = abs(ref[a + i + 1] - y[a + i + 1])
        terms[i] = (t[a + i + 1] - t[a + i]) * (cur + prev) / 2.0
        prev = cur
    return pairwise_sum(terms, 0, n - 1)


@jit
def ripple_factor(x, a, b):
    """(max − min) / mean|x| × 100 over [a, b), mean as ``np.mean`` (NaN if empty or mean|x| = 0)."""
    n = b - a
    if n <= 0:
        return np.nan
    mags = np.empty(n)
    for i in range(n):
        mags[i] = abs(x[a + i])
    mean_abs = pairwise_sum(mags, 0, n) / n
    if mean_abs == 0:
        return np.nan
    return (nan_max(x, a, b) - nan_min(x, a, b)) / mean_abs * 100.0


@jit
def window_range(t, t_lo, t_hi):
    """[a, b): the samples with t_lo <= t <= t_hi of an increasing t (np.searchsorted left / right)."""
    return np.searchsorted(t, t_lo, side="left"), np.searchsorted(t, t_hi, side="right")


@jit
def plan_metrics(t, omega_ref, omega, i_q, T_e, plan, out):
    """Every time-domain metric the plan's windows ask for, into out (14 values, METRIC_KEYS order).

    Windows run in order, so a later window's value of a key replaces an earlier one's. A requested metric
    that is undefined, or that the window's event does not define, is NaN; a window of fewer than 2 samples
    gives NaN for all it asks. The spectral ones (phase lag, THD) are left as they are (computed in Python).
    Signals a window does not ask for may be empty arrays.
    """
    for w in range(plan.shape[0]):
        row = plan[w]
        a, b = window_range(t, row[PLAN_T_LO], row[PLAN_T_HI])
        for k in range(N_METRICS):
            if row[PLAN_FLAGS + k] == 0.0 or k in SPECTRAL:
                continue
            v = np.nan
            if b - a >= 2:
                event = row[PLAN_EVENT]
                if k == IQ_PEAK:
                    v = abs_peak(i_q, a, b)
                elif k == IQ_RIPPLE:
                    v = peak_to_peak(i_q, a, b)
                elif k == SPEED_RIPPLE:
                    v = deviation_peak_to_peak(omega_ref, omega, a, b)
                elif k == TRACKING_STD:
                    v = error_std(omega_ref, omega, a, b)
                elif k == IAE:
                    v = abs_error_integral(t, omega_ref, omega, a, b)
                elif k == TORQUE_RIPPLE:
                    v = ripple_factor(T_e, a, b)
                elif event == EVENT_SPEED_STEP and k in (OVERSHOOT, RISE, SETTLING):
                    e = first_at_or_after(t, a, b, row[PLAN_T_AFTER])
                    y0, y1 = row[PLAN_Y_INITIAL], row[PLAN_Y_FINAL]
                    if k == OVERSHOOT:
                        v = overshoot(t, omega, e, b, y0, y1)
                    elif k == RISE:
                        v = rise_time(t, omega, e, b, y0, y1, 0.1, 0.9)
                    else:
                        v = settling_time(t, omega, e, b, y0, y1, row[PLAN_SETTLING_BAND], row[PLAN_T_EVENT])
                elif event == EVENT_LOAD_STEP and k in (DROP, DROP_PCT, RECOVERY):
                    e = first_at_or_after(t, a, b, row[PLAN_T_AFTER])
                    ref = row[PLAN_OMEGA_REF]
                    if k == RECOVERY:
                        v = recovery_time(t, omega, e, b, ref, row[PLAN_RECOVERY_BAND], row[PLAN_T_EVENT])
                    else:
                        v = speed_drop(omega, e, b, ref, row[PLAN_DIRECTION])
                        if k == DROP_PCT:
                            v = np.nan if ref == 0 else v / abs(ref) * 100.0
            out[k] = v


@jit_inline
def drive_metrics(i, values, signal_rows, plans, live, out):
    """:func:`plan_metrics` of drive i of a batch (see :func:`batch_metrics`), if it is live."""
    if not live[i]:
        return
    rows = values[i]
    t = rows[signal_rows[0]]
    omega_ref = rows[signal_rows[1]] if signal_rows[1] >= 0 else t
    omega = rows[signal_rows[2]] if signal_rows[2] >= 0 else t
    i_q = rows[signal_rows[3]] if signal_rows[3] >= 0 else t
    T_e = rows[signal_rows[4]] if signal_rows[4] >= 0 else t
    plan_metrics(t, omega_ref, omega, i_q, T_e, plans[i], out[i])


@jit_parallel
def batch_metrics(values, signal_rows, plans, live, out):
    """:func:`plan_metrics` for every live drive of a batch, in parallel over drives.

    ``values`` is (drives, signals, samples) float64 (a batch's kept samples, host.sweep.batch);
    ``signal_rows`` gives the rows of t, ω*, ω, i_q and T_e in it (−1: absent, never read); ``plans`` is
    (drives, windows, PLAN_WIDTH); ``out`` (drives, 14) is written for the drives with ``live[i]`` true.
    """
    for i in numba.prange(values.shape[0]):
        drive_metrics(i, values, signal_rows, plans, live, out)


@jit_nogil
def batch_metrics_serial(values, signal_rows, plans, live, out):
    """:func:`batch_metrics` on the calling thread alone (the GIL released)."""
    for i in range(values.shape[0]):
        drive_metrics(i, values, signal_rows, plans, live, out)
