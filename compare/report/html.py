"""The HTML report: one folder that opens offline from disk (docs/design.md §5).

    path = write_report("reports/seed-example-2", report)     # → reports/seed-example-2/index.html
    write_index("reports", [{"title": "seed-example-2", "report": "seed-example-2/index.html",
                             "summary": "Phong wins per ms", "thumbnail": "seed-example-2/images/phong.png"}])

A report folder holds::

    index.html            the page (Jinja2, every text autoescaped)
    assets/style.css      the page's style (system fonts, no web fonts)
    assets/viewer.css     the flip viewer's style (also inlined by notebook cells)
    assets/viewer.js      the flip viewer: keys 1-9, exposure in linear space, zoom, pixel readout,
                          an A/B split, the difference view, region statistics with ΔE00
                          (templates/viewer-colour.js and templates/viewer.js, one file)
    images/<key>.js       one viewer image: linear RGB, little-endian float16 (or float32),
                          deflated (zlib) and base64-encoded (:func:`viewer_payload`)
    images/<key>.png      the same image sRGB-encoded, 8-bit, exposure 0 (thumbnails, people)

Nothing is fetched: no CDN, no web fonts, no fetch()/XHR (Chromium refuses them on file://);
the viewer's pixels come from ``<script src>`` files, which file:// allows, inflated by the
browser's own ``DecompressionStream``. The page loads the first image's file at once and
every other one when it is first shown. Every file appears whole or not at all (written
beside its final name, then renamed).

The ``report`` dict (plain data; only ``title`` is required, empty sections are left out)::

    title: str
    subtitle: str
    summary: [str]                                  # sentences shown first
    images: [{key, label, linear, note?, reference?}]   # the flip viewer; keys 1-9 pick the first nine;
                                                    # reference: B of the split and difference views
                                                    # and ΔE00's reference at first (default the first)
        key:    file name stem, [A-Za-z0-9_.-]+ (default: the label, slugified)
        linear: (H, W, 3) linear RGB, any float dtype, NaN allowed; all images the same H, W
    error_maps: [{label, file, caption?}]           # PNG/SVG files already inside the folder
    tables: [{title, columns: [str], rows: [[cell]], best?: {column index: "min" | "max"}, note?}]
        cell:   str (shown as is; one that is exactly a number still counts for "best")
                | int | float (3 significant digits) | None (shown "—")
                | {value, suffix?, title?}          # e.g. {"value": 1.2e-4, "suffix": "n.s.",
                                                    #       "title": "below 3× the reference's noise"}
    plots: [{title, file, caption?}]                # PNG/SVG files already inside the folder
    references: [{tier, integrator, spp, stderr, seconds, notes: [str]}]
    reproduce: {command: str, scene_text: str}
    model_error: {sentences: [str], plots: [{title, file, caption?}], tables: [table]}
                                                    # where the model error comes from
    environment: {hardware: str, backend: str, opengl: str, versions: {name: version},
                  checks?: [{title, status: "ok" | "warn" | "fail", lines: [str]}]}
                                                    # checks: shadecmp doctor's (compare.doctor),
                                                    # shown instead of the four lines
    sections_order: [section name]                  # these first, in this order; the rest follow
                                                    # in the default order (SECTIONS)
"""

from __future__ import annotations

import base64
import json
import math
import numbers
import os
import re
import zlib
from pathlib import Path
from urllib.parse import quote

import numpy as np

from localmodel._files import atomic_write, write_owned
from localmodel.imageio import write_image

__all__ = ["INDEX_FILES", "SECTIONS", "PIXEL_TYPES", "format_cell", "viewer_payload", "decode_payload",
           "inline_images", "viewer_fragment", "notebook_fragment", "write_index", "write_report"]

SECTIONS = ("summary", "images", "error_maps", "model_error", "tables", "plots", "references", "reproduce",
            "environment")
SECTION_TITLES = {
    "summary": "Summary", "images": "Images", "error_maps": "Error maps",
    "model_error": "Where the model error comes from", "tables": "Tables",
    "plots": "Plots", "references": "Reference quality", "reproduce": "Reproduce",
    "environment": "Environment",
}
TEMPLATES = Path(__file__).with_name("templates")
ASSETS = ("style.css", "viewer.css", "viewer.js")
VIEWER_SCRIPTS = ("viewer-colour.js", "viewer.js")
"""The sources of ``assets/viewer.js`` (and of a notebook cell's script), in order: the
colour science and statistics, then the viewer."""
_KEY = re.compile(r"^[A-Za-z0-9_.-]+$")


# ---- Files -------------------------------------------------------------------------------

def _local_file(folder: str, rel: str, what: str) -> str:
    """Check that ``rel`` names an existing file inside ``folder``; return it as a URL path."""
    if not isinstance(rel, (str, os.PathLike)) or not os.fspath(rel):
        raise ValueError(f"{what}: expected a file path relative to {folder}, got {rel!r}")
    rel = os.fspath(rel)
    if os.path.isabs(rel) or re.match(r"^[A-Za-z][A-Za-z0-9+.-]*:", rel):
        raise ValueError(f"{what}: expected a path relative to the report folder {folder}, got {rel!r}")
    full = os.path.normpath(os.path.join(folder, rel))
    if os.path.relpath(full, folder).startswith(os.pardir):
        raise ValueError(f"{what}: {rel!r} lies outside the report folder {folder}")
    if not os.path.isfile(full):
        raise ValueError(f"{what}: file {rel!r} not found in {folder}")
    return quote(os.path.relpath(full, folder).replace(os.sep, "/"))


# ---- Cells -------------------------------------------------------------------------------

def format_cell(value) -> str:
    """A table cell as text: strings as they are, integers in full, floats with 3
    significant digits (fixed point for 1e-3 ≤ |x| < 1e3; whole numbers up to 1e5; scientific
    otherwise), NaN "NaN", None "—".

    >>> [format_cell(x) for x in (0.012345, 1.0, 9.996, 123.456, 12345.6, 1.5e-6, 2.5e7, 7, "n/a")]
    ['0.0123', '1.00', '10.0', '123', '12346', '1.50e-06', '2.50e+07', '7', 'n/a']
    """
    if value is None:
        return "—"
    if isinstance(value, str):
        return value
    if isinstance(value, (bool, np.bool_)):
        return "yes" if value else "no"
    if isinstance(value, numbers.Integral):
        return str(int(value))
    if isinstance(value, numbers.Real):
        x = float(value)
        if math.isnan(x):
            return "NaN"
        if math.isinf(x):
            return "∞" if x > 0 else "−∞"
        if x == 0:
            return "0"
        if 1e3 <= abs(x) < 1e5:
            return f"{x:.0f}"               # 1234.5 → "1235", not a misleading "1230"
        r = float(f"{x:.3g}")               # round first: 9.996 → 10.0, not 10.00
        if 1e-3 <= abs(r) < 1e3:
            return f"{r:.{max(0, 2 - math.floor(math.log10(abs(r))))}f}"
        if 1e3 <= abs(r) < 1e5:             # 999.7 rounds up to 1000
            return f"{r:.0f}"
        return f"{x:.2e}"
    return str(value)


def _numeric(value) -> float | None:
    """The number a cell holds for the 'best' mark, or None (other text, NaN, missing).
    A string that is exactly a number ("1.2e-04", pre-formatted by the caller) counts, and is
    still shown as it is."""
    if isinstance(value, dict):
        value = value.get("value")
    if isinstance(value, str):
        try:
            value = float(value.strip().replace("−", "-"))
        except ValueError:
            return None
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        return None
    x = float(value)
    return None if math.isnan(x) else x


def _table(t: dict, where: str) -> dict:
    columns = [str(c) for c in t.get("columns", [])]
    rows = t.get("rows", [])
    for i, row in enumerate(rows):
        if columns and len(row) != len(columns):
            raise ValueError(f"{where}: row {i} has {len(row)} cells, expected {len(columns)} "
                             f"(columns {columns})")
    best_of: dict[int, float] = {}
    for col, sense in (t.get("best") or {}).items():
        try:
            col = int(col)
        except (TypeError, ValueError):
            raise ValueError(f"{where}: best: expected column indices, got {col!r}") from None
        if sense not in ("min", "max"):
            raise ValueError(f"{where}: best[{col}]: expected 'min' or 'max', got {sense!r}")
        if not 0 <= col < max(len(columns), max((len(r) for r in rows), default=0)):
            raise ValueError(f"{where}: best: column {col} does not exist")
        values = [v for v in (_numeric(r[col]) for r in rows) if v is not None]
        if values:
            best_of[col] = min(values) if sense == "min" else max(values)
    best_sense = {int(c): s for c, s in (t.get("best") or {}).items()}

    out_rows = []
    for row in rows:
        cells = []
        for j, v in enumerate(row):
            suffix = title = None
            if isinstance(v, dict):
                suffix, title, v = v.get("suffix"), v.get("title"), v.get("value")
            x = _numeric(v)
            cells.append({
                "text": format_cell(v),
                "numeric": x is not None or (v is None),
                "best": j in best_of and x is not None and x == best_of[j],
                "suffix": suffix, "title": title,
            })
        out_rows.append(cells)
    return {
        "title": t.get("title", ""), "note": t.get("note"), "columns": columns, "rows": out_rows,
        "best_columns": {j: ("lowest" if best_sense[j] == "min" else "highest") for j in best_of},
    }


# ---- Viewer images -----------------------------------------------------------------------

def _slug(text: str) -> str:
    s = re.sub(r"[^A-Za-z0-9_.-]+", "-", text).strip("-.").lower()
    return s or "image"


PIXEL_TYPES = {"float16": "<f2", "float32": "<f4"}

DEFLATE_LEVEL = 6
"""zlib level of the viewer's payloads: 6, zlib's default. On nine images of seed-example-2
(500²) level 9 took 5.3× as long (0.61 against 0.11 s) for 7 % fewer bytes
(``python benchmarks/viewer_payload.py``): half a second of every report, for about 0.5 %
of its folder."""


def viewer_payload(linear: np.ndarray, pixel_type: str = "float16", level: int = DEFLATE_LEVEL) -> dict:
    """One viewer image as plain JSON data: ``{width, height, type, encoding:
    "deflate-planes", data}``.

    The pixels, linear RGB, row 0 at the top, as little-endian ``type`` values, are laid out
    as three channel planes (R, then G, then B); the bytes of the values are split into byte
    planes (byte 0 of every value, then byte 1, ...), each byte is stored as its difference
    to the one before it (mod 256), and the whole is deflated as a zlib stream (RFC 1950,
    what the browser's ``DecompressionStream("deflate")`` reads) and base64-encoded. The
    split and the differences make smooth images compress about a third better than the
    plain values. float16 keeps about 3 significant digits (largest finite value 65504;
    NaN stays NaN); float32 keeps every bit of a float32 image. ``level``: zlib's
    compression level (0–9), which changes the size, never the pixels."""
    if pixel_type not in PIXEL_TYPES:
        raise ValueError(f"pixel_type: expected one of {', '.join(PIXEL_TYPES)}, got {pixel_type!r}")
    lin = np.asarray(linear)
    h, w, _ = lin.shape
    planes = np.ascontiguousarray(np.moveaxis(np.asarray(lin, dtype=PIXEL_TYPES[pixel_type]), 2, 0))
    size = planes.dtype.itemsize
    split = np.ascontiguousarray(planes.reshape(-1).view(np.uint8).reshape(-1, size).T).reshape(-1)
    delta = np.diff(split, prepend=np.uint8(0))                 # uint8 arithmetic: mod 256
    return {"width": w, "height": h, "type": pixel_type, "encoding": "deflate-planes",
            "data": base64.b64encode(zlib.compress(delta.tobytes(), level)).decode("ascii")}


def decode_payload(payload: dict) -> np.ndarray:
    """The (H, W, 3) pixels of :func:`viewer_payload`'s data (what the viewer decodes)."""
    raw = np.frombuffer(zlib.decompress(base64.b64decode(payload["data"])), np.uint8)
    dtype = np.dtype(PIXEL_TYPES[payload["type"]])
    split = np.cumsum(raw, dtype=np.uint8)
    values = np.ascontiguousarray(split.reshape(dtype.itemsize, -1).T).view(dtype).reshape(3, payload["height"],
                                                                                       payload["width"])
    return np.moveaxis(values, 0, 2)


def _check_images(images: list[dict]) -> list[tuple[str, str, np.ndarray]]:
    """``(key, label, linear)`` of each viewer image, checked: keys, shapes, one size."""
    out, seen, shape = [], set(), None
    for i, im in enumerate(images):
        label = str(im.get("label", f"image {i + 1}"))
        key = str(im["key"]) if im.get("key") is not None else _slug(label)
        if not _KEY.match(key) or key in (".", ".."):
            raise ValueError(f"images[{i}] ({label!r}): key {key!r} must match [A-Za-z0-9_.-]+ "
                             "(it names images/<key>.js and images/<key>.png)")
        if key in seen:
            raise ValueError(f"images[{i}] ({label!r}): key {key!r} is used twice")
        seen.add(key)
        lin = np.asarray(im["linear"])
        if lin.ndim != 3 or lin.shape[2] != 3 or not np.issubdtype(lin.dtype, np.number):
            raise ValueError(f"images[{i}] ({label!r}): expected linear RGB of shape (H, W, 3), "
                             f"got {lin.dtype} {lin.shape}")
        if shape is not None and lin.shape != shape:
            raise ValueError(f"images[{i}] ({label!r}): the flip viewer needs one size for all images; "
                             f"expected {shape}, got {lin.shape}")
        shape = lin.shape
        out.append((key, label, lin))
    return out


def _image_entry(i: int, key: str, label: str, stored: np.ndarray, note, reference=False) -> dict:
    finite = stored[np.isfinite(stored)]
    return {"index": i, "digit": str(i + 1) if i < 9 else "", "key": key, "label": label, "note": note,
            "reference": bool(reference),
            "width": stored.shape[1], "height": stored.shape[0],
            "nan_pixels": int(np.isnan(stored).any(axis=2).sum()),
            "min": float(finite.min()) if finite.size else None, "max": float(finite.max()) if finite.size else None}


def _viewer_images(folder: str, images: list[dict], pixel_type: str) -> list[dict]:
    """Write ``images/<key>.js`` and ``images/<key>.png`` for each viewer image; return what
    the template needs. The viewer loads a ``.js`` file only when its image is first shown."""
    if pixel_type not in PIXEL_TYPES:
        raise ValueError(f"pixel_type: expected one of {', '.join(PIXEL_TYPES)}, got {pixel_type!r}")
    checked = _check_images(images)
    os.makedirs(os.path.join(folder, "images"), exist_ok=True)
    out = []
    for i, (key, label, lin) in enumerate(checked):
        payload = viewer_payload(lin, pixel_type)
        js = ("(window.SHADECMP_IMAGES = window.SHADECMP_IMAGES || {})[" + json.dumps(key) + "] = "
              + json.dumps(payload) + ";\n")
        atomic_write(os.path.join(folder, "images", key + ".js"), js)
        write_image(os.path.join(folder, "images", key + ".png"), lin)
        out.append(_image_entry(i, key, label, decode_payload(payload), images[i].get("note"),
                                images[i].get("reference"))
                   | {"js": "images/" + quote(key) + ".js", "png": "images/" + quote(key) + ".png", "payload": None})
    return out


def inline_images(images: list[dict], pixel_type: str = "float16") -> list[dict]:
    """The viewer's images for a page that holds its own data (a notebook cell): each with
    ``payload`` (JSON text, shown only when first needed) and ``png`` (a data: URL)."""
    from localmodel.imageio import png_bytes

    out = []
    for i, (key, label, lin) in enumerate(_check_images(images)):
        payload = viewer_payload(lin, pixel_type)
        out.append(_image_entry(i, key, label, decode_payload(payload), images[i].get("note"),
                                images[i].get("reference"))
                   | {"js": None, "payload": json.dumps(payload),
                      "png": "data:image/png;base64," + base64.b64encode(png_bytes(lin)).decode("ascii")})
    return out


# ---- Pages -------------------------------------------------------------------------------

def _jinja():
    import jinja2

    env = jinja2.Environment(loader=jinja2.FileSystemLoader(os.fspath(TEMPLATES)), autoescape=True,
                             undefined=jinja2.StrictUndefined, trim_blocks=True, lstrip_blocks=True)
    env.filters["cell"] = format_cell
    return env


def viewer_script() -> str:
    """The viewer's script: :data:`VIEWER_SCRIPTS` joined."""
    return "\n".join((TEMPLATES / name).read_text("utf-8") for name in VIEWER_SCRIPTS)


def _assets() -> dict:
    """``assets/style.css``, ``assets/viewer.css`` and ``assets/viewer.js``: relative path → bytes."""
    return {f"assets/{name}": viewer_script().encode("utf-8") if name == "viewer.js" else (TEMPLATES / name).read_bytes()
            for name in ASSETS}


INDEX_FILES = ("index.html", *(f"assets/{name}" for name in ASSETS))
"""What :func:`write_index` writes directly in its folder (checked before a run)."""


def _copy_assets(folder: str) -> None:
    os.makedirs(os.path.join(folder, "assets"), exist_ok=True)
    for rel, data in _assets().items():
        atomic_write(os.path.join(folder, rel), data)


def _generator() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return f"shadecmp {version('shadecmp')}"
    except PackageNotFoundError:        # run from a source tree that was never installed
        return "shadecmp"


def write_report(folder: str | os.PathLike, report: dict, *, pixel_type: str = "float16") -> str:
    """Write the report page ``folder/index.html`` and its assets; return the page's path.

    Parameters:
        folder: an existing folder; error maps and plots named in ``report`` must already be
            inside it. ``index.html``, ``assets/`` and ``images/<key>.{js,png}`` are
            (over)written there.
        report: the plain dict described in this module's docstring. Only ``title`` is
            required; sections that are absent or empty are left out.
        pixel_type: how the viewer's linear pixels are stored, deflated: ``"float16"``
            (the default: about 3 significant digits, largest finite value 65504, what the
            readout shows) or ``"float32"`` (every bit, about twice the size, a 5-digit
            readout). The page's PNGs and ``images.exr`` keep full precision.
    Returns: the path of ``index.html``.
    Raises: ValueError naming the entry at fault (a missing file, images of different sizes,
        a bad key, a table row of the wrong length, an unknown section name).
    """
    folder = os.fspath(folder)
    if not os.path.isdir(folder):
        raise ValueError(f"write_report: folder {folder!r} does not exist (create it first)")
    if not report.get("title"):
        raise ValueError("write_report: report['title'] is required")

    order = list(report.get("sections_order") or [])
    for name in order:
        if name not in SECTIONS:
            raise ValueError(f"sections_order: unknown section {name!r}; expected some of {SECTIONS}")
    order += [s for s in SECTIONS if s not in order]

    sections = {}
    if report.get("summary"):
        sections["summary"] = [str(s) for s in report["summary"]]
    if report.get("images"):
        sections["images"] = _viewer_images(folder, report["images"], pixel_type)
    for name in ("error_maps", "plots"):
        if report.get(name):
            sections[name] = []
            for i, e in enumerate(report[name]):
                caption = str(e.get("label") or e.get("title") or "")
                sections[name].append({"name": caption, "caption": e.get("caption"),
                                       "src": _local_file(folder, e.get("file"), f"{name}[{i}] ({caption!r})")})
    model = report.get("model_error") or {}
    if model.get("sentences") or model.get("plots") or model.get("tables"):
        sections["model_error"] = {
            "sentences": [str(s) for s in model.get("sentences") or []],
            "plots": [{"name": str(e.get("title") or ""), "caption": e.get("caption"),
                       "src": _local_file(folder, e.get("file"), f"model_error.plots[{i}]")}
                      for i, e in enumerate(model.get("plots") or [])],
            "tables": [_table(t, f"model_error.tables[{i}] ({t.get('title')!r})")
                       for i, t in enumerate(model.get("tables") or [])]}
    if report.get("tables"):
        sections["tables"] = [_table(t, f"tables[{i}] ({t.get('title')!r})") for i, t in enumerate(report["tables"])]
    if report.get("references"):
        sections["references"] = [{k: r.get(k) for k in ("tier", "integrator", "spp", "stderr", "seconds")}
                                  | {"notes": [str(n) for n in r.get("notes") or []]} for r in report["references"]]
    reproduce = report.get("reproduce") or {}
    if reproduce.get("command") or reproduce.get("scene_text"):
        sections["reproduce"] = {"command": reproduce.get("command"), "scene_text": reproduce.get("scene_text")}
    environment = report.get("environment") or {}
    if any(environment.get(k) for k in ("hardware", "backend", "versions", "checks")):
        sections["environment"] = {"hardware": environment.get("hardware"), "backend": environment.get("backend"),
                                   "opengl": environment.get("opengl"),
                                   "versions": dict(environment.get("versions") or {}),
                                   "checks": [{"title": str(c["title"]), "status": str(c.get("status", "ok")),
                                               "lines": [str(x) for x in c.get("lines") or []]}
                                              for c in environment.get("checks") or []]}

    _copy_assets(folder)
    html = _jinja().get_template("report.html.j2").render(
        title=str(report["title"]), subtitle=report.get("subtitle"),
        order=[s for s in order if s in sections], sections=sections, section_titles=SECTION_TITLES,
        generator=_generator(),
    )
    return atomic_write(os.path.join(folder, "index.html"), html)


NOTEBOOK_CSS = ("viewer.css", "notebook.css")


def notebook_fragment(view: dict, *, pixel_type: str = "float16") -> str:
    """The HTML of a notebook cell, self-contained and offline (inline style, script and
    data; nothing fetched), for ``_repr_html_``.

    ``view`` (plain data; every key optional): ``title``, ``subtitle``, ``summary``
    ([str]), ``strip`` ({png: bytes, caption}), ``images`` (the viewer, as in
    :func:`write_report`'s ``images``: flip, exposure, zoom, readout; keys act while the
    viewer has the focus) and ``tables`` (as in :func:`write_report`). Every id on it
    carries a fresh prefix, so a notebook may show many.
    """
    import secrets

    uid = "shadecmp-" + secrets.token_hex(6)
    images = inline_images(view["images"], pixel_type) if view.get("images") else []
    tables = [_table(t, f"tables[{i}] ({t.get('title')!r})") for i, t in enumerate(view.get("tables") or [])]
    strip = None
    if view.get("strip"):
        strip = {"src": "data:image/png;base64," + base64.b64encode(view["strip"]["png"]).decode("ascii"),
                 "caption": str(view["strip"].get("caption") or "")}
    css = "\n".join((TEMPLATES / name).read_text("utf-8") for name in NOTEBOOK_CSS)
    return _jinja().get_template("notebook.html.j2").render(
        uid=uid, title=view.get("title"), subtitle=view.get("subtitle"), summary=[str(s) for s in view.get("summary") or []],
        strip=strip, images=images, tables=tables, css=css, js=viewer_script())


def viewer_fragment(images: list[dict], *, pixel_type: str = "float16") -> str:
    """A notebook cell holding only the flip viewer of ``images`` ({key?, label, linear})."""
    return notebook_fragment({"images": images}, pixel_type=pixel_type)


def write_index(folder: str | os.PathLike, entries: list[dict], *, title: str = "shadecmp reports",
                subtitle: str | None = None) -> str:
    """Write ``folder/index.html``: a page linking several scenes' reports; return its path.

    Parameters:
        folder: an existing folder, usually the parent of the report folders.
        entries: one dict per report, in page order::

            title: str                  # e.g. the scene's name ("name" is read too)
            report: str                 # its index.html (or its folder), relative to ``folder``
                                        # ("path" is read too)
            summary: str                # one line (optional)
            thumbnail: str              # an image relative to ``folder``, e.g.
                                        # "<scene>/images/<key>.png" written by write_report

        title, subtitle: the page's heading.
    Returns: the path of ``index.html``.
    Raises: ValueError when a report or thumbnail does not exist.
    """
    folder = os.fspath(folder)
    if not os.path.isdir(folder):
        raise ValueError(f"write_index: folder {folder!r} does not exist (create it first)")
    rows = []
    for i, e in enumerate(entries):
        where = f"entries[{i}] ({e.get('title') or e.get('name')!r})"
        rel = e.get("report") or e.get("path")
        if not isinstance(rel, (str, os.PathLike)) or not os.fspath(rel):
            raise ValueError(f"{where}: expected 'report', the path of its index.html relative to {folder}")
        rel = os.fspath(rel)
        if os.path.isdir(os.path.join(folder, rel)):
            rel = os.path.join(rel, "index.html")
        rows.append({
            "title": str(e.get("title") or e.get("name") or rel), "summary": e.get("summary"),
            "href": _local_file(folder, rel, where + " report"),
            "thumbnail": _local_file(folder, e["thumbnail"], where + " thumbnail") if e.get("thumbnail") else None,
        })
    html = _jinja().get_template("index.html.j2").render(
        title=title, subtitle=subtitle, entries=rows, generator=_generator())
    write_owned(folder, {**_assets(), "index.html": html})
    return os.path.join(folder, "index.html")
