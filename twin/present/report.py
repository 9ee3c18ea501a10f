"""The reproduction report: the paper's figures, error tables, margins and an honest discussion.

Every number in the report is computed here from the runs that wrote it, and every sentence that
compares runs is built from the numbers it states (:func:`ranking`, :func:`lowest_text`,
:func:`pitch_claim`): changed numbers change the sentence.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from twin.core import params as paramsets
from twin.core.outputs import write_text
from twin.core.recording import Recording
from twin.present.error_tables import CAPTIONS, TIE_DEG, error_table, lowest_text, pitch_claim
from twin.present.plots import controller_label as _label
from twin.present.stand_report import stand_section

#: The paper's figure numbers per case: tracking, pitch gains, yaw gains, disturbance, voltages.
PAPER_FIGURES = {
    "case1": {"tracking": 2, "gains_pitch": 3, "gains_yaw": 4, "disturbance": 5, "voltage": 6},
    "case2": {"tracking": 7, "gains_pitch": 8, "gains_yaw": 9, "disturbance": 10, "voltage": 11},
    "case3": {"tracking": 13, "gains_pitch": 14, "gains_yaw": 15, "disturbance": 16, "voltage": 17},
}
def _tail_mean_error_deg(rec: Recording, ch: str, seconds: float = 10.0) -> float:
    t = rec.t
    sel = t >= t[-1] - seconds
    return float(np.degrees(np.mean(rec[ch][sel])))


def second_half_window(rec: Recording) -> tuple[float, float]:
    """The times (s) of the first row of the second half and of the run's end: where the summary's RMS is taken
    (:func:`twin.core.summary.summarize` uses rows ``n // 2`` onwards)."""
    n = rec.data.shape[0]
    end = rec.meta.get("duration_s")
    return float(rec.t[n // 2]), float(end if end is not None else rec.t[-1])


def _windows_text(recordings: dict) -> str:
    """'30-60 s', or each distinct window when the runs differ in length, from the recordings themselves."""
    seen = []
    for by_ctrl in recordings.values():
        for rec in by_ctrl.values():
            if rec.data.shape[0]:
                w = tuple(round(x, 6) for x in second_half_window(rec))
                if w not in seen:
                    seen.append(w)
    return ", ".join(f"{a:g}-{b:g} s" for a, b in seen) or "no rows"


def _plant_text(recordings: dict) -> str:
    """What ran, from the recordings' metadata: the plant, the control rate, the parameter sets."""
    metas = [rec.meta for by_ctrl in recordings.values() for rec in by_ctrl.values()]
    plants = sorted({str(m.get("plant")) for m in metas})
    rates = sorted({float(m.get("control_rate_hz")) for m in metas if m.get("control_rate_hz")})
    names = {"mujoco": "the MuJoCo twin (`models/aero.xml`)", "analytic": "the analytic model, Eqs. (1)-(2)"}
    sets: dict[str, list] = {}
    for case, by_ctrl in recordings.items():
        for rec in by_ctrl.values():
            cases = sets.setdefault(str(rec.meta.get("params")), [])
            if case not in cases:
                cases.append(case)
    beliefs = sorted({str(m.get("controller_params")) for m in metas})
    return (f"Plant: {' and '.join(names.get(p, p) for p in plants)}, "
            f"{' / '.join(f'{r:g}' for r in rates)} Hz control; true parameter sets: "
            + "; ".join(f"'{k}' ({', '.join(v)})" for k, v in sets.items())
            + f"; the controllers believe {' / '.join(repr(b) for b in beliefs)}.")


def write_report(out: Path, summaries: dict, recordings: dict, figures: dict, margins: dict,
                 wall_time_s: float, scenario_text: dict, stand: dict | None = None) -> Path:
    """Write ``out/report.md`` (the text of :func:`report_text`)."""

    return write_text(Path(out) / "report.md", report_text(out, summaries, recordings, figures, margins, wall_time_s,
                                                           scenario_text, stand))


def report_text(out: Path, summaries: dict, recordings: dict, figures: dict, margins: dict,
                wall_time_s: float, scenario_text: dict, stand: dict | None = None) -> str:
    """The reproduction report as Markdown.

    Parameters
    ----------
    summaries : {case: {controller: summary}}
    recordings : {case: {controller: Recording}}
    figures : {case: {kind: Path}}
    margins : {case: {'pitch': float, 'yaw': float}}
    wall_time_s : float
        Wall-clock time of the whole reproduction, from its start to this report (the one time it states).
    scenario_text : {case: description}
    stand : dict, optional
        Case III on the stand twin: ``summaries`` ({controller: summary}), ``figures`` ({kind: Path}),
        ``params`` (the set's name) and ``plant``; its section follows (:func:`twin.present.stand_report.stand_section`).
    """
    out = Path(out)
    paper = paramsets.load("paper")
    quanser = paramsets.load("quanser")
    n_main = sum(len(v) for v in summaries.values())
    n_stand = len(stand["summaries"]) if stand else 0
    count = (f"{n_main + n_stand} runs: {n_main} for Cases I-III and {n_stand} for Case III on the stand twin"
             if stand else f"{n_main} runs")
    L = []
    L.append("# Reproduction of Reyhanoglu, Jafari and Rehan (Electronics 2022, 11, 2075) on the aero-twin")
    L.append("")
    L.append(f"Written by `aero-twin reproduce`; all numbers below come from the runs that wrote this file "
             f"({count}; {wall_time_s:.1f} s wall-clock from the start to this report). "
             + _plant_text(recordings))
    L.append("")
    for case, desc in scenario_text.items():
        L.append(f"- **{case}**: {desc}")
    L.append("")
    L.append("## Tracking errors")
    L.append("")
    L.append(f"RMS over the second half of each run ({_windows_text(recordings)}), maximum over the whole run, "
             "in degrees; "
             "error = reference minus the true angle.")
    L.append("")
    L.append(error_table(summaries))
    L.append("")
    L.append("## Stability condition, Eq. (24)")
    L.append("")
    L.append("Left side of Eq. (24), k2des·α_d² + (k1 + k2·k2des − k1des)·α_d + k1·k2, from each case's initial "
             "gains; the condition holds when it is positive.")
    L.append("")
    L.append("| case | pitch margin | yaw margin | holds |")
    L.append("|---|---:|---:|---|")
    for case, m in margins.items():
        ok = "yes" if m["pitch"] > 0 and m["yaw"] > 0 else "**no**"
        L.append(f"| {case} | {m['pitch']:.4g} | {m['yaw']:.4g} | {ok} |")
    L.append("")
    for case, m in margins.items():
        bad = [ax for ax in ("pitch", "yaw") if m[ax] <= 0]
        s = summaries.get(case, {}).get("learning")
        if bad and s:
            L.append(f"The paper states that its gains satisfy Eq. (24); in {case} they do not on "
                     f"{' and '.join(bad)}. The condition is about the learning loop linearized at zero error, with "
                     "the disturbance constant; the run above still tracks (RMS "
                     f"{s['rms_error_deg']['pitch']:.4f} deg pitch, {s['rms_error_deg']['yaw']:.4f} deg yaw, "
                     f"{100 * s['saturation_fraction']:.1f} % of steps saturated), so over {s['duration_s']:g} s the violation "
                     "shows, if at all, as the slow drift of the gains discussed below, not as a divergence. "
                     "`aero-twin check-stability` reports the roots.")
            L.append("")
    L.append("## Figures")
    L.append("")
    for case, figs in figures.items():
        nums = PAPER_FIGURES.get(case, {})
        for kind, path in figs.items():
            num = nums.get(kind)
            label = f"Figure {num}" if num else kind
            L.append(f"### {label}. {CAPTIONS[kind]} ({case})")
            L.append("")
            L.append(f"![{label}: {CAPTIONS[kind]} ({case})]({Path(path).relative_to(out).as_posix()})")
            L.append("")
    L.append("## Where this reproduction differs from the paper, and why")
    L.append("")
    # The disturbance reading.
    auth_p, auth_y = paper.authority
    L.append(f"1. **The disturbance.** Section 4 imposes \"external torques equal to 0.5 N·m\" on both axes. At "
             f"±{paper.v_max:g} V the rotors can make at most {auth_p:.4f} N·m on pitch and {auth_y:.4f} N·m on yaw "
             f"(Table 1), so a 0.5 N·m torque cannot be opposed at all. The runs read it as the lumped disturbance "
             f"d = 0.5 rad/s² of Eq. (7) ({0.5 * (paper.Jp + paper.m * paper.l_cm ** 2):.4f} N·m on pitch, "
             f"{0.5 * (paper.Jy + paper.m * paper.l_cm ** 2):.4f} N·m on yaw at level pitch).")
    for case in ("case1", "case2"):
        s = summaries.get(case, {}).get("learning")
        lrec = recordings.get(case, {}).get("learning")
        imposed = (lrec.meta.get("disturbance") or {}) if lrec is not None else {}
        if s and s.get("final_disturbance_estimate") and imposed.get("kind") == "acceleration":
            d = s["final_disturbance_estimate"]
            L.append(f"   In {case} the learned estimate ends at d̂ = ({d['pitch']:.4f}, {d['yaw']:.4f}) rad/s² "
                     f"(pitch, yaw) against the imposed ({imposed.get('pitch', 0.0):g}, {imposed.get('yaw', 0.0):g}); "
                     + ("the difference is what the model mismatch between the twin and Eqs. (1)-(2) adds (the yaw "
                        "torques' cos θ projection, see models/README.md)." if lrec.meta.get("plant") == "mujoco" else
                        f"the plant is '{lrec.meta.get('plant')}', so the difference is not a model mismatch of the "
                        "twin's: the estimate within this run's length."))
    L.append("2. **Parameter slips.** Table 1's D_p and D_y lost their leading \"0.\" in extraction and are read as "
             f"{paper.Dp} and {paper.Dy} N·m·s/rad (Quanser: {quanser.Dp}, {quanser.Dy}); the centrifugal term of a₂ "
             "uses m·l_cm² (the printed m·l_cm has the wrong units). Table 1 disagrees with Quanser's file on "
             f"J_y ({paper.Jy} vs {quanser.Jy} kg·m²) and K_py ({paper.Kpy} vs {quanser.Kpy} N·m/V); Cases I and II "
             "use Table 1 as printed.")
    s3 = summaries.get("case3", {})
    r3 = next(iter(recordings.get("case3", {}).values()), None)
    if s3 and r3 is not None:
        m3 = r3.meta
        counts = (m3.get("realism") or {}).get("encoder_counts")
        sensors = (f"encoders of {counts[0]}/{counts[1]} counts per revolution (pitch/yaw)" if counts
                   else "exact angles (no encoder quantization)")
        if (m3.get("realism") or {}).get("rate_from_encoder"):
            sensors += " with rates differentiated and filtered"
        L.append("3. **Case III is an experiment in the paper.** Here it runs on the twin with the parameter set "
                 f"'{m3.get('params')}' standing in for the hardware (K_sp = "
                 f"{(m3.get('params_values') or {}).get('Ksp', 'n/a')} N·m/rad; the paper's model has none), the "
                 f"controllers believing '{m3.get('controller_params')}', and {sensors}. "
                 "The paper's hardware traces cannot be matched point by point; the comparison is qualitative.")
    # What the runs show.
    L.append("4. **What the runs show.**")
    for case, by_ctrl in summaries.items():
        parts = [f"lowest RMS pitch error: {lowest_text(by_ctrl, 'pitch')}",
                 f"lowest RMS yaw error: {lowest_text(by_ctrl, 'yaw')}"]
        sat = {c: s["saturation_fraction"] for c, s in by_ctrl.items() if s["saturation_fraction"] > 0}
        if sat:
            parts.append("saturated: " + ", ".join(f"{_label(c)} {100 * f:.1f} % of steps"
                                                   for c, f in sat.items()))
        L.append(f"   - {case}: " + "; ".join(parts) + ".")
        rec = recordings.get(case, {}).get("lqr")
        if rec is not None and case == "case2" and rec.data.shape[0]:
            tail = min(10.0, float(rec.t[-1] - rec.t[0]) / 2)
            L.append(f"     LQR's mean pitch error over the last {tail:.3g} s is "
                     f"{_tail_mean_error_deg(rec, 'err_theta', tail):.3f} deg and yaw "
                     f"{_tail_mean_error_deg(rec, 'err_psi', tail):.3f} deg: Quanser's LQR has no integral "
                     "action, so gravity and the disturbance leave a steady offset.")
        lrec = recordings.get(case, {}).get("learning")
        if lrec is not None and lrec.meta.get("realism", {}).get("rate_from_encoder"):
            c = lrec.prefixed("ctrl.")
            span = float(lrec.t[-1] - lrec.t[0]) or 1.0
            drift = {k: (float(c[k][-1]), float(c[k][-1] - c[k][0]) / span) for k in ("k_p2", "k_y2")}
            lcfg = lrec.meta.get("controller_config", {}).get("learning", {})
            L.append(f"     With encoder counts and differentiated rates the learned damping gains drift: k_p2 ends at "
                     f"{drift['k_p2'][0]:.2f} ({drift['k_p2'][1]:+.3f} per second), k_y2 at {drift['k_y2'][0]:.2f} "
                     f"({drift['k_y2'][1]:+.3f} per second). Eq. (15) integrates c·e2, and the quantization noise in "
                     "c and e2 is correlated (c contains k2des·e2), so its mean is positive even at zero tracking "
                     "error; the law as printed has no leakage to stop it. This run used rates filtered at "
                     f"{lrec.meta['realism']['rate_filter_hz']:g} Hz, the acceleration error at "
                     f"{lcfg.get('accel_filter_hz', 'n/a')} Hz and filter_errors = "
                     f"{str(lcfg.get('filter_errors', False)).lower()} (the errors in the cost filtered like the "
                     "acceleration error); with the law's unfiltered errors and 50 Hz filters k2 winds up until the "
                     "rotors saturate most of the time (docs/controllers.md). Projection bounds (learning.bounds) "
                     "stop any drift.")
    L.append("   The paper's claim that the learning controller tracks pitch best, case by case (RMS pitch error "
             f"over the second half; errors less than {TIE_DEG:g} deg apart count as a tie):")
    for case, by_ctrl in summaries.items():
        L.append(f"   - {case}: the claim {pitch_claim(by_ctrl)}")
    L.append("5. **The acceleration error.** The paper does not say how it obtains ë (the cost c needs it). The "
             "learning controller here differentiates the measured rate error through a low-pass filter, as it "
             "would have to on hardware; the simulator's true acceleration is an option, not the default.")
    L.append("")
    text = "\n".join(L) + "\n"
    if stand:

        text += stand_section(summaries.get("case3", {}), stand["summaries"], stand["figures"], out, stand["params"],
                              stand["plant"])
    return text
