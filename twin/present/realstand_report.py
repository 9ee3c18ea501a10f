"""The real-stand section of the validation report: tables and overlays (see :mod:`twin.analysis.realstand`)."""

from __future__ import annotations

from pathlib import Path

from twin.analysis.realstand import COLUMNS, EFFECTS, MODELS, to_json
from twin.io.reallogs import shipped
from twin.present.realstand_plots import overlay


def markdown(doc: dict, figures: dict) -> str:
    """The section as markdown (tables, then the overlays)."""
    L = ["## The real stand (measurements of a real AERO)", "",
         "Each shipped real experiment replayed open loop on the logged voltages from its first measured state "
         "(`aero-twin replay`); RMS of predicted minus measured (rad, rad/s). The data: "
         f"{shipped.CITATION}.", ""]
    labels = [m[0] for m in MODELS]
    L.append("| experiment | column | " + " | ".join(labels) + " |")
    L.append("| --- | --- | " + " | ".join("---" for _ in labels) + " |")
    notes = set()
    for name, e in doc["experiments"].items():
        for c in COLUMNS:
            cells = []
            for lab in labels:
                m = e["models"][lab]
                err = m["errors"].get(c)
                if err is None:
                    break
                cells.append(f"{err['rms']:.3g}" if err["rms"] is not None else "-")
                if "note" in m:
                    notes.add(f"{lab}: {m['note']}")
            if len(cells) == len(labels):
                L.append(f"| {name} | {c} | " + " | ".join(cells) + " |")
    if notes:
        L += [""] + [f"Note: {n}." for n in sorted(notes)]
    L += ["", "### What each effect of the stand model is worth", "",
          "Increase of the analytic stand model's RMS error when one effect is switched off (positive: the effect "
          "helps).", "", "| experiment | column | " + " | ".join(EFFECTS) + " |",
          "| --- | --- | " + " | ".join("---" for _ in EFFECTS) + " |"]
    for name, e in doc["experiments"].items():
        w = e["rms_increase_when_off"]
        if not w:
            continue
        for c in COLUMNS:
            if all(c in w.get(eff, {}) for eff in EFFECTS):
                L.append(f"| {name} | {c} | " + " | ".join(f"{w[eff][c]:+.3g}" for eff in EFFECTS) + " |")
    L += ["", "### Overlays", ""]
    for name, f in figures.items():
        L.append(f"![{name}]({f})")
    return "\n".join(L) + "\n"


def write(result: dict, out) -> tuple[dict, str]:
    """Figures into ``out``/real-stand/, returns (JSON section, markdown section)."""
    d = Path(out) / "real-stand"
    d.mkdir(parents=True, exist_ok=True)
    figs = {}
    for name, e in result["experiments"].items():
        preds = {f"{lab} ({r.record['plant']}, {r.record['fidelity']})": r.predicted for lab, r in e["models"].items()}
        figs[name] = "real-stand/" + overlay(e["log"], preds, d / f"{name}.png",
                                             f"{name}: measured and four models, open loop").name
    doc = to_json(result)
    doc["figures"] = list(figs.values())
    return doc, markdown(doc, figs)
