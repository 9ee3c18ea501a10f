"""The reproduction's extra section: Case III on the calibrated stand twin (``aero-twin reproduce``).

Case III of the paper is its hardware experiment. The reproduction runs it on Quanser's linear set
(the case as the scenario defines it) and, here, on the calibrated stand twin: the MuJoCo model with
rotor dynamics, omega^2 thrust and drag, dry friction and gravity's sin(theta), calibrated from a real
AERO's measurements (the ``real-aero`` set), with the controllers still believing Table 1.
"""

from __future__ import annotations

from pathlib import Path

from twin.present.error_tables import CAPTIONS, error_table, lowest_text, pitch_claim
from twin.present.plots import controller_label as _label

#: What the paper claims of its hardware run (Section 4.3 and Section 5; qualitative, no numbers given).
PAPER_CLAIM = ("the learning controller tracks θ_d = 10 sin t deg and ψ_d = 45 sin(t/4) deg on the real AERO "
               "(Fig. 13) and performs better than Quanser's LQR and PID, especially in pitch (Section 4; "
               "the paper gives no error figures for the experiment)")


def stand_section(case3: dict, stand: dict, figures: dict, out: Path, stand_params: str, plant: str) -> str:
    """Markdown: the error table of Case III on both sets, the claim checked, what the rotors change.

    Parameters
    ----------
    case3, stand : {controller: summary}
        Case III on the scenario's set and on the stand twin.
    figures : {kind: Path}
        The stand runs' comparison figures.
    stand_params : str
        Name of the stand set that ran (from the runs' records).
    plant : str
        The plant that ran.
    """
    L = ["", "## Case III on the calibrated stand twin", "",
         f"The paper's experiment once more, on the stand twin: plant `{plant}` with the `{stand_params}` set "
         "(rotor dynamics, thrust and drag in ω|ω|, dry friction and gravity's sin θ, calibrated from a real AERO's "
         "measurements: docs/real-stand.md), the controllers believing Table 1, the same realistic sensors. "
         "Case III above is unchanged.", "",
         error_table({"case3": case3, "case3 on the stand twin": stand}), ""]
    L.append(f"The paper's claim: {PAPER_CLAIM}. On the stand twin the lowest RMS pitch error is "
             f"{lowest_text(stand, 'pitch')}, the lowest RMS yaw error {lowest_text(stand, 'yaw')}; the claim that "
             f"learning tracks pitch best {pitch_claim(stand)}")
    L.append("")
    base = " / ".join(dict.fromkeys(str(v.get("params")) for v in case3.values())) or "?"
    L.append(f"What the stand model changes, controller by controller (RMS over the second half of each run, "
             f"'{stand_params}' minus '{base}'):")
    L.append("")
    for c in stand:
        if c not in case3:
            continue
        d = {ax: stand[c]["rms_error_deg"][ax] - case3[c]["rms_error_deg"][ax] for ax in ("pitch", "yaw")}
        L.append(f"- {_label(c)}: pitch {d['pitch']:+.3f} deg, yaw {d['yaw']:+.3f} deg; saturated "
                 f"{100 * stand[c]['saturation_fraction']:.1f} % of steps ('{base}': "
                 f"{100 * case3[c]['saturation_fraction']:.1f} %).")
    L += ["", "The stand's thrust grows with ω|ω| and lags the voltage by the rotors' time constant, its axes stick "
          "(dry friction) and gravity pulls the beam level: a controller designed on K·V meets a gain that "
          "depends on the operating point and a delay its Table-1 model does not have.", ""]
    for kind, path in figures.items():
        L.append(f"### {CAPTIONS[kind]} (case3 on {stand_params})")
        L.append("")
        L.append(f"![{CAPTIONS[kind]} (case3 on {stand_params})]({Path(path).relative_to(out).as_posix()})")
        L.append("")
    return "\n".join(L) + "\n"
