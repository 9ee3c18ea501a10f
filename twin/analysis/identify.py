"""Least-squares identification of the analytic model's parameters from a logged run.

The model (Eqs. (1)-(2) as :mod:`twin.core.equations` implements them) is linear in its parameters::

    a1 theta_ddot + m l^2 psi_dot^2 s c   = Kpp V_p + Kpy V_y - G cos(theta) - Ksp theta - Dp theta_dot
    b1 psi_ddot   - 2 m l^2 psi_dot theta_dot s c = Kyp V_p + Kyy V_y - Dy psi_dot

with ``G = m g l_cm``, ``a1 = Jp + m l^2``, ``b1 = Jy + m l^2 cos^2(theta)``, ``s c = sin cos``.

**Scale.** Multiplying every parameter by the same number leaves the motion unchanged, so motion
alone identifies only ratios (``K/a1``, ``Dp/a1``, ``Ksp/a1``, ``G/a1``; ``K/b1``, ``Dy/b1``). The
scale is fixed by the inertias of a prior parameter set (default ``quanser``, the manufacturer's
published values, which are the same for every AERO; gains and frictions vary unit to unit): the
left-hand sides use the prior's ``a1`` and ``b1``, and the fit gives K, Dp, Dy, Ksp and G in
physical units. Their confidence intervals are therefore *given those inertias*; the ratios, which
need no prior, are reported too. The tiny ``m l^2`` velocity-product terms (``m l^2 / Jp = 2e-4``
for the paper set, zero for Quanser's) are taken from the prior and moved to the left.

**Signals.** Only what a real AERO logs is used: the measured angles (``meas_theta``,
``meas_psi``: encoder counts on hardware) and the applied voltages (``v_p``, ``v_y``). Angles,
rates and accelerations come from one non-causal Gaussian kernel and its first and second
derivatives (standard deviation ``smoothing_s``), and every regressor is smoothed by the same
kernel, so a linear model holds exactly for the smoothed signals (filtering commutes with the
linear terms) and smoothing adds no bias of its own. The voltage held over ``[t_k, t_k+1)`` is
centred on ``t_k + dt/2``; the regressor at ``t_k`` is the mean of the voltages before and after it.
Samples closer to either end than the kernel's half-width (4 sigma) are dropped.

**Estimator.** In a closed loop the voltages contain the fed-back sensor noise, which is correlated
with the noise of the differentiated angles: ordinary least squares is then biased (on the sysid
run with realistic sensors Dp comes out 7 % (PID) to 10 % (LQR) low). When the log holds the known excitation
(``ctrl.exc_p``, ``ctrl.exc_y``, recorded by :class:`twin.sim.excitation.ExcitedController`), the fit
is two-stage least squares with instruments built from the signals known without noise (the
excitation and the references, each through a bank of causal low-passes, plus a constant): they
are independent of the sensor noise, so the estimates are consistent. Without them (a log of some
other run) it falls back to ordinary least squares and says so.

**Confidence intervals.** The covariance of the estimates is the heteroskedasticity- and
autocorrelation-consistent (Newey-West, Bartlett weights) estimate from the residuals, with a lag
window of the kernel's full width: the residuals of smoothed signals are correlated over that
span, and the naive ``s^2 (X'X)^-1`` understates the intervals several times over (docs/validation.md,
"Intervals", has the sysid run's ratios). Intervals are 95 % (±1.96 standard errors).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from twin.core import params as paramsets
from twin.core.equations import inertia
from twin.core.errors import UserError
from twin.core.recording import Recording

#: Channels a log must have (measured angles, applied voltages, time).
REQUIRED = ("t", "meas_theta", "meas_psi", "v_p", "v_y")
#: The generalized disturbance torque a simulated run logs (N m, over each control period).
DISTURBANCE = ("dist_p", "dist_y")
#: Signals known without noise (the excitation the controller added, the references): when the log
#: has the excitation, these make the instruments.
KNOWN_SIGNALS = ("ctrl.exc_p", "ctrl.exc_y", "ref_theta", "ref_psi")
#: Default standard deviation of the smoothing kernel, s. The second derivative of a quantized
#: angle (3.1e-3 rad per pitch count) is noise of order ``q / sigma^2``, so a wider kernel fits the
#: sysid run far better (docs/validation.md, "Signals", has the R^2 at 40 and 20 ms and the commands).
#: The kernel passes 88 % of a 2 Hz tone (exp(-(2 pi f sigma)^2 / 2)), and since regressors and
#: accelerations are smoothed alike the attenuation costs information, not accuracy.
SMOOTHING_S = 0.04
Z95 = 1.959963984540054

#: Fitted parameters per axis, in regressor order, with units.
PITCH_TERMS = (("Kpp", "N m/V"), ("Kpy", "N m/V"), ("G", "N m"), ("Ksp", "N m/rad"), ("Dp", "N m s/rad"))
YAW_TERMS = (("Kyp", "N m/V"), ("Kyy", "N m/V"), ("Dy", "N m s/rad"))


@dataclass(frozen=True)
class Estimate:
    """One fitted number with its 95 % confidence half-width."""

    value: float
    ci95: float
    unit: str

    @property
    def rel_ci95(self) -> float:
        """Half-width over |value| (inf for a zero estimate)."""
        return self.ci95 / abs(self.value) if self.value != 0 else math.inf

    def to_dict(self) -> dict:
        return {"value": self.value, "ci95": self.ci95, "unit": self.unit}


@dataclass
class Fit:
    """What :func:`identify` found.

    Attributes
    ----------
    params : ParamSet
        The fitted set (loadable by the twin and the controllers once saved).
    estimates : dict of Estimate
        ``Kpp, Kpy, G, Ksp, Dp, Kyp, Kyy, Dy`` in physical units, given the prior's inertias.
    ratios : dict of Estimate
        The same over the inertia of their axis (``Kpp/a1`` ...), 1/s^2 units; prior-free.
    prior : ParamSet
        Where the inertias, mass, gravity, arms came from.
    samples : int
        Samples used per axis.
    smoothing_s : float
    residual_rms : dict
        RMS residual acceleration per axis, rad/s^2 (the left-hand side over the inertia).
    r2 : dict
        Coefficient of determination per axis.
    method : str
        Ordinary least squares or instrumental variables, and with what.
    notes : list of str
        What was adjusted to make a valid parameter set (a negative stiffness or offset set to 0).
    """

    params: paramsets.ParamSet
    estimates: dict
    ratios: dict
    prior: paramsets.ParamSet
    samples: int
    smoothing_s: float
    residual_rms: dict
    r2: dict
    method: str
    notes: list = field(default_factory=list)

    def to_dict(self) -> dict:
        return {"estimates": {k: e.to_dict() for k, e in self.estimates.items()},
                "ratios": {k: e.to_dict() for k, e in self.ratios.items()}, "prior": self.prior.name,
                "samples": self.samples, "smoothing_s": self.smoothing_s, "residual_rms_rad_s2": self.residual_rms,
                "r2": self.r2, "method": self.method, "notes": list(self.notes)}


# -- smoothing and differentiation ---------------------------------------------------------------
@dataclass(frozen=True)
class SmoothingKernel:
    """A sampled Gaussian and its first two derivatives as correlation weights, exact on quadratics.

    ``smooth @ x[k-J:k+J+1]`` is the smoothed value at ``k``; ``d1`` and ``d2`` give the first and
    second derivatives of the smoothed signal (normalized so that they return 1 and 2 on ``t`` and
    ``t^2`` about the centre, and 0 on a constant).
    """

    smooth: np.ndarray
    d1: np.ndarray
    d2: np.ndarray

    @property
    def half_width(self) -> int:
        return (len(self.smooth) - 1) // 2

    @classmethod
    def gaussian(cls, sigma_s: float, dt: float) -> "SmoothingKernel":
        half = max(2, int(math.ceil(4.0 * sigma_s / dt)))
        tau = np.arange(-half, half + 1) * dt
        g = np.exp(-0.5 * (tau / sigma_s) ** 2)
        w0 = g / g.sum()
        w1 = tau * g
        w1 = w1 / (w1 @ tau)
        w2 = (tau**2 - (tau**2 @ g) / g.sum()) * g
        w2 = 2.0 * w2 / (w2 @ tau**2)
        return cls(w0, w1, w2)

    def apply(self, weights: np.ndarray, x: np.ndarray) -> np.ndarray:
        """``weights`` correlated with ``x`` over the samples where the kernel fits (length ``n - 2J``)."""
        return np.convolve(x, weights[::-1], mode="valid")


def causal_lowpass(x: np.ndarray, tau_s: float, dt: float, order: int = 1) -> np.ndarray:
    """``x`` through ``order`` cascaded first-order low-passes of time constant ``tau_s`` (causal, FFT)."""
    n = len(x)
    m = int(math.ceil(12.0 * tau_s / dt)) + 1
    h = np.exp(-np.arange(m) * dt / tau_s)
    h /= h.sum()
    size = 1 << int(math.ceil(math.log2(n + m)))
    H = np.fft.rfft(h, size)
    y = np.asarray(x, dtype=float)
    for _ in range(order):
        y = np.fft.irfft(np.fft.rfft(y, size) * H, size)[:n]
    return y


#: Time constants of the instrument filter bank, s: from faster than the closed loop to slower
#: than the slowest tone, so that the bank spans the loop's response to the known signals.
INSTRUMENT_TAUS_S = tuple(float(x) for x in np.geomspace(0.03, 10.0, 8))


def instrument_bank(signals: list[np.ndarray], dt: float) -> np.ndarray:
    """A constant, each known signal, and each through first- and second-order low-passes (taus: INSTRUMENT_TAUS_S)."""
    cols = [np.ones(len(signals[0]))]
    for x in signals:
        cols.append(x)
        for tau in INSTRUMENT_TAUS_S:
            for order in (1, 2):
                cols.append(causal_lowpass(x, tau, dt, order))
    return np.column_stack(cols)


# -- least squares with autocorrelation-consistent covariance ------------------------------------
class Projection:
    """Orthogonal projection on the column span of instruments ``Z`` (n x q, n >> q).

    Through the eigen-decomposition of the scaled Gram matrix, directions with eigenvalues below
    ``1e-12`` of the largest dropped (the low-pass bank is nearly collinear; dropping a direction
    that carries nothing changes no estimate). Costs one ``q x q`` decomposition instead of a QR of
    the tall matrix.
    """

    def __init__(self, Z: np.ndarray):
        zs = np.sqrt(np.mean(Z**2, axis=0))
        zs[zs == 0] = 1.0
        self._Z = Z / zs
        lam, V = np.linalg.eigh(self._Z.T @ self._Z)
        keep = lam > 1e-12 * lam.max()
        self._W = V[:, keep] / np.sqrt(lam[keep])
        self.rank = int(keep.sum())

    def __call__(self, X: np.ndarray) -> np.ndarray:
        ZW = self._Z @ self._W
        return ZW @ (ZW.T @ X)


def linear_fit(y: np.ndarray, X: np.ndarray, lags: int, project: Projection | None = None):
    """Least squares of ``y`` on ``X`` (or two-stage least squares with an instrument projection),
    with the Newey-West covariance (Bartlett weights up to ``lags``).

    With instruments, ``X`` is first projected on their span (``X_hat``) and
    ``beta = (X_hat' X)^-1 X_hat' y``: consistent when the instruments are uncorrelated with the
    equation's noise even if ``X`` is not (a closed loop feeds the measurement noise back into the
    voltages).

    Returns
    -------
    beta : ndarray, shape (p,)
    cov : ndarray, shape (p, p)
    residual : ndarray, shape (n,)
    """
    scale = np.sqrt(np.mean(X**2, axis=0))
    scale[scale == 0] = 1.0
    Xs = X / scale
    Xh = Xs if project is None else project(Xs)
    bread = np.linalg.inv(Xh.T @ Xs)
    beta_s = bread @ (Xh.T @ y)
    resid = y - Xs @ beta_s
    u = Xh * resid[:, None]
    S = u.T @ u
    for lag in range(1, lags + 1):
        w = 1.0 - lag / (lags + 1.0)
        G = u[lag:].T @ u[:-lag]
        S += w * (G + G.T)
    cov_s = bread @ S @ bread.T
    return beta_s / scale, cov_s / np.outer(scale, scale), resid


# -- the fit -------------------------------------------------------------------------------------
def _channels(rec: Recording, where: str) -> tuple[float, dict]:
    missing = [c for c in REQUIRED if c not in rec]
    if missing:
        raise UserError(f"{where}: the log has no channel {', '.join(missing)} (needs measured angles and applied "
                        f"voltages: {', '.join(REQUIRED)}).")
    t = np.asarray(rec["t"], dtype=float)
    if len(t) < 3:
        raise UserError(f"{where}: the log holds {len(t)} samples, too few to fit anything.")
    dt = np.diff(t)
    step = float(np.median(dt))
    if not step > 0 or np.max(np.abs(dt - step)) > 1e-6 * step + 1e-12:
        raise UserError(f"{where}: the samples are not evenly spaced in time (steps from {dt.min():.6g} to "
                        f"{dt.max():.6g} s); identification needs a fixed control period.")
    data = {c: np.asarray(rec[c], dtype=float) for c in REQUIRED}
    for c in DISTURBANCE:
        if c in rec:         # a simulated run's own disturbance torque: known, so it is not fitted
            data[c] = np.nan_to_num(np.asarray(rec[c], dtype=float))
    for c, v in data.items():
        if not np.isfinite(v).all():
            raise UserError(f"{where}: channel '{c}' has non-finite values.")
    return step, data


def identify(rec: Recording, prior: paramsets.ParamSet | None = None, smoothing_s: float = SMOOTHING_S,
             where: str = "log", t_start: float | None = None, t_end: float | None = None) -> Fit:
    """Fit Kpp, Kpy, Kyp, Kyy, Dp, Dy, Ksp and the gravity term G to a recording.

    Parameters
    ----------
    rec : Recording
        A run (from memory or an MCAP log) with the channels of :data:`REQUIRED`.
    prior : ParamSet, optional
        Fixes the scale (inertias) and supplies m, g, r_p, r_y (and v_max unless the log's metadata
        has it). Default ``quanser``.
    smoothing_s : float
        Standard deviation of the smoothing kernel, s.
    where : str
        Name of the log, for error messages and sources.
    t_start, t_end : float, optional
        Use only this time window, s.

    Raises
    ------
    UserError
        Missing channels, uneven sampling, too short a log, or an input that does not excite the
        model (a rank-deficient regression).
    """
    prior = prior or paramsets.load("quanser")
    if not (math.isfinite(smoothing_s) and smoothing_s > 0):
        raise UserError(f"smoothing must be a positive number of seconds, got {smoothing_s}.")
    dt, d = _channels(rec, where)
    for name, x in (("--from", t_start), ("--to", t_end)):
        if x is not None and not math.isfinite(x):
            raise UserError(f"{where}: {name} must be a finite time in seconds, got {x}.")
    t0, t1 = float(d["t"][0]), float(d["t"][-1])
    lo = t0 if t_start is None else max(t0, t_start)
    hi = t1 if t_end is None else min(t1, t_end)
    if (t_start is not None or t_end is not None) and not lo < hi:
        asked = " ".join(f"{name} {x:g} s" for name, x in (("--from", t_start), ("--to", t_end)) if x is not None)
        raise UserError(f"{where}: the window {asked} holds no samples (the log runs from {t0:g} to {t1:g} s); "
                        "give --from before --to, both within the log.")
    sel = np.ones(len(d["t"]), dtype=bool)
    if t_start is not None:
        sel &= d["t"] >= t_start
    if t_end is not None:
        sel &= d["t"] <= t_end
    d = {k: v[sel] for k, v in d.items()}
    kern = SmoothingKernel.gaussian(smoothing_s, dt)
    J = kern.half_width
    n = len(d["t"])
    if n < 2 * J + 50:
        raise UserError(f"{where}: {n} samples ({n * dt:.3g} s) are too few for a smoothing kernel of "
                        f"±{J * dt:.3g} s; log a longer run (a minute or more) or smooth less.")

    def mid(v):  # the held voltage centred on the sample instants
        return 0.5 * (v + np.concatenate(([v[0]], v[:-1])))

    th, ps = d["meas_theta"], d["meas_psi"]
    vp, vy = mid(d["v_p"]), mid(d["v_y"])
    S = lambda x: kern.apply(kern.smooth, x)  # noqa: E731
    th_s = S(th)
    thd, psd = kern.apply(kern.d1, th), kern.apply(kern.d1, ps)
    thdd, psdd = kern.apply(kern.d2, th), kern.apply(kern.d2, ps)
    ml2 = prior.m * prior.l_cm**2
    a1, b1 = inertia(prior, th_s)
    sc = np.sin(th_s) * np.cos(th_s)
    y_p = a1 * thdd + ml2 * psd**2 * sc
    X_p = np.column_stack([S(vp), S(vy), -S(np.cos(th)), -th_s, -thd])
    y_y = b1 * psdd - 2.0 * ml2 * psd * thd * sc
    known_disturbance = all(c in d for c in DISTURBANCE) and any(np.any(d[c] != 0) for c in DISTURBANCE)
    if known_disturbance:
        # the log says which torque the plant added: it is part of the model's right-hand side, not of the fit
        y_p = y_p - S(mid(d["dist_p"]))
        y_y = y_y - S(mid(d["dist_y"]))
    X_y = np.column_stack([S(vp), S(vy), -psd])
    for name, X in (("pitch", X_p), ("yaw", X_y)):
        if np.linalg.matrix_rank(X / np.sqrt(np.mean(X**2, axis=0) + 1e-300)) < X.shape[1]:
            raise UserError(f"{where}: the {name} regressors are linearly dependent (the run does not excite "
                            f"both voltages independently); log a sysid run ('aero-twin run --scenario sysid').")
    known = [c for c in KNOWN_SIGNALS if c in rec]
    known = [c for c in known if np.ptp(np.asarray(rec[c])[sel]) > 0]
    if any(c.startswith("ctrl.exc") for c in known):
        Z = Projection(instrument_bank([np.asarray(rec[c], dtype=float)[sel] for c in known], dt)[J:-J])
        method = (f"instrumental variables (two-stage least squares on {Z.rank} instrument directions: a constant and "
                  f"{', '.join(known)}, each through a bank of causal low-passes)")
    else:
        Z = None
        method = ("ordinary least squares (the log has no known excitation channel ctrl.exc_p/ctrl.exc_y; in a closed "
                  "loop the fed-back sensor noise may bias the estimates)")
    lags = 2 * J
    beta_p, cov_p, res_p = linear_fit(y_p, X_p, lags, Z)
    beta_y, cov_y, res_y = linear_fit(y_y, X_y, lags, Z)
    est, ratios = {}, {}
    for (name, unit), b, var in zip(PITCH_TERMS, beta_p, np.diag(cov_p)):
        est[name] = Estimate(float(b), float(Z95 * math.sqrt(var)), unit)
    for (name, unit), b, var in zip(YAW_TERMS, beta_y, np.diag(cov_y)):
        est[name] = Estimate(float(b), float(Z95 * math.sqrt(var)), unit)
    a1_0, b1_0 = (float(v) for v in inertia(prior, 0.0))
    for (name, unit), _ in zip(PITCH_TERMS, beta_p):
        e = est[name]
        ratios[f"{name}/a1"] = Estimate(e.value / a1_0, e.ci95 / a1_0, f"({unit})/(kg m^2)")
    for (name, unit), _ in zip(YAW_TERMS, beta_y):
        e = est[name]
        ratios[f"{name}/b1"] = Estimate(e.value / b1_0, e.ci95 / b1_0, f"({unit})/(kg m^2)")
    resid = {"pitch": float(np.sqrt(np.mean((res_p / a1) ** 2))), "yaw": float(np.sqrt(np.mean((res_y / b1) ** 2)))}
    r2 = {"pitch": float(1 - np.sum(res_p**2) / np.sum((y_p - y_p.mean()) ** 2)),
          "yaw": float(1 - np.sum(res_y**2) / np.sum((y_y - y_y.mean()) ** 2))}
    v_max = float(rec.meta.get("v_max", prior.v_max)) if isinstance(rec.meta, dict) else prior.v_max
    fitted, notes = _paramset(est, prior, where, smoothing_s, len(y_p), v_max)
    if known_disturbance:
        notes.append("the log's disturbance torque (dist_p, dist_y) was taken as known and removed before the fit.")
    return Fit(fitted, est, ratios, prior, len(y_p), smoothing_s, resid, r2, method, notes)


def _ci_text(e: Estimate) -> str:
    text = f"95 % CI ±{e.ci95:.3g} {e.unit}"
    return f"{text} ({100 * e.rel_ci95:.2g} %)" if e.value else text


def _paramset(est: dict, prior: paramsets.ParamSet, where: str, smoothing_s: float, n: int,
              v_max: float) -> tuple[paramsets.ParamSet, list]:
    """The fitted numbers as a valid ParamSet with a source for each field."""
    scale = f"given Jp = {prior.Jp:g}, Jy = {prior.Jy:g} kg m^2 of the prior set '{prior.name}'"
    src = {k: f"prior set '{prior.name}': {prior.sources.get(k, '')}".rstrip(": ") for k in paramsets.FIELDS}
    for k in ("Jp", "Jy"):
        src[k] = (f"fixed from the prior set '{prior.name}' (it sets the scale of the fit: motion gives only ratios): "
                  f"{prior.sources.get(k, '')}").rstrip(": ")
    notes = []
    values = prior.values()
    for k in ("Kpp", "Kpy", "Kyp", "Kyy", "Dp", "Dy", "Ksp"):
        e = est[k]
        values[k] = e.value
        src[k] = f"fitted by aero-twin identify from {where}, {_ci_text(e)}, {scale}"
    for k in ("Dp", "Dy", "Ksp"):
        if values[k] < 0:
            e = est[k]
            verdict = ("the value is significantly negative, so the model does not fit this axis well"
                       if abs(e.value) > e.ci95 else "it is not significantly different from 0")
            notes.append(f"{k} came out {e.value:.3g} ± {e.ci95:.3g} {e.unit}; set to 0 (a parameter set admits no "
                         f"negative value); {verdict}.")
            values[k] = 0.0
            src[k] += f"; fitted {e.value:.3g}, set to 0 (must not be negative)"
    G = est["G"]
    l_cm = G.value / (prior.m * prior.g)
    if l_cm < 0:
        notes.append(f"the gravity term G = m g l_cm came out {G.value:.3g} ± {G.ci95:.3g} N m; l_cm set to 0 "
                     f"(the model puts the centre of mass on the +x side of the pivot).")
        l_cm = 0.0
    values["l_cm"] = l_cm
    src["l_cm"] = (f"from the gravity term G = m g l_cm fitted by aero-twin identify from {where} "
                   f"(G = {G.value:.3g} N m, {_ci_text(G)}), with m = {prior.m:g} kg and g = {prior.g:g} m/s^2 of "
                   f"the prior set '{prior.name}'" + ("; negative, set to 0" if G.value < 0 else ""))
    values["v_max"] = v_max
    src["v_max"] = f"from the log {where}" if v_max != prior.v_max else src["v_max"]
    desc = (f"Fitted by aero-twin identify from {where} ({n} samples per axis, smoothing sigma "
            f"{smoothing_s * 1e3:g} ms); "
            f"the scale is fixed by the inertias of '{prior.name}' (motion alone gives only ratios)")
    try:
        p = paramsets.ParamSet(name=f"fitted-{Path(where).stem}", description=desc, sources=src, **values)
        paramsets.validate(p, where=f"the set fitted from {where}")
    except UserError as exc:
        raise UserError(f"the fit does not make a valid parameter set: {exc}") from None
    return p, notes


def write(fit: Fit, path: str | Path) -> None:
    """Save the fitted set as TOML that :func:`twin.core.params.load` accepts."""
    paramsets.save(fit.params, path)


def errors_against(fit: Fit, truth: paramsets.ParamSet) -> dict:
    """Relative error of each fitted parameter against a known set (for tests and the docs)."""
    out = {}
    for k in ("Kpp", "Kpy", "Kyp", "Kyy", "Dp", "Dy", "Ksp"):
        ref = getattr(truth, k)
        out[k] = (fit.estimates[k].value - ref) / ref if ref else fit.estimates[k].value
    return out
