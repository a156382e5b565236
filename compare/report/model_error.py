"""The page's "Where the model error comes from": the model error's parts
(:func:`reference.decompose`, stored by :func:`compare.analysis.compare_scene` in
``SceneComparison.model_error``) as sentences, two figures and two tables, and the summary's
sentence naming the parts that matter. Words only: every number was computed before.
"""

from __future__ import annotations

from collections.abc import Sequence

from ..comparison import SceneComparison
from ..metrics import JND_CIEDE2000
from .cells import Column, number_text, table

__all__ = ["model_error_section", "decomposition_sentence"]


def _main_parts(parts: Sequence[dict], share: float = 0.01) -> list[dict]:
    """The parts that matter: not within noise of zero, and at least ``share`` of Σ‖part‖²
    or a mean ΔE00 of one just-noticeable difference; largest share first."""
    return sorted((p for p in parts if not p["within_noise"] and (p["share"] >= share or (
        p.get("de2000_mean") or 0.0) >= JND_CIEDE2000)), key=lambda p: -p["share"])


def decomposition_sentence(me: dict) -> str:
    """The summary's sentence: which parts make the model error, with their shares and
    mean ΔE00, and which are within noise of zero."""
    main = _main_parts(me["parts"])
    zero = [p["label"] for p in me["parts"] if p["within_noise"]]
    bits = [f"{p['label']} ({number_text(100 * p['share'])} % of the parts' squared size, mean ΔE00 "
            f"{number_text(p['de2000_mean'])})" for p in main]
    s = "It comes from " + ("; ".join(bits) if bits else "no part above its noise") + " (ΔE00 does not add up " \
        "over parts; their squared sizes do)."
    if zero:
        s += " Within noise of zero: " + ", ".join(zero) + "."
    return s + " (Where the model error comes from, below.)"


def model_error_section(c: SceneComparison) -> tuple[dict | None, list[dict]]:
    """``(section, figures)``: the page's "Where the model error comes from" (its
    sentences, figures and tables) and the figures to draw; None without a decomposition."""
    me = c.model_error or {}
    if not me.get("parts"):
        note = me.get("decomposition_note")
        return ({"sentences": [f"The model error's decomposition was {note}."], "plots": [], "tables": []}
                if note else None), []
    parts = me["parts"]
    order = " → ".join(["exact"] + [p["part"] for p in parts])
    sentences = [f"A chain of renders along the same rays, each adding one physical effect to the exact tier, in the "
                 f"order {order}; part k is image(k) − image(k−1), so the parts add up to the model error exactly. "
                 f"Shares are of Σ‖part‖² over the compared pixels; \"within noise\" is RMSE ≤ 3× its noise "
                 f"(docs: the reference tiers)."]
    sentences += [p["sentence"] for p in parts if p["part"] not in ("machinery",) or not p["within_noise"]]
    rows = [p | {"orders_share": (f"{number_text(100 * p['orders']['share'][0])}–"
                                  f"{number_text(100 * p['orders']['share'][1])} %") if p.get("orders") else "—",
                 "noise": "within noise of zero" if p["within_noise"] else ""} for p in parts]
    total = me["total"]
    tables = [table("Where the model error comes from: its parts, in the chain's order",
                    [Column("part", "label"), Column("RMSE", "rmse"), Column("noise of the RMSE", "rmse_noise"),
                     Column("mean ΔE00 vs the step before", "de2000_mean"),
                     Column("mean luminance change", "mean_luminance_change"),
                     Column("share", lambda r: f"{number_text(100 * r['share'])} %"),
                     Column("share over the orders", "orders_share"), Column("", "noise")], rows, mark_best=False,
                    note=f"Total (the last step against the exact tier): RMSE {number_text(total['rmse'])}, mean ΔE00 "
                         f"{number_text(total['de2000_mean'])}, mean luminance change "
                         f"{number_text(total['mean_luminance_change'])}; {me.get('spp')} paths per ray.")]
    if c.materials:
        tables.append(_materials_table(c.materials))
    figures = [{"file": "model-error-parts.png", "title": "The model error's parts",
                "caption": "Each bar is one part's share of Σ‖part‖², in the chain's order; the label gives its "
                           "mean ΔE00 against the step before.",
                "plot": "decomposition_bars", "args": {"parts": parts}}]
    keys = [m for m in c.map_index if m["kind"] == "part" and m["key"] in c.maps]
    if keys:
        figures.append({"file": "model-error-part-maps.png", "title": "Each part's image",
                        "caption": "The signed change of luminance (Y of linear sRGB) each part makes, on one "
                                   "symmetric scale; red brighter, blue darker.",
                        "plot": "part_maps", "args": {"maps": [c.maps[m["key"]] for m in keys],
                                                      "labels": [next(p["label"] for p in parts
                                                                      if p["part"] == m["part"]) for m in keys]}})
    plots = [{"title": f["title"], "file": f["file"], "caption": f["caption"]} for f in figures]
    return {"sentences": sentences, "plots": plots, "tables": tables}, figures


def _materials_table(materials: Sequence[dict]) -> dict:
    """The fitted materials: per lit object GL's shininess, the closed-form and fitted α and
    the residuals."""
    rows = []
    for m in materials:
        for dist, f in (m.get("fits") or {}).items() or [(None, {})]:
            rows.append({"object": f"{m['object']} ({m['shape']})", "shininess": m["shininess"],
                         "lobe": m["lobe"] or "none", "dist": dist or "—",
                         "closed": m["alpha_closed_form"], "alpha": f.get("alpha"),
                         "res": f.get("residual_lobe"), "res_closed": f.get("residual_lobe_closed_form")})
    return table("Fitted physical materials: GL's lobe as a microfacet BSDF",
                 [Column("object", "object"), Column("GL shininess n", "shininess"), Column("GL lobe", "lobe"),
                  Column("distribution", "dist"), Column("α, closed form √(2/(n+2))", "closed"),
                  Column("α, fitted", "alpha"), Column("lobe residual, fitted", "res", "min"),
                  Column("lobe residual, closed form", "res_closed")], rows, mark_best=False,
                 note="Least squares on BRDF values over a grid of directions (Mitsuba's BSDF.eval, Dr.Jit's AD), "
                      "started from the closed form; a residual is the relative L2 error of the BSDF's lobe against "
                      "GL's (docs: the reference tiers, fitted materials).")
