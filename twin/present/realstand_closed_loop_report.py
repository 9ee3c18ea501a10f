"""The closed-loop half of the real-stand section: per controller, stand against twin, with figures
(see :mod:`twin.analysis.realstand_closed_loop`)."""

from __future__ import annotations

from pathlib import Path

from twin.analysis.realstand import EFFECTS
from twin.analysis.realstand_closed_loop import COLUMNS, MODELS, REFERENCE_MODEL, to_json
from twin.present import closed_loop_plots


def _g(x, fmt=".3g") -> str:
    return "-" if x is None else format(x, fmt)


def markdown(doc: dict, figures: dict) -> str:
    """The section as markdown: the comparison table per run, the effects table, the figures."""
    L = ["## The real stand in closed loop (each run replayed with the controller that ran it)", "",
         "Each shipped closed-loop run replayed on the twin with its own controller (`aero-twin replay LOG "
         "--controller NAME`): the twin follows the run's reference from its first state at the stand's 2-ms "
         "period, seeing what the stand's controller saw (encoder counts through the stand's state filter). "
         "RMS of twin minus stand from the reference's step to the end; steady state: means over the last 10 s; "
         "settling to 5 % of the step around the steady angle; overshoot beyond it.", ""]
    L.append("| run | controller | model | pitch RMS [rad] | yaw RMS [rad] | pitch steady error stand / twin [rad] | "
             "yaw steady error stand / twin [rad] | main V stand / twin | tail V stand / twin | "
             "pitch settling stand / twin [s] | yaw settling stand / twin [s] | pitch overshoot stand / twin [%] | "
             "yaw overshoot stand / twin [%] |")
    L.append("| --- " * 13 + "|")
    for name, r in doc["runs"].items():
        for label, m in r["models"].items():
            st, tw = m["step_response"]["stand"], m["step_response"]["twin"]
            cells = [_g(m["errors"][c]["window_rms"]) for c in COLUMNS]
            for ax in ("pitch", "yaw"):
                cells.append(f"{_g(st[ax]['steady_error_rad'], '+.3f')} / {_g(tw[ax]['steady_error_rad'], '+.3f')}")
            for mot in ("main", "tail"):
                cells.append(f"{st['steady_volts_V'][mot]:.2f} / {tw['steady_volts_V'][mot]:.2f}")
            for key, fmt in (("settling_time_s", ".2f"), ("overshoot_percent", ".1f")):
                for ax in ("pitch", "yaw"):
                    cells.append(f"{_g(st[ax][key], fmt)} / {_g(tw[ax][key], fmt)}")
            L.append(f"| {name} | {r['controller']} | {label} ({m['plant']}, {m['params']}) | " + " | ".join(cells) + " |")
    L += ["", "### What each effect of the stand model is worth in closed loop", "",
          f"Change of the {REFERENCE_MODEL}'s figures when one effect is switched off (positive: the effect helps): "
          "RMS errors (rad) and the size of the steady-voltage gap to the stand (V).", "",
          "| run | figure | " + " | ".join(EFFECTS) + " |", "| --- | --- | " + " | ".join("---" for _ in EFFECTS) + " |"]
    for name, r in doc["runs"].items():
        w = r["worse_when_off"]
        if not w:
            continue
        for key in next(iter(w.values())):
            L.append(f"| {name} | {key} | " + " | ".join(f"{w[eff][key]:+.3g}" for eff in EFFECTS if eff in w) + " |")
    L += ["", "### Figures (stand and the MuJoCo stand twin)", ""]
    for name, figs in figures.items():
        L.append(f"#### {name} ({doc['runs'][name]['controller']})\n")
        L += [f"![{name} {f}]({f})" for f in figs]
        L.append("")
    return "\n".join(L) + "\n"


def write(result: dict, out) -> tuple[dict, str]:
    """Figures into ``out``/real-stand/, returns (JSON section, markdown section)."""
    d = Path(out) / "real-stand"
    d.mkdir(parents=True, exist_ok=True)
    figs = {}
    first = MODELS[0][0]
    for name, r in result["runs"].items():
        res = r["models"][first]
        title = (f"{name}: stand against the {res.record['plant']} twin ('{res.record['params']}'), closed loop with "
                 f"{r['controller']}")
        paths = closed_loop_plots.all_figures(res, d, f"closed-{name}", title,
                                              twin_label=f"twin ({res.record['plant']}, {res.record['params']})")
        figs[name] = [f"real-stand/{p.name}" for p in paths]
    doc = to_json(result)
    doc["figures"] = [f for fs in figs.values() for f in fs]
    return doc, markdown(doc, figs)
