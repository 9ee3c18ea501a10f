"""The report of :func:`twin.analysis.validate.validate`: ``report.json``, ``report.md`` and its figures.

The validation computes (:mod:`twin.analysis.validate` returns a :class:`~twin.analysis.validate.Validation`);
this module writes: the JSON document (``Validation.to_json`` plus the figure list), the Markdown report and
the PNG figures, into one directory.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from twin.analysis.validate import (
    CONTROL_PERIOD_S,
    MODEL_TOLS,
    PHYSICS_STEPS_S,
    ROUND_OFF_FLOOR_RAD,
    ZERO_PITCH_TOL,
    Validation,
)
from twin.core.units import deg, rad


def _plots(v: Validation, out: Path) -> list[str]:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    files = []

    def save(fig, name):
        fig.tight_layout()
        fig.savefig(out / name, dpi=110)
        plt.close(fig)
        files.append(name)

    r = v.instant_results["paper"]
    fig, ax = plt.subplots(figsize=(8, 4.5))
    th = deg(r.states[:, 0])
    ax.semilogy(th, np.maximum(r.accel, 1e-18), ".", ms=2, alpha=0.5, label="acceleration, |Δa| / |terms|")
    ax.semilogy(th, np.maximum(r.input_yaw_row, 1e-18), ".", ms=2, alpha=0.5, label="yaw input torque row")
    ax.semilogy(np.zeros_like(th), np.maximum(r.accel_zero_pitch, 1e-18), "k.", ms=3, label="at zero pitch")
    ax.semilogy(th, np.maximum(r.accel_geometry, 1e-18), ".", ms=2, alpha=0.5, label="against analytic + cos θ")
    g = np.linspace(th.min(), th.max(), 400)
    ax.semilogy(g, np.maximum(1 - np.cos(rad(g)), 1e-18), "k--", lw=1, label="1 − cos θ")
    ax.axhline(ZERO_PITCH_TOL, color="r", lw=0.8, label="1e-9")
    ax.set_xlabel("pitch θ [deg]")
    ax.set_ylabel("relative error")
    ax.set_ylim(1e-18, 1)
    ax.set_title("MuJoCo against Eqs. (1)-(2), paper set, random states and voltages")
    ax.legend(fontsize=7, loc="lower right")
    ax.grid(True, alpha=0.3)
    save(fig, "instantaneous.png")

    for res in v.profiles:
        h = PHYSICS_STEPS_S[0]
        mj, an, geo = res.runs[("mujoco", h)], res.runs[("analytic", h)], res.runs[("geometry", h)]
        fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
        for i, lab in ((1, "pitch θ [deg]"), (2, "yaw ψ [deg]")):
            axes[i - 1].plot(mj[:, 0], deg(mj[:, i]), label="MuJoCo")
            axes[i - 1].plot(an[:, 0], deg(an[:, i]), "--", label="analytic")
            axes[i - 1].set_ylabel(lab)
            axes[i - 1].grid(True, alpha=0.3)
        axes[0].legend(fontsize=8)
        axes[2].semilogy(mj[:, 0], np.maximum(deg(np.abs(mj[:, 1] - an[:, 1])), 1e-16), label="pitch, vs analytic")
        axes[2].semilogy(mj[:, 0], np.maximum(deg(np.abs(mj[:, 2] - an[:, 2])), 1e-16), label="yaw, vs analytic")
        axes[2].semilogy(mj[:, 0], np.maximum(deg(np.abs(mj[:, 1:3] - geo[:, 1:3]).max(axis=1)), 1e-16),
                         label="vs analytic + cos θ")
        axes[2].set_ylabel("|difference| [deg]")
        axes[2].set_xlabel("time [s]")
        axes[2].legend(fontsize=7)
        axes[2].grid(True, alpha=0.3)
        axes[0].set_title(res.profile.describe())
        save(fig, f"trajectory_{res.profile.name}.png")

    fig, ax = plt.subplots(figsize=(7, 4.5))
    hs = np.array(PHYSICS_STEPS_S[:-1])
    for res in v.profiles:
        c = res.summary()["convergence"]
        for kind, mk in (("mujoco", "o-"), ("analytic", "s--")):
            e = np.maximum(c[kind]["max_angle_error_vs_finest_rad"], 1e-17)
            ax.loglog(hs * 1e3, e, mk, label=f"{res.profile.name} {kind}")
    ax.loglog(hs * 1e3, 1e-9 * (hs / hs[0]) ** 4, "k:", label="slope 4")
    ax.axhline(ROUND_OFF_FLOOR_RAD, color="gray", lw=0.8)
    ax.set_xlabel("physics time step [ms]")
    ax.set_ylabel("max angle error vs 0.25 ms [rad]")
    ax.legend(fontsize=6)
    ax.grid(True, which="both", alpha=0.3)
    ax.set_title("Convergence in the time step")
    save(fig, "convergence.png")

    if v.closed_loop:
        fig, axes = plt.subplots(len(v.closed_loop), 1, figsize=(8, 2.6 * len(v.closed_loop)), squeeze=False)
        for ax, (name, c) in zip(axes[:, 0], v.closed_loop.items()):
            a, b = c["_arrays"]["mujoco"], c["_arrays"]["analytic"]
            ax.plot(a[:, 0], deg(a[:, 1] - b[:, 1]), label="pitch")
            ax.plot(a[:, 0], deg(a[:, 2] - b[:, 2]), label="yaw")
            ax.set_ylabel("MuJoCo − analytic [deg]")
            ax.set_title(f"{name}, {c['controller']}", fontsize=9)
            ax.grid(True, alpha=0.3)
            ax.legend(fontsize=7)
        axes[-1, 0].set_xlabel("time [s]")
        save(fig, "closed_loop.png")

    geo = v.limits["rotor_geometry"]
    lag, qz, st = v.limits["rotor_lag"], v.limits["quantization"], v.limits["stiffness"]
    fig, axes = plt.subplots(2, 2, figsize=(10, 7))
    grid, ratio = geo["_curve"]
    axes[0, 0].plot(grid, 1 - ratio, label="MuJoCo yaw torque error")
    for tol in MODEL_TOLS:
        axes[0, 0].axhline(tol, color="gray", ls=":", lw=0.8)
    axes[0, 0].set_xlabel("pitch [deg]")
    axes[0, 0].set_ylabel("1 − (yaw row / K yaw row)")
    axes[0, 0].set_title("rotor geometry", fontsize=9)
    rel = np.array([max(r.values()) for r in lag["relative_change"]])
    axes[0, 1].loglog(lag["rotor_tau_s"], rel, "o-")
    for tol in MODEL_TOLS:
        axes[0, 1].axhline(tol, color="gray", ls=":", lw=0.8)
    axes[0, 1].set_xlabel("rotor time constant [s]")
    axes[0, 1].set_ylabel("max angle change / peak angle")
    axes[0, 1].set_title("rotor lag against none (quanser chirp, open loop)", fontsize=9)
    b, a = qz["_runs"]
    axes[1, 0].plot(b[:, 0], deg(a[:, 1] - b[:, 1]), label="pitch")
    axes[1, 0].plot(b[:, 0], deg(a[:, 2] - b[:, 2]), label="yaw")
    axes[1, 0].set_xlabel("time [s]")
    axes[1, 0].set_ylabel("realistic − exact sensors [deg]")
    axes[1, 0].set_title("encoder quantization in a closed loop", fontsize=9)
    axes[1, 0].legend(fontsize=7)
    mj, an = st["_runs"]
    axes[1, 1].plot(mj[:, 0], deg(mj[:, 1]), label="MuJoCo, Ksp = 0.0375")
    axes[1, 1].plot(an[:, 0], deg(np.clip(an[:, 1], -math.pi, math.pi)), "--",
                    label="MuJoCo, Ksp = 0 (clipped at ±180)")
    axes[1, 1].set_xlabel("time [s]")
    axes[1, 1].set_ylabel("pitch [deg]")
    axes[1, 1].set_title("stiffness (quanser steps, open loop)", fontsize=9)
    axes[1, 1].legend(fontsize=7)
    for ax in axes.ravel():
        ax.grid(True, alpha=0.3)
    save(fig, "limits.png")
    return files


def _g(x, nd=3) -> str:
    return "n/a" if x is None else f"{x:.{nd}g}"


def markdown(v: Validation, files: list[str]) -> str:
    """report.md: every number below comes from report.json of the same run."""
    j = v.to_json()
    inst = j["instantaneous"]
    L = [f"# Validation of the analytic model against MuJoCo: {'PASS' if v.passed else 'FAIL'}", ""]
    L += ["## Checks", "", "| check | value | threshold | pass |", "|---|---:|---:|---|"]
    L += [f"| {c['name']} | {_g(c['value'])} | {_g(c['threshold'])} | {'yes' if c['pass'] else '**no**'} |"
          for c in v.checks]
    L += ["", "## Instantaneous", "",
          f"{inst['samples']} random states (pitch within ±{inst['pitch_range_deg']:.0f} deg, rates within "
          f"±{inst['rate_range_rad_s']:.1f} rad/s, yaw anywhere) and voltages within ±24 V, each also at zero "
          "pitch.", "",
          "| set | max rel. error at zero pitch | max rel. error (all) | mass matrix | bias forces | "
          "input map, pitch row | input map, yaw row | yaw row vs cos θ·K | against analytic + cos θ |",
          "|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for name, r in [("paper", inst)] + list(inst["other_sets"].items()):
        t = r["terms"]
        L.append(f"| {name} | {_g(r['max_rel_error_at_zero_pitch'])} | {_g(r['max_rel_error'])} | "
                 f"{_g(t['mass_matrix_max_rel_error'])} | {_g(t['bias_forces_max_rel_error'])} | "
                 f"{_g(t['input_map_pitch_row_max_rel_error'])} | {_g(t['input_map_yaw_row_max_rel_error'])} | "
                 f"{_g(t['input_map_yaw_row_vs_cos_theta_max_rel_error'])} | "
                 f"{_g(r['max_rel_error_against_rotor_geometry'])} |")
    L += ["", "At zero pitch the two models agree to round-off. Elsewhere the one difference is the rotors' torque "
          "about the vertical axis: the rotors turn with the beam, so MuJoCo's yaw input row is cos θ times K's, "
          "which Eq. (3) leaves out. Its relative error is 1 − cos θ exactly (column 'yaw row vs cos θ·K' is "
          "round-off); the acceleration error by pitch (paper set):", "",
          "| pitch [deg] | samples | max rel. error | median rel. error | yaw input torque error (max) | "
          "1 − cos at the bin's edge |",
          "|---|---:|---:|---:|---:|---:|"]
    for b in inst["error_vs_pitch"]:
        L.append(f"| {b['pitch_deg'][0]:.0f} to {b['pitch_deg'][1]:.0f} | {b['samples']} | {_g(b['max_rel_error'])} | "
                 f"{_g(b['median_rel_error'])} | {_g(b['max_rel_error_yaw_input_torque'])} | "
                 f"{_g(b['one_minus_cos_at_bin_edge'])} |")
    L += ["", "![instantaneous](instantaneous.png)", "", "## Trajectories", "",
          f"Control period {CONTROL_PERIOD_S * 1e3:g} ms, both plants RK4; physics steps "
          f"{', '.join(f'{h * 1e3:g}' for h in PHYSICS_STEPS_S)} ms.", "",
          "| profile | peak pitch / yaw [deg] | MuJoCo − analytic max pitch / yaw [deg] | RMS pitch / yaw [deg] | "
          "MuJoCo − (analytic + cos θ) [rad] |", "|---|---:|---:|---:|---:|"]
    for s in j["trajectories"]["profiles"]:
        e = s["mujoco_vs_analytic"]
        L.append(f"| {s['profile']} | {s['peak_abs_angle_deg']['pitch']:.2f} / {s['peak_abs_angle_deg']['yaw']:.2f} | "
                 f"{_g(e['max_deg']['pitch'])} / {_g(e['max_deg']['yaw'])} | {_g(e['rms_deg']['pitch'])} / "
                 f"{_g(e['rms_deg']['yaw'])} | {_g(s['mujoco_vs_analytic_with_rotor_geometry_max_rad'])} |")
    L += ["", "Convergence: max angle error against the same plant at 0.25 ms (rad), and the observed order "
          "(from the ratio of the 1 ms and 0.5 ms errors, `p = log2(ratio - 1)`; n/a at round-off).", "",
          "| profile | MuJoCo 1 ms | MuJoCo 0.5 ms | order | analytic 1 ms | analytic 0.5 ms | order | "
          "MuJoCo − analytic at 1 / 0.5 / 0.25 ms [rad] |", "|---|---:|---:|---:|---:|---:|---:|---|"]
    for s in j["trajectories"]["profiles"]:
        c = s["convergence"]
        m, a, d = c["mujoco"], c["analytic"], c["difference"]
        L.append(f"| {s['profile'].split(':')[0]} | {_g(m['max_angle_error_vs_finest_rad'][0])} | "
                 f"{_g(m['max_angle_error_vs_finest_rad'][1])} | {_g(m['observed_order'])} | "
                 f"{_g(a['max_angle_error_vs_finest_rad'][0])} | {_g(a['max_angle_error_vs_finest_rad'][1])} | "
                 f"{_g(a['observed_order'])} | {' / '.join(_g(x, 6) for x in d['max_angle_difference_rad'])} |")
    op = j["trajectories"]["order_probe"]
    L += ["", f"At 1 ms both integrators are converged to round-off, so no order shows. At coarser steps "
          f"({' / '.join(f'{h * 1e3:g}' for h in op['physics_dt_s'])} ms, "
          f"control period {op['control_period_s'] * 1e3:g} ms, "
          f"{op['profile'].split(':')[0]}) the observed order is {_g(op['mujoco']['observed_order'], 4)} for MuJoCo "
          f"(errors {' / '.join(_g(e) for e in op['mujoco']['max_angle_error_vs_finest_rad'])} rad) and "
          f"{_g(op['analytic']['observed_order'], 4)} for the analytic plant "
          f"({' / '.join(_g(e) for e in op['analytic']['max_angle_error_vs_finest_rad'])} rad): RK4's 4. "
          "The difference of the two plants does not shrink with the step (last column above): it is the model "
          "difference, not integration error."]
    L += [""] + [f"![{f}]({f})" for f in files if f.startswith(("trajectory_", "convergence"))]
    cl = j["trajectories"]["closed_loop"]
    if cl:
        L += ["", "### Closed loop, Cases I-III", "",
              "| case | controller | set | realistic sensors | peak pitch [deg] | "
              "MuJoCo − analytic max pitch / yaw [deg] | RMS pitch / yaw [deg] | "
              "tracking RMS MuJoCo / analytic, pitch [deg] |", "|---|---|---|---|---:|---:|---:|---:|"]
        for name, c in cl.items():
            e, tr = c["mujoco_vs_analytic"], c["tracking_rms_deg"]
            L.append(f"| {name} | {c['controller']} | {c['params']} | {c['realistic_sensors']} | "
                     f"{c['peak_abs_pitch_deg']:.2f} | {_g(e['max_deg']['pitch'])} / {_g(e['max_deg']['yaw'])} | "
                     f"{_g(e['rms_deg']['pitch'])} / {_g(e['rms_deg']['yaw'])} | "
                     f"{_g(tr['mujoco']['pitch'])} / {_g(tr['analytic']['pitch'])} |")
        L += ["", "![closed loop](closed_loop.png)"]
    lim = j["limits"]
    g, lag, qz, st = lim["rotor_geometry"], lim["rotor_lag"], lim["quantization"], lim["stiffness"]
    L += ["", "## Where the analytic model stops describing the physics", "",
          f"Thresholds: an effect is described while it changes the response by less than "
          f"{' or '.join(f'{t:.0%}' for t in MODEL_TOLS)} (of the analytic torque, or of the motion's peak angle).", "",
          f"- **Rotor geometry** (measured from MuJoCo's moment arms; deviation from cos θ "
          f"{_g(g['max_deviation_from_cos_theta'])}): the yaw input torque is off by {g['at_10_deg']:.2%} at 10 deg "
          f"and {g['at_30_deg']:.2%} at 30 deg; it reaches 1 % at {g['pitch_deg_at_error']['1%']:.2f} deg and 5 % at "
          f"{g['pitch_deg_at_error']['5%']:.2f} deg of pitch.",
          f"- **Rotor lag** ({lag['what']}): "
          + "; ".join(f"tau {t:g} s: {max(r.values()):.2%}" for t, r in zip(lag["rotor_tau_s"], lag["relative_change"]))
          + ". " + "; ".join(f"within {k}: {w['reading']}" + (f", largest tau {w['value']:g} s" if w["value"] else "")
                             for k, w in lag["largest_tau_within"].items()) + ".",
          f"- **Encoder quantization** ({qz['what']}): resolution {qz['resolution_deg']['pitch']:.4f} / "
          f"{qz['resolution_deg']['yaw']:.4f} deg (pitch / yaw); measured-angle error up to "
          f"{qz['max_angle_measurement_error_deg']['pitch']:.4f} / "
          f"{qz['max_angle_measurement_error_deg']['yaw']:.4f} deg; "
          f"differentiated-rate error RMS {qz['rms_rate_measurement_error_deg_s']['pitch']:.3g} / "
          f"{qz['rms_rate_measurement_error_deg_s']['yaw']:.3g} deg/s; the closed loop's angles change by up to "
          f"{qz['closed_loop_change']['max_deg']['pitch']:.3g} / {qz['closed_loop_change']['max_deg']['yaw']:.3g} deg "
          f"({max(qz['relative_change'].values()):.2%} of the peak).",
          f"- **Stiffness** ({st['what']}): "
          + "; ".join(f"Ksp {100 * e:g} % short: {max(r.values()):.2%}" for e, r in zip(st["stiffness_error"],
                                                                                      st["relative_change"]))
          + ". " + "; ".join(f"within {k}: {w['reading']}"
                             + (f", largest error {100 * w['value']:g} %" if w["value"] else "")
                             for k, w in st["largest_stiffness_error_within"].items())
          + ". Without stiffness the same voltages turn the beam through "
          f"{st['without_stiffness']['max_pitch_deg']:.0f} deg (with it the pitch stays within "
          f"{st['without_stiffness']['max_pitch_with_stiffness_deg']:.1f} deg): the paper's "
          f"model does not describe Quanser's AERO in open loop. Ksp·θ reaches 5 % of the pitch authority "
          f"({st['pitch_authority_Nm']:.4f} N m) at {st['pitch_deg_where_stiffness_is_5pc_of_authority']:.2f} deg. "
          "Restoring torque of Quanser's stiffness against the paper set's gravity term: " + "; ".join(
              f"{k.replace('_deg', '')} deg: {t['quanser_stiffness_Nm']:.4f} against {t['paper_gravity_Nm']:.4f} N m"
              for k, t in st["restoring_torque"].items()) + ".",
          "", "![limits](limits.png)", ""]
    return "\n".join(L)


def write_report(v: Validation, out: Path) -> dict:
    """Write report.json, report.md and the figures into ``out``; returns the JSON document."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    files = _plots(v, out)
    doc = v.to_json()
    doc["figures"] = files
    (out / "report.json").write_text(json.dumps(doc, indent=2) + "\n")
    (out / "report.md").write_text(markdown(v, files))
    return doc
