"""The analytic model (Eqs. (1)-(2)) against the MuJoCo physics: where they agree, and by how much not.

Four parts, each computed from runs made here, none from stored numbers:

1. **Instantaneous** (:func:`twin.analysis.model_terms.instantaneous`): at random states and voltages, MuJoCo's acceleration
   (``mj_forward``'s ``qacc``) against :func:`twin.core.equations.accel`, split into the mass matrix
   (``mj_fullM`` against ``diag(a1, b1)``), the bias forces (``qfrc_passive - qfrc_bias`` against
   ``(a2, b2)``) and the input map (actuator moments, which include the gear, times the actuator
   gain, against ``K``). Each sample is also taken at zero pitch, where the two must agree to
   round-off.
2. **Trajectories** (:func:`trajectories`): the same voltage profiles (steps, chirps) through both
   plants, compared point by point, and the time step halved twice (1, 0.5, 0.25 ms) to measure
   each plant's convergence order against its own finest step; plus the paper's closed-loop Cases
   I-III through :func:`twin.sim.experiment.run_scenario` on both plants.
3. **Limits** (:func:`limits`): where the analytic model stops describing the physics: the rotor
   geometry away from zero pitch, rotor lag, encoder quantization, the stiffness of Quanser's set.
4. **Report**: :func:`twin.present.validation_report.write_report` writes ``report.json``, ``report.md`` and
   PNG figures from the returned :class:`Validation` (this module writes nothing).

The one structural difference. The rotors sit on the beam, so their reaction and thrust torques
about the vertical (yaw) axis are the beam-frame torques times ``cos(theta)``; the paper's Eq. (3)
uses ``K @ V`` at every pitch. The pitch row is exact at every angle (the pitch axis turns with the
beam). :func:`accel_rotor_geometry` is the analytic model with that factor put back: MuJoCo must
match it to round-off everywhere, which shows the factor is the whole difference.

Relative errors, per sample. The acceleration: ``|a_mj - a_an| / |s|`` (2-norms over the two
axes), where ``s = ((|u_p| + |a2|) / a1, (|u_y| + |b2|) / b1)`` is the size of the terms that make
up each acceleration (``u = K V``); dividing by ``|a_an|`` itself would blow up wherever the input
torque happens to cancel the bias forces (that ratio is also reported, as
``max_rel_error_vs_accel_norm``). With this scale the yaw part of the error is at most
``1 - cos(theta)``. The mass matrix: Frobenius norm of the difference over that of ``diag(a1,
b1)``; the bias forces and each row of the input map: 2-norm of the difference over that of the
analytic value.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from twin.analysis.model_terms import accel_rotor_geometry, instantaneous, yaw_torque_ratio
from twin.core import equations as analytic
from twin.core import params as paramsets
from twin.core.reference import AxisSignal, Reference
from twin.core.units import deg, rad
from twin.plants.analytic import AnalyticPlant
from twin.plants.plant_registry import PLANT_KINDS, make_plant
from twin.plants.sensors import AERO_ENCODER_COUNTS, Realism
from twin.sim import scenarios
from twin.sim.excitation import Chirp, ExcitedController, OpenLoopController, Steps
from twin.sim.experiment import run_scenario
from twin.sim.loop import run_loop

# -- thresholds, each with its reason ------------------------------------------------------------
#: Acceptance of the MuJoCo model against Eqs. (1)-(2): agreement at zero pitch, relative.
ZERO_PITCH_TOL = 1e-9
#: Same standard for every term that the derivation says is exact at every pitch (mass matrix,
#: bias forces, pitch row of the input map, yaw row after the cos(theta) factor).
TERM_TOL = 1e-9
#: MuJoCo against the analytic model with the rotor geometry, along a 10 s trajectory: both are
#: RK4 with the same step, so anything above round-off accumulated over 1e4 steps is a modelling
#: difference. rad.
GEOMETRY_TRAJECTORY_TOL_RAD = 1e-9
#: A plant at 1 ms has converged in time step when it is within this of its own 0.25 ms run, rad
#: (a thousandth of the pitch encoder's resolution, 3.1e-3 rad).
CONVERGED_TOL_RAD = 1e-6
#: Below this, differences between step sizes are round-off and carry no convergence order, rad.
ROUND_OFF_FLOOR_RAD = 1e-12
#: The analytic model "describes the physics" of an effect while the effect changes the response
#: by less than this fraction of the motion's peak (or, for torques, of the analytic torque).
MODEL_TOLS = (0.01, 0.05)
#: Closed-loop Cases I-III: the analytic plant stands in for MuJoCo when their angles differ by
#: less than one count of the AERO's pitch encoder, RMS, deg (360/2048: what the hardware resolves).
CLOSED_LOOP_RMS_TOL_DEG = 360.0 / AERO_ENCODER_COUNTS[0]

PHYSICS_STEPS_S = (1e-3, 5e-4, 2.5e-4)
CONTROL_PERIOD_S = 1e-3


# == 2. trajectories =============================================================================

class LevelHold:
    """A decoupling PD about level, with gravity compensation, for profiles on a plant without stiffness.

    ``u = (a1 (-kp theta - kd theta_dot) + m g l_cm cos(theta), b1 (-kp psi - kd psi_dot))``,
    ``V = K^-1 u``, with the plant's own parameters (this is a test fixture for validation, not a
    controller of the project). Natural frequency ``omega`` rad/s, critically damped.
    """

    name = "levelhold"

    def __init__(self, p: paramsets.ParamSet, omega: float = 1.5):
        self.p = p
        self.kp, self.kd = omega * omega, 2.0 * omega
        self._K_inv = np.linalg.inv(p.K)

    def reset(self) -> None:
        pass

    def update(self, t, measurement, reference) -> np.ndarray:
        (th, ps), (thd, psd) = measurement.angles, measurement.rates
        a1, b1 = analytic.inertia(self.p, th)
        u = np.array([a1 * (-self.kp * th - self.kd * thd) + self.p.m * self.p.g * self.p.l_cm * math.cos(th),
                      b1 * (-self.kp * ps - self.kd * psd)])
        return self._K_inv @ u

    def internals(self) -> dict:
        return {}

    def config_dict(self) -> dict:
        return {"controller": self.name, "kp": self.kp, "kd": self.kd}


class RotorGeometryPlant(AnalyticPlant):
    """The analytic plant with the rotors' yaw torque times cos(theta) (:func:`accel_rotor_geometry`), RK4."""

    name = "analytic+geometry"

    def _advance(self, volts, tau, n_steps):
        # RK4 of twin.core.equations (rk4_lanes) on the variant model: the rotors' yaw torque turns
        # with the beam (times cos(theta)), the disturbance does not.
        p = self.params
        (rp, ry), (tp, ty) = analytic.torques(p, *volts.tolist()), tau.tolist()

        def geometry(p, th, thd, psd, up, uy, lane):
            return analytic.accel_lanes(p, th, thd, psd, rp + tp, ry * lane.cos(th) + ty, lane)

        x = tuple(self._x.tolist())
        for _ in range(n_steps):
            x = analytic.rk4_lanes(p, x, 0.0, 0.0, self.physics_dt, accel=geometry)
        self._x = np.array(x)

    def _accel(self):
        return accel_rotor_geometry(self.params, self._x, self._volts, self._tau)


@dataclass(frozen=True)
class Profile:
    """A voltage profile to fly on both plants: open loop, or added to :class:`LevelHold`."""

    name: str
    params: str
    signal: object
    duration_s: float
    hold: bool = False

    def controller(self, p: paramsets.ParamSet):
        return ExcitedController(LevelHold(p), self.signal) if self.hold else OpenLoopController(self.signal)

    def describe(self) -> str:
        loop = "added to a level-holding PD" if self.hold else "open loop"
        kind = type(self.signal).__name__.lower()
        return f"{self.name}: {kind} on the {self.params} set, {loop}, {self.duration_s:g} s"


def default_profiles(duration_s: float = 10.0) -> list[Profile]:
    """Steps and a chirp, open loop on Quanser's set (its stiffness keeps pitch bounded) and added
    to a level hold on the paper's set (no stiffness: open loop, pitch would fall)."""
    d = duration_s
    steps = Steps(((0.05 * d, 6.0, 0.0), (0.3 * d, 6.0, 5.0), (0.55 * d, -5.0, 5.0), (0.8 * d, 0.0, -4.0)))
    chirp = Chirp((5.0, 4.0), 0.05, 2.0, d)
    hold_steps = Steps(((0.05 * d, 6.0, 0.0), (0.3 * d, 6.0, 5.0), (0.55 * d, -5.0, 5.0), (0.8 * d, 0.0, -4.0)))
    hold_chirp = Chirp((6.0, 5.0), 0.05, 2.0, d)
    return [Profile("quanser_steps", "quanser", steps, d), Profile("quanser_chirp", "quanser", chirp, d),
            Profile("paper_steps_hold", "paper", hold_steps, d, hold=True),
            Profile("paper_chirp_hold", "paper", hold_chirp, d, hold=True)]


ZERO_REFERENCE = Reference(AxisSignal(), AxisSignal())


def fly(profile: Profile, plant, p: paramsets.ParamSet) -> np.ndarray:
    """Run ``profile`` on ``plant``; returns (t, theta, psi, theta_dot, psi_dot) rows (true state)."""
    rec = run_loop(plant, profile.controller(p), ZERO_REFERENCE, profile.duration_s).recording
    return np.column_stack([rec.t, rec["theta"], rec["psi"], rec["theta_dot"], rec["psi_dot"]])


def angle_errors(a: np.ndarray, b: np.ndarray) -> dict:
    """Max and RMS of the angle differences of two (t, theta, psi, ...) arrays, per axis, in deg."""
    d = a[:, 1:3] - b[:, 1:3]
    return {"max_deg": {"pitch": float(deg(np.abs(d[:, 0]).max())), "yaw": float(deg(np.abs(d[:, 1]).max()))},
            "rms_deg": {"pitch": float(deg(np.sqrt(np.mean(d[:, 0] ** 2)))),
                        "yaw": float(deg(np.sqrt(np.mean(d[:, 1] ** 2))))}}


def _max_angle_diff(a, b) -> float:
    return float(np.abs(a[:, 1:3] - b[:, 1:3]).max())


def observed_order(e_coarse: float, e_mid: float) -> float | None:
    """Convergence order from errors against the finest run of a halving sequence (h, h/2 vs h/4).

    For ``e(h) = C h^p`` the errors against ``h/4`` are ``C h^p (1 - 4^-p)`` and
    ``C (h/2)^p (1 - 2^-p)``, whose ratio is ``2^p + 1``; so ``p = log2(ratio - 1)``. None when
    either error is at round-off (:data:`ROUND_OFF_FLOOR_RAD`) or the ratio is at most 1.
    """
    if e_mid < ROUND_OFF_FLOOR_RAD or e_coarse < ROUND_OFF_FLOOR_RAD:
        return None
    r = e_coarse / e_mid
    return float(math.log2(r - 1.0)) if r > 2.0 else None


@dataclass
class ProfileResult:
    """One profile on both plants at every step size."""

    profile: Profile
    runs: dict = field(default_factory=dict)   # (plant kind, physics_dt) -> array

    def summary(self) -> dict:
        h = PHYSICS_STEPS_S
        mj, an, geo = (self.runs[("mujoco", h[0])], self.runs[("analytic", h[0])], self.runs[("geometry", h[0])])
        conv = {}
        for kind in PLANT_KINDS:
            fine = self.runs[(kind, h[-1])]
            errs = [_max_angle_diff(self.runs[(kind, hh)], fine) for hh in h[:-1]]
            conv[kind] = {"physics_dt_s": list(h[:-1]), "max_angle_error_vs_finest_rad": errs,
                          "observed_order": observed_order(errs[0], errs[1]),
                          "converged_at_1ms": bool(errs[0] <= CONVERGED_TOL_RAD)}
        diffs = [_max_angle_diff(self.runs[("mujoco", hh)], self.runs[("analytic", hh)]) for hh in h]
        changes = [abs(diffs[i] - diffs[i + 1]) for i in range(len(h) - 1)]
        conv["difference"] = {
            "physics_dt_s": list(h), "max_angle_difference_rad": diffs,
            "change_per_halving_rad": changes,
            "observed_order": observed_order(abs(diffs[0] - diffs[2]), abs(diffs[1] - diffs[2])),
            "reading": "the MuJoCo-analytic difference tends to a non-zero limit as the step shrinks: it is the "
                       "model difference (cos(theta) on the yaw input row), not integration error"
            if diffs[-1] > 100 * max(changes + [ROUND_OFF_FLOOR_RAD]) else
            "the difference is of the size of its change per halving"}
        peak = np.abs(mj[:, 1:3]).max(axis=0)
        return {"profile": self.profile.describe(), "params": self.profile.params,
                "peak_abs_angle_deg": {"pitch": float(deg(peak[0])), "yaw": float(deg(peak[1]))},
                "mujoco_vs_analytic": angle_errors(mj, an),
                "mujoco_vs_analytic_with_rotor_geometry_max_rad": _max_angle_diff(mj, geo),
                "convergence": conv}


def run_profile(profile: Profile, steps=PHYSICS_STEPS_S) -> ProfileResult:
    """Fly ``profile`` on MuJoCo and the analytic plant at every step size, and on the geometry plant at the first."""
    p = paramsets.load(profile.params)
    res = ProfileResult(profile)
    for h in steps:
        for kind in PLANT_KINDS:
            plant = make_plant(kind, p, control_period=CONTROL_PERIOD_S, physics_dt=h)
            res.runs[(kind, h)] = fly(profile, plant, p)
    geo = RotorGeometryPlant(p, control_period=CONTROL_PERIOD_S, physics_dt=steps[0])
    res.runs[("geometry", steps[0])] = fly(profile, geo, p)
    return res


#: Coarser steps at which RK4's truncation error stands above round-off, s: the control period is
#: the first, so the input is held over the same intervals at every step.
ORDER_PROBE_STEPS_S = (16e-3, 8e-3, 4e-3)


def order_probe(profile: Profile, steps=ORDER_PROBE_STEPS_S) -> dict:
    """Each plant's observed convergence order at steps coarse enough for it to show (:data:`ORDER_PROBE_STEPS_S`)."""
    p = paramsets.load(profile.params)
    out = {"profile": profile.describe(), "control_period_s": steps[0], "physics_dt_s": list(steps)}
    for kind in PLANT_KINDS:
        runs = [fly(profile, make_plant(kind, p, control_period=steps[0], physics_dt=h), p) for h in steps]
        errs = [_max_angle_diff(r, runs[-1]) for r in runs[:-1]]
        out[kind] = {"max_angle_error_vs_finest_rad": errs, "observed_order": observed_order(errs[0], errs[1])}
    return out


def closed_loop_cases(cases=("case1", "case2", "case3"), controller: str = "learning",
                      duration: float | None = None) -> dict:
    """The scenarios on both plants through :func:`twin.sim.experiment.run_scenario`, compared point by point.

    Returns a dict per case with the angle errors (deg) and the recordings' true angles for plots.
    """

    out = {}
    for name in cases:
        sc = scenarios.load(name)
        runs = {kind: run_scenario(sc, controller, kind, duration=duration).recording
                for kind in PLANT_KINDS}
        arr = {k: np.column_stack([r.t, r["theta"], r["psi"], r["theta_dot"], r["psi_dot"]]) for k, r in runs.items()}
        out[name] = {"controller": controller, "params": sc.params, "duration_s": float(arr["mujoco"][-1, 0]),
                     "realistic_sensors": not sc.realism.ideal,
                     "peak_abs_pitch_deg": float(deg(np.abs(arr["mujoco"][:, 1]).max())),
                     "mujoco_vs_analytic": angle_errors(arr["mujoco"], arr["analytic"]),
                     "tracking_rms_deg": {k: {"pitch": float(deg(np.sqrt(np.mean(r["err_theta"] ** 2)))),
                                              "yaw": float(deg(np.sqrt(np.mean(r["err_psi"] ** 2))))}
                                          for k, r in runs.items()},
                     "_arrays": arr}
    return out


# == 3. limits ===================================================================================
def _relative_change(a: np.ndarray, b: np.ndarray) -> dict:
    """Max angle difference per axis over the reference run's peak excursion on that axis."""
    d = np.abs(a[:, 1:3] - b[:, 1:3]).max(axis=0)
    peak = np.maximum(np.abs(b[:, 1:3]).max(axis=0), 1e-12)
    return {"pitch": float(d[0] / peak[0]), "yaw": float(d[1] / peak[1])}


def _largest_within(xs, rel: list[dict], tol: float):
    ok = [x for x, r in zip(xs, rel) if max(r.values()) <= tol]
    if len(ok) == len(xs):
        return {"value": None, "reading": f"within {tol:.0%} over the whole range tried (up to {xs[-1]:g})"}
    first_bad = next(x for x, r in zip(xs, rel) if max(r.values()) > tol)
    good = [x for x in ok if x < first_bad]
    return {"value": good[-1] if good else None,
            "reading": f"exceeds {tol:.0%} from {first_bad:g} on"
                       + ("" if good else " (already at the smallest tried)")}


def limit_rotor_geometry(p: paramsets.ParamSet) -> dict:
    """Pitch angle at which the analytic yaw input torque is off by each of :data:`MODEL_TOLS`, measured from MuJoCo."""
    grid = np.linspace(0.0, 90.0, 901)
    ratio = yaw_torque_ratio(p, grid)
    err = 1.0 - ratio
    found = {}
    for tol in MODEL_TOLS:
        i = int(np.argmax(err > tol))
        found[f"{tol:.0%}"] = float(np.interp(tol, err[i - 1:i + 1], grid[i - 1:i + 1]))
    cos_dev = float(np.abs(ratio - np.cos(rad(grid))).max())
    return {"what": "MuJoCo's yaw input-map row over K's yaw row, against pitch (the analytic model takes 1)",
            "pitch_deg_at_error": found, "max_deviation_from_cos_theta": cos_dev,
            "at_10_deg": float(1 - np.interp(10.0, grid, ratio)), "at_30_deg": float(1 - np.interp(30.0, grid, ratio)),
            "_curve": (grid, ratio)}


def limit_rotor_lag(profile: Profile, taus=(0.002, 0.005, 0.01, 0.02, 0.05, 0.1)) -> dict:
    """A first-order rotor lag (``Realism.rotor_tau_s``) against none, on MuJoCo, per time constant.

    The analytic model has no lag; comparing the same plant with and without one isolates the lag
    from the rotor-geometry difference.
    """
    p = paramsets.load(profile.params)
    ref = fly(profile, make_plant("mujoco", p, control_period=CONTROL_PERIOD_S), p)
    rel, runs = [], {}
    for tau in taus:
        plant = make_plant("mujoco", p, control_period=CONTROL_PERIOD_S, realism=Realism(rotor_tau_s=tau))
        runs[tau] = fly(profile, plant, p)
        rel.append(_relative_change(runs[tau], ref))
    return {"what": f"{profile.describe()}: MuJoCo with a rotor lag tau against MuJoCo without; "
                    "max angle difference over the peak angle, per axis",
            "rotor_tau_s": list(taus), "relative_change": rel,
            "errors": [angle_errors(runs[t], ref) for t in taus],
            "largest_tau_within": {f"{tol:.0%}": _largest_within(list(taus), rel, tol) for tol in MODEL_TOLS},
            "_runs": (ref, runs)}


def limit_quantization(profile: Profile) -> dict:
    """The realistic sensors (2048/4096 counts, differentiated rates) in the loop of a level hold, on MuJoCo."""
    p = paramsets.load(profile.params)
    ideal = run_loop(make_plant("mujoco", p, control_period=CONTROL_PERIOD_S), profile.controller(p),
                     ZERO_REFERENCE, profile.duration_s).recording
    real = run_loop(make_plant("mujoco", p, control_period=CONTROL_PERIOD_S, realism=Realism.realistic()),
                    profile.controller(p), ZERO_REFERENCE, profile.duration_s).recording
    res = 2 * math.pi / np.asarray(AERO_ENCODER_COUNTS, dtype=float)
    meas_err = np.column_stack([real["meas_theta"] - real["theta"], real["meas_psi"] - real["psi"]])
    rate_err = np.column_stack([real["meas_theta_dot"] - real["theta_dot"], real["meas_psi_dot"] - real["psi_dot"]])
    a = np.column_stack([real.t, real["theta"], real["psi"]])
    b = np.column_stack([ideal.t, ideal["theta"], ideal["psi"]])
    rel = _relative_change(a, b)
    return {"what": f"{profile.describe()}: realistic sensors against exact ones, same MuJoCo plant",
            "resolution_deg": {"pitch": float(deg(res[0])), "yaw": float(deg(res[1]))},
            "max_angle_measurement_error_deg": {"pitch": float(deg(np.abs(meas_err[:, 0]).max())),
                                                "yaw": float(deg(np.abs(meas_err[:, 1]).max()))},
            "rms_rate_measurement_error_deg_s": {"pitch": float(deg(np.sqrt(np.mean(rate_err[:, 0] ** 2)))),
                                                 "yaw": float(deg(np.sqrt(np.mean(rate_err[:, 1] ** 2))))},
            "closed_loop_change": angle_errors(a, b), "relative_change": rel,
            "within": {f"{tol:.0%}": bool(max(rel.values()) <= tol) for tol in MODEL_TOLS},
            "_runs": (b, a)}


def limit_stiffness(profile: Profile, errors=(0.005, 0.01, 0.02, 0.05, 0.1, 0.2, 0.5, 1.0)) -> dict:
    """Quanser's set on MuJoCo against the same with Ksp short by each fraction (1: none, the paper's model)."""
    p = paramsets.load(profile.params)
    stiff_run = fly(profile, make_plant("mujoco", p, control_period=CONTROL_PERIOD_S), p)
    rel, runs = [], {}
    for e in errors:
        q = p.replace(Ksp=p.Ksp * (1.0 - e))
        runs[e] = fly(profile, make_plant("mujoco", q, control_period=CONTROL_PERIOD_S), q)
        rel.append(_relative_change(runs[e], stiff_run))
    paper = paramsets.load("paper")
    torque_at = {f"{a}_deg": {"quanser_stiffness_Nm": float(p.Ksp * rad(a)),
                              "paper_gravity_Nm": float(paper.m * paper.g * paper.l_cm * math.cos(rad(a)))}
                 for a in (0, 10, 30)}
    return {"what": f"{profile.describe()}: MuJoCo with Ksp = {p.Ksp:g} N m/rad against MuJoCo with Ksp short by a "
                    "fraction (1 = no stiffness, the paper's model); max angle difference over the peak angle",
            "stiffness_error": list(errors), "relative_change": rel,
            "errors": [angle_errors(runs[e], stiff_run) for e in errors],
            "largest_stiffness_error_within": {f"{tol:.0%}": _largest_within(list(errors), rel, tol)
                                               for tol in MODEL_TOLS},
            "without_stiffness": {"max_pitch_deg": float(deg(np.abs(runs[errors[-1]][:, 1]).max())),
                                  "max_pitch_with_stiffness_deg": float(deg(np.abs(stiff_run[:, 1]).max()))},
            "pitch_authority_Nm": float(p.authority[0]),
            "pitch_deg_where_stiffness_is_5pc_of_authority": float(deg(0.05 * p.authority[0] / p.Ksp)),
            "restoring_torque": torque_at, "_runs": (stiff_run, runs[errors[-1]])}


# == the whole validation ========================================================================
@dataclass
class Validation:
    """Everything :func:`validate` measured; :meth:`to_json` drops the arrays."""

    instant: dict
    instant_results: dict
    profiles: list
    order: dict
    closed_loop: dict
    limits: dict
    checks: list

    @property
    def passed(self) -> bool:
        return all(c["pass"] for c in self.checks)

    def to_json(self) -> dict:
        def strip(d):
            if isinstance(d, dict):
                return {k: strip(v) for k, v in d.items() if not str(k).startswith("_")}
            if isinstance(d, list):
                return [strip(v) for v in d]
            return d
        inst = dict(self.instant["paper"])
        inst["other_sets"] = {k: v for k, v in self.instant.items() if k != "paper"}
        return {"pass": self.passed, "checks": self.checks, "instantaneous": inst,
                "trajectories": {"control_period_s": CONTROL_PERIOD_S, "physics_dt_s": list(PHYSICS_STEPS_S),
                                 "profiles": [r.summary() for r in self.profiles],
                                 "order_probe": self.order,
                                 "closed_loop": strip(self.closed_loop)},
                "limits": strip(self.limits),
                "thresholds": {"zero_pitch_rel": ZERO_PITCH_TOL, "terms_rel": TERM_TOL,
                               "geometry_trajectory_rad": GEOMETRY_TRAJECTORY_TOL_RAD,
                               "converged_rad": CONVERGED_TOL_RAD, "round_off_floor_rad": ROUND_OFF_FLOOR_RAD,
                               "model_fractions": list(MODEL_TOLS), "closed_loop_rms_deg": CLOSED_LOOP_RMS_TOL_DEG}}


def _check(name: str, value, threshold, ok: bool, what: str) -> dict:
    return {"name": name, "value": value, "threshold": threshold, "pass": bool(ok), "what": what}


def make_checks(instant: dict, profiles: list, closed_loop: dict) -> list[dict]:
    """The pass/fail checks: the agreements the derivation promises. The limits are findings, not checks."""
    checks = []
    paper = instant["paper"]
    checks.append(_check("instantaneous_zero_pitch", paper["max_rel_error_at_zero_pitch"], ZERO_PITCH_TOL,
                         paper["max_rel_error_at_zero_pitch"] <= ZERO_PITCH_TOL,
                         "paper set, ideal twin: MuJoCo's qacc against Eqs. (1)-(2) at zero pitch, relative"))
    for name, res in instant.items():
        t = res["terms"]
        for key in ("mass_matrix_max_rel_error", "bias_forces_max_rel_error", "input_map_pitch_row_max_rel_error",
                    "input_map_yaw_row_vs_cos_theta_max_rel_error"):
            checks.append(_check(f"{name}.{key}", t[key], TERM_TOL, t[key] <= TERM_TOL,
                                 f"{name} set, all sampled pitch angles"))
        checks.append(_check(f"{name}.accel_vs_rotor_geometry", res["max_rel_error_against_rotor_geometry"], TERM_TOL,
                             res["max_rel_error_against_rotor_geometry"] <= TERM_TOL,
                             f"{name} set: the cos(theta) on the yaw row is the whole difference"))
    for r in profiles:
        s = r.summary()
        v = s["mujoco_vs_analytic_with_rotor_geometry_max_rad"]
        checks.append(_check(f"{r.profile.name}.trajectory_vs_rotor_geometry", v, GEOMETRY_TRAJECTORY_TOL_RAD,
                             v <= GEOMETRY_TRAJECTORY_TOL_RAD,
                             "MuJoCo against analytic+cos(theta) along the profile, rad"))
        for kind in PLANT_KINDS:
            e = s["convergence"][kind]["max_angle_error_vs_finest_rad"][0]
            checks.append(_check(f"{r.profile.name}.{kind}_converged_at_1ms", e, CONVERGED_TOL_RAD,
                                 e <= CONVERGED_TOL_RAD, "1 ms against 0.25 ms, max angle difference, rad"))
    for name, c in closed_loop.items():
        if "mujoco_vs_analytic" not in c:
            continue
        rms = max(c["mujoco_vs_analytic"]["rms_deg"].values())
        checks.append(_check(f"{name}.closed_loop_rms", rms, CLOSED_LOOP_RMS_TOL_DEG, rms <= CLOSED_LOOP_RMS_TOL_DEG,
                             f"{c['controller']} on both plants, RMS angle difference (worse axis), deg"))
    return checks


def validate(n: int = 2000, seed: int = 0, profile_duration: float = 10.0, cases=("case1", "case2", "case3"),
             case_duration: float | None = None, controller: str = "learning", progress=None) -> Validation:
    """Run the whole validation (see the module docstring).

    Parameters
    ----------
    n : int
        Instantaneous samples per parameter set.
    seed : int
    profile_duration : float
        Seconds of each open-loop profile.
    cases : sequence of str
        Closed-loop scenarios (empty to skip).
    case_duration : float, optional
        Override the scenarios' durations, s.
    controller : str
        Controller of the closed-loop cases.
    progress : callable, optional
        ``progress(text)`` before each part.
    """
    say = progress or (lambda text: None)
    instant, instant_results = {}, {}
    for name in ("paper", "quanser"):
        say(f"instantaneous comparison, {name} set, {n} samples")
        r = instantaneous(paramsets.load(name), n=n, seed=seed)
        instant_results[name] = r
        instant[name] = r.summary()
    profiles = []
    for prof in default_profiles(profile_duration):
        say(f"trajectories: {prof.describe()}, physics_dt {', '.join(f'{h * 1e3:g}' for h in PHYSICS_STEPS_S)} ms")
        profiles.append(run_profile(prof))
    by_name = {p.name: p for p in default_profiles(profile_duration)}
    say(f"convergence order at coarse steps {', '.join(f'{h * 1e3:g}' for h in ORDER_PROBE_STEPS_S)} ms")
    order = order_probe(by_name["quanser_chirp"])
    closed = {}
    if cases:
        say(f"closed loop: {', '.join(cases)} ({controller}) on both plants")
        closed = closed_loop_cases(tuple(cases), controller, case_duration)
    say("limits: rotor geometry, rotor lag, quantization, stiffness")
    limits = {"rotor_geometry": limit_rotor_geometry(paramsets.load("paper")),
              "rotor_lag": limit_rotor_lag(by_name["quanser_chirp"]),
              "quantization": limit_quantization(by_name["paper_chirp_hold"]),
              "stiffness": limit_stiffness(by_name["quanser_steps"])}
    return Validation(instant, instant_results, profiles, order, closed, limits, make_checks(instant, profiles, closed))
