"""The HTML report (docs/design.md §5): one folder that opens offline from disk, a flip
viewer with exposure in linear space and zoom, tables with the best value marked, and only the
sections a report needs.

The static tests read the written files; the browser tests open the page in Debian's
chromium (headless, through /usr/bin/chromedriver) and check what it shows, pixel by pixel.
"""

from __future__ import annotations

import json
import os
import re
import shutil
from html.parser import HTMLParser
from pathlib import Path
from urllib.parse import unquote, urlparse

import numpy as np
import pytest

from compare.report.html import write_index, write_report
from localmodel.imageio import srgb8, write_image

W, H = 32, 24
TITLE = 'Shading <script>alert("title")</script> & friends'
NAN_A, NAN_B = (255, 0, 255), (140, 0, 140)   # the viewer's NaN checker (4×4 squares)


def srgb_encode(c):
    """IEC 61966-2-1, written out here independently of localmodel.imageio."""
    c = np.clip(np.asarray(c, dtype=np.float64), 0.0, 1.0)
    return np.where(c <= 0.0031308, 12.92 * c, 1.055 * c ** (1 / 2.4) - 0.055)


def expected_rgb8(linear, ev=0.0):
    return [int(v) for v in np.floor(srgb_encode(np.asarray(linear, np.float64) * 2.0 ** ev) * 255 + 0.5)]


def synthetic_images():
    """Three images with known values: a gradient (orientation), a constant, one with NaN."""
    rows, cols = np.mgrid[0:H, 0:W]
    phong = np.stack([cols / (W - 1) * 0.4, rows / (H - 1) * 0.45, np.full((H, W), 0.2)], -1).astype(np.float32)
    gouraud = np.broadcast_to(np.float32([0.05, 0.3, 0.45]), (H, W, 3)).copy()
    reference = np.full((H, W, 3), 0.18, np.float32)
    reference[0:4, 0:8] = np.nan                  # two checker squares
    reference[10, 20, 1] = np.nan                 # one channel is enough
    return phong, gouraud, reference


def build_report(folder: Path, pixel_type: str = "float32") -> dict:
    phong, gouraud, reference = synthetic_images()
    plot = np.zeros((12, 16, 3), np.uint8)
    plot[:, :, 0] = np.arange(16) * 16
    (folder / "plots").mkdir(exist_ok=True)
    write_image(folder / "plots" / "error_vs_time.png", plot / 255.0)
    write_image(folder / "error_phong.png", plot[::-1] / 255.0)
    report = {
        "title": TITLE,
        "subtitle": "seed-example-2 · 32×24 · synthetic",
        "summary": ["Phong wins per ms.", "Gouraud misses the highlight <b>entirely</b>."],
        "images": [
            {"key": "phong", "label": "Phong", "linear": phong, "note": "per-pixel lighting"},
            {"key": "gouraud", "label": "Gouraud", "linear": gouraud},
            {"key": "reference", "label": "Reference", "linear": reference, "note": "NaN where undefined",
             "reference": True},
        ],
        "error_maps": [{"label": "|Phong − reference|", "file": "error_phong.png", "caption": "ΔE00"}],
        "tables": [{
            "title": "Error per mode", "columns": ["mode", "RMSE", "ΔE00 mean", "ms"],
            "rows": [["flat", 0.031, 4.2, 0.8], ["Gouraud", 0.012, 2.1, 1.1],
                     ["Phong", {"value": 0.004, "suffix": "n.s.", "title": "below 3× noise"}, 0.9, 2.5]],
            "best": {1: "min", "2": "min", 3: "min"}, "note": "ε = 1e-2",
        }],
        "plots": [{"title": "Error vs time", "file": "plots/error_vs_time.png", "caption": "log-log"}],
        "references": [{"tier": "physical", "integrator": "path", "spp": 1024, "stderr": 0.0049,
                        "seconds": 12.5, "notes": ["stopped on stderr"]}],
        "reproduce": {"command": "shadecmp report seed-example-2 --set 'a=1' > out",
                      "scene_text": '[camera]\nfov = 45  # <not a tag>\n'},
        "environment": {"hardware": "2 CPU cores", "backend": "llvm_ad_rgb",
                        "versions": {"mitsuba": "3.9.1", "drjit": "1.5.0"}},
    }
    write_report(folder, report, pixel_type=pixel_type)
    return report


@pytest.fixture(scope="module")
def report_dir(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("report")
    build_report(folder)
    return folder


def text_files(folder: Path):
    return [p for p in folder.rglob("*") if p.suffix in (".html", ".css", ".js")]


class Links(HTMLParser):
    def __init__(self):
        super().__init__()
        self.links, self.ids, self.scripts = [], set(), 0

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        self.scripts += tag == "script"
        if "id" in a:
            self.ids.add(a["id"])
        for name in ("src", "href", "srcset", "poster", "data"):
            if a.get(name):
                self.links.append((tag, name, a[name]))


def parse(path: Path) -> Links:
    p = Links()
    p.feed(path.read_text("utf-8"))
    return p


def check_local(folder: Path, url: str, ids: set[str]) -> None:
    if url.startswith("data:"):
        return
    if url.startswith("#"):
        assert url[1:] in ids, f"in-page link {url} has no target"
        return
    parsed = urlparse(url)
    assert not parsed.scheme and not parsed.netloc and not url.startswith("/"), \
        f"expected a relative local path, found {url!r}"
    assert (folder / unquote(parsed.path)).is_file(), f"{url!r} does not exist in {folder}"


# ---- Static checks -----------------------------------------------------------------------

def read_payload(path: Path) -> dict:
    """The payload an images/<key>.js file sets (window.SHADECMP_IMAGES[key] = {...};)."""
    text = path.read_text("ascii")
    head = "(window.SHADECMP_IMAGES = window.SHADECMP_IMAGES || {})["
    assert text.startswith(head) and text.endswith(";\n"), text[:120]
    return json.loads(text[text.index("] = ") + 4:-2])


def inflate_pixels(payload: dict) -> np.ndarray:
    """The payload's pixels, decoded here with zlib and numpy loops of its documented layout
    (channel planes, byte planes, differences mod 256), not with compare.report.html."""
    import base64
    import zlib

    assert payload["encoding"] == "deflate-planes"
    d = np.frombuffer(zlib.decompress(base64.b64decode(payload["data"])), np.uint8).astype(np.int64)
    d = np.cumsum(d) % 256                                   # each byte was stored as a difference
    dtype = np.dtype({"float16": "<f2", "float32": "<f4"}[payload["type"]])
    n = payload["width"] * payload["height"] * 3
    b = d.reshape(dtype.itemsize, n)                         # byte plane j holds byte j of every value
    values = np.zeros(n, np.uint64)
    for j in range(dtype.itemsize):
        values |= b[j].astype(np.uint64) << np.uint64(8 * j)
    raw = values.astype({2: np.uint16, 4: np.uint32}[dtype.itemsize]).view(dtype)
    return np.moveaxis(raw.reshape(3, payload["height"], payload["width"]), 0, 2)   # R, G, B planes


def test_report_is_one_folder_with_page_assets_and_each_image_as_js_and_png(report_dir):
    for rel in ("index.html", "assets/style.css", "assets/viewer.css", "assets/viewer.js"):
        assert (report_dir / rel).is_file(), rel
    for key, img in zip(("phong", "gouraud", "reference"), synthetic_images()):
        payload = read_payload(report_dir / "images" / f"{key}.js")
        assert (payload["width"], payload["height"], payload["type"]) == (W, H, "float32")
        np.testing.assert_array_equal(inflate_pixels(payload), img)          # NaN where NaN
        assert (report_dir / "images" / f"{key}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not [p.name for p in report_dir.rglob(".tmp-*")], "temporary files left behind"


def test_the_default_payload_is_deflated_half_floats_of_the_linear_pixels(tmp_path):
    phong = synthetic_images()[0]
    write_report(tmp_path, {"title": "t", "images": [{"key": "phong", "label": "Phong", "linear": phong}]})
    payload = read_payload(tmp_path / "images" / "phong.js")
    assert payload["type"] == "float16"
    np.testing.assert_array_equal(inflate_pixels(payload), phong.astype(np.float16))
    raw = W * H * 3 * 4 * 4 / 3                      # float32 in base64, as before
    assert (tmp_path / "images" / "phong.js").stat().st_size < raw / 2


def test_the_payloads_zlib_level_changes_its_size_never_its_pixels():
    from compare.report.html import DEFLATE_LEVEL, viewer_payload

    phong = synthetic_images()[0]
    sizes = {}
    for level in (0, 1, DEFLATE_LEVEL, 9):
        payload = viewer_payload(phong, level=level)
        np.testing.assert_array_equal(inflate_pixels(payload), phong.astype(np.float16))
        sizes[level] = len(payload["data"])
    assert sizes[0] > sizes[1] >= sizes[DEFLATE_LEVEL] >= sizes[9]            # stored, then deflated harder
    assert viewer_payload(phong) == viewer_payload(phong, level=DEFLATE_LEVEL)


def test_every_src_and_href_is_a_local_file_or_data_url(report_dir):
    page = parse(report_dir / "index.html")
    assert len(page.links) >= 10
    for tag, attr, url in page.links:
        check_local(report_dir, url, page.ids)
    for css in report_dir.rglob("*.css"):
        for url in re.findall(r"url\(\s*['\"]?([^'\")]+)", css.read_text()) + \
                re.findall(r"@import\s+['\"]([^'\"]+)", css.read_text()):
            check_local(css.parent, url, set())


def test_nothing_reaches_the_network(report_dir):
    for path in text_files(report_dir):
        text = path.read_text("utf-8")
        assert not re.search(r"https?:|//[a-z0-9.-]+\.[a-z]{2,}/", text, re.IGNORECASE), f"a URL in {path}"
        if path.suffix == ".js":
            assert not re.search(r"\bfetch\s*\(|XMLHttpRequest|\bimport\s*\(|WebSocket", text), path
        if path.suffix in (".css", ".html"):
            assert "@font-face" not in text and "@import" not in text, path


def test_all_text_is_escaped(report_dir):
    html = (report_dir / "index.html").read_text("utf-8")
    assert "<script>alert" not in html and "<b>entirely" not in html and "<not a tag>" not in html
    assert "&lt;script&gt;alert(&#34;title&#34;)&lt;/script&gt; &amp; friends" in html
    assert "&lt;b&gt;entirely&lt;/b&gt;" in html and "&lt;not a tag&gt;" in html
    assert parse(report_dir / "index.html").scripts == 1 + 1   # the first image (the rest load when shown), the viewer


def png_pixels(data: bytes) -> np.ndarray:
    """The 8-bit RGB pixels of a PNG file, decoded by Pillow (not by the code that wrote it)."""
    import io

    from PIL import Image

    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    with Image.open(io.BytesIO(data)) as im:
        assert im.mode == "RGB" and im.format == "PNG"
        return np.asarray(im, dtype=np.uint8)


def test_png_beside_each_image_is_its_srgb_encoding_at_exposure_0(report_dir):
    phong = synthetic_images()[0]
    got = png_pixels((report_dir / "images" / "phong.png").read_bytes())
    want = np.floor(srgb_encode(phong) * 255 + 0.5).astype(np.uint8)
    assert got.shape == (H, W, 3) and np.array_equal(got, want)
    assert np.array_equal(srgb8(phong), want)
    assert srgb8(np.float32([[[0.0, 0.0031308, 1.5]]])).tolist() == [[[0, 10, 255]]]
    assert png_pixels((report_dir / "images" / "reference.png").read_bytes())[0, 0].tolist() == [0, 0, 0]


def test_tables_mark_the_best_value_of_each_column_without_colour(report_dir):
    html = (report_dir / "index.html").read_text("utf-8")
    cells = re.findall(r'<td class="([^"]*)"[^>]*>(.*?)</td>', html, re.DOTALL)
    best = [re.sub(r"<[^>]+>", "", body).strip() for cls, body in cells if "best" in cls.split()]
    assert best == ["0.800 ★", "0.00400 ★ n.s.", "0.900 ★"]   # ms of flat; RMSE and ΔE00 of Phong
    assert "<strong>0.00400</strong>" in html and 'title="below 3× noise"' in html
    assert ">0.0310<" in html and ">4.20<" in html and ">1024<" in html and ">0.00490<" in html


def test_numbers_given_as_text_keep_their_text_and_still_count_for_best(tmp_path):
    write_report(tmp_path, {"title": "t", "tables": [{
        "columns": ["mode", "ms"], "rows": [["a", "2.50e-01"], ["b", "1.5e-01"], ["c", "not reached"]],
        "best": {1: "min"}}]})
    html = (tmp_path / "index.html").read_text("utf-8")
    assert "<strong>1.5e-01</strong>" in html and ">2.50e-01<" in html and ">not reached<" in html


def test_only_sections_present_are_rendered_in_the_requested_order(tmp_path):
    write_report(tmp_path, {"title": "t", "summary": ["one"], "tables": [],
                            "reproduce": {"command": "shadecmp x"}, "sections_order": ["reproduce"]})
    html = (tmp_path / "index.html").read_text("utf-8")
    ids = re.findall(r'<section id="([a-z_]+)"', html)
    assert ids == ["reproduce", "summary"]
    assert 'id="viewer"' not in html and not (tmp_path / "images").exists()
    with pytest.raises(ValueError, match="unknown section 'plot'"):
        write_report(tmp_path, {"title": "t", "sections_order": ["plot"]})


def test_bad_input_is_refused_with_what_was_expected(tmp_path):
    a = np.zeros((H, W, 3), np.float32)
    with pytest.raises(ValueError, match=r"one size for all images; expected \(24, 32, 3\), got \(24, 31, 3\)"):
        write_report(tmp_path, {"title": "t", "images": [{"label": "a", "linear": a},
                                                         {"label": "b", "linear": a[:, 1:]}]})
    with pytest.raises(ValueError, match="file 'missing.png' not found"):
        write_report(tmp_path, {"title": "t", "plots": [{"title": "p", "file": "missing.png"}]})
    with pytest.raises(ValueError, match="outside the report folder"):
        write_report(tmp_path, {"title": "t", "plots": [{"title": "p", "file": "../x.png"}]})
    with pytest.raises(ValueError, match="row 0 has 1 cells, expected 2"):
        write_report(tmp_path, {"title": "t", "tables": [{"columns": ["a", "b"], "rows": [[1]]}]})


def test_index_links_each_report_with_its_summary_and_thumbnail(tmp_path):
    for scene in ("scene-a", "scene-b"):
        (tmp_path / scene).mkdir()
        write_report(tmp_path / scene, {"title": scene, "images": [
            {"key": "phong", "label": "Phong", "linear": synthetic_images()[0]}]})
    path = write_index(tmp_path, [
        {"title": "scene-a", "report": "scene-a/index.html", "summary": "Phong < wins",
         "thumbnail": "scene-a/images/phong.png"},
        {"title": "scene-b", "report": "scene-b", "thumbnail": "scene-b/images/phong.png"},
    ])
    assert path == os.path.join(tmp_path, "index.html")
    page = parse(Path(path))
    hrefs = [u for t, a, u in page.links if t == "a"]
    assert hrefs == ["scene-a/index.html", "scene-b/index.html"]
    for tag, attr, url in page.links:
        check_local(tmp_path, url, page.ids)
    assert "Phong &lt; wins" in Path(path).read_text("utf-8")
    with pytest.raises(ValueError, match="not found"):
        write_index(tmp_path, [{"title": "c", "report": "scene-c/index.html"}])
    write_index(tmp_path, [{"name": "scene-b", "path": "scene-b/index.html", "thumbnail": None}])
    assert parse(Path(path)).links[-1][2] == "scene-b/index.html"


# ---- In a browser ------------------------------------------------------------------------

CHROMIUM = next((shutil.which(n) for n in ("chromium", "chromium-browser") if shutil.which(n)), None)
CHROMEDRIVER = shutil.which("chromedriver") or (os.path.exists("/usr/bin/chromedriver") and "/usr/bin/chromedriver")


@pytest.fixture(scope="module")
def browser():
    if not CHROMIUM or not CHROMEDRIVER:
        pytest.skip("the browser tests need Debian's chromium and chromedriver "
                    f"(found chromium={CHROMIUM}, chromedriver={CHROMEDRIVER}): apt-get install chromium chromium-driver")
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    opts.binary_location = CHROMIUM
    for arg in ("--headless=new", "--no-sandbox", "--disable-gpu", "--window-size=1400,1000",
                "--disable-dev-shm-usage", "--no-first-run", "--disable-extensions",
                "--disable-background-networking", "--disable-component-update", "--disable-sync"):
        opts.add_argument(arg)
    opts.set_capability("goog:loggingPrefs", {"browser": "ALL", "performance": "ALL"})
    # An explicit driver path: Selenium Manager never runs (there is no network to download from).
    driver = webdriver.Chrome(service=Service(executable_path=CHROMEDRIVER), options=opts)
    try:
        yield driver
    finally:
        driver.quit()


def open_report(driver, folder: Path):
    from selenium.webdriver.support.ui import WebDriverWait

    driver.get_log("browser"), driver.get_log("performance")     # start both logs afresh
    driver.get((folder / "index.html").as_uri())
    WebDriverWait(driver, 15).until(
        lambda d: d.execute_script("var v = document.getElementById('viewer'); return v && v.dataset.ready"))


def drawn(driver):
    """Wait until the viewer has drawn the image it shows (images load when first shown)."""
    from selenium.webdriver.support.ui import WebDriverWait

    WebDriverWait(driver, 15).until(lambda d: d.execute_script(
        "var v = document.getElementById('viewer'); return v.dataset.drawn === String(shadecmpViewer.current)"))


def pixel(driver, row, col):
    drawn(driver)
    return driver.execute_script(
        "var d = document.getElementById('viewer-canvas').getContext('2d').getImageData(arguments[1], arguments[0], 1, 1).data;"
        "return [d[0], d[1], d[2], d[3]];", row, col)


def current(driver):
    """The label shown and the flip buttons pressed, once the image shown is drawn (its label
    says "(loading…)" until then, as long as the machine takes to decode it)."""
    drawn(driver)
    pressed = driver.execute_script(
        "return Array.from(document.querySelectorAll('button.flip[aria-pressed=true] .flip-label')).map(e => e.textContent)")
    label = driver.find_element("id", "viewer-current").text
    return label, pressed


def keys(driver, *ks):
    from selenium.webdriver.common.action_chains import ActionChains

    chain = ActionChains(driver)
    for k in ks:
        chain.send_keys(k)
    chain.perform()


def requested(driver) -> list[str]:
    return [m["params"]["request"]["url"] for m in
            (json.loads(e["message"])["message"] for e in driver.get_log("performance"))
            if m["method"] == "Network.requestWillBeSent"]


def test_page_opens_offline_without_console_messages_or_network_requests(browser, report_dir):
    open_report(browser, report_dir)
    drawn(browser)
    console = [e for e in browser.get_log("browser") if e["level"] in ("SEVERE", "WARNING")]
    assert console == [], f"console errors/warnings from the page: {console}"
    urls = requested(browser)
    assert any(u.endswith("/images/phong.js") for u in urls), f"the logs saw no image loads: {urls}"
    assert not any(u.endswith(("/images/gouraud.js", "/images/reference.js")) for u in urls), \
        f"images not shown yet were loaded: {urls}"
    keys(browser, "3")                        # the third image loads when it is first shown
    drawn(browser)
    later = requested(browser)
    assert any(u.endswith("/images/reference.js") for u in later), later
    assert [u for u in urls + later if not u.startswith(("file://", "data:"))] == []
    # the console log is really being read: a warning of our own shows up
    browser.execute_script("console.warn('probe')")
    assert any("probe" in e["message"] for e in browser.get_log("browser"))


def test_keys_1_to_9_flip_and_the_canvas_holds_the_srgb_encoding_of_the_linear_pixels(browser, report_dir):
    open_report(browser, report_dir)
    phong, gouraud, reference = synthetic_images()
    assert current(browser) == ("1 Phong", ["Phong"])
    for key, label, img in (("2", "Gouraud", gouraud), ("3", "Reference", reference), ("1", "Phong", phong)):
        keys(browser, key)
        assert current(browser) == (f"{key} {label}", [label])
        for row, col in ((0, 31), (5, 10), (23, 0), (20, 30)):
            assert pixel(browser, row, col) == expected_rgb8(img[row, col]) + [255], (label, row, col)
    keys(browser, "9")                        # no ninth image: nothing changes
    assert current(browser)[0] == "1 Phong"


def test_exposure_is_applied_in_linear_space_before_srgb_encoding(browser, report_dir):
    open_report(browser, report_dir)
    phong = synthetic_images()[0]
    keys(browser, "+", "+")                   # ½ EV each
    assert browser.find_element("id", "viewer-exposure-value").text == "+1.0 EV"
    assert browser.find_element("id", "viewer-exposure").get_attribute("value") == "1"
    assert pixel(browser, 5, 10) == expected_rgb8(phong[5, 10], ev=1.0) + [255]
    assert pixel(browser, 5, 10) != expected_rgb8(phong[5, 10]) + [255]
    assert expected_rgb8(phong[5, 10], ev=1.0) == expected_rgb8(2 * phong[5, 10].astype(np.float64))
    keys(browser, "2")                        # exposure stays when flipping
    assert pixel(browser, 7, 7) == expected_rgb8(synthetic_images()[1][7, 7], ev=1.0) + [255]
    browser.execute_script("var s = document.getElementById('viewer-exposure'); s.value = '-2.5';"
                           "s.dispatchEvent(new Event('input'));")
    assert pixel(browser, 7, 7) == expected_rgb8(synthetic_images()[1][7, 7], ev=-2.5) + [255]
    keys(browser, "0")
    assert browser.find_element("id", "viewer-exposure-value").text == "+0.0 EV"
    assert pixel(browser, 7, 7) == expected_rgb8(synthetic_images()[1][7, 7]) + [255]


def test_nan_pixels_show_the_marked_checker_and_the_legend_explains_it(browser, report_dir):
    open_report(browser, report_dir)
    keys(browser, "3")
    assert pixel(browser, 0, 0) == list(NAN_A) + [255]      # square (0, 0) of the checker
    assert pixel(browser, 3, 5) == list(NAN_B) + [255]      # square (0, 1)
    assert pixel(browser, 10, 20) == list(NAN_B) + [255]    # one NaN channel: square (2, 5)
    assert pixel(browser, 12, 12) == expected_rgb8([0.18] * 3) + [255]
    legend = browser.find_element("css selector", ".legend").text
    assert "NaN" in legend and "magenta" in legend
    assert "33 NaN pixels" in browser.find_element("css selector", ".image-note:not([hidden])").text


def test_clicking_a_label_flips(browser, report_dir):
    open_report(browser, report_dir)
    browser.find_element("css selector", 'button.flip[data-key="gouraud"]').click()
    assert current(browser) == ("2 Gouraud", ["Gouraud"])
    assert pixel(browser, 0, 0) == expected_rgb8(synthetic_images()[1][0, 0]) + [255]
    browser.find_element("css selector", 'button.flip[data-key="phong"]').click()
    assert current(browser) == ("1 Phong", ["Phong"])


def test_zoom_buttons_wheel_and_drag_change_the_view_and_the_readout_names_the_pixel(browser, report_dir, tmp_path):
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.actions.wheel_input import ScrollOrigin

    open_report(browser, report_dir)
    canvas = browser.find_element("id", "viewer-canvas")
    browser.execute_script("document.getElementById('viewer').scrollIntoView()")
    s = browser.execute_script("return shadecmpViewer.scale")
    assert s >= 1 and canvas.value_of_css_property("image-rendering") == "pixelated"

    # the readout under the mouse: row, column and the linear values of the current image
    phong = synthetic_images()[0]
    row, col = 5, 10
    dx, dy = int((col + 0.5 - W / 2) * s), int((row + 0.5 - H / 2) * s)
    ActionChains(browser).move_to_element_with_offset(canvas, dx, dy).perform()
    text = browser.find_element("id", "viewer-readout").text
    assert f"row {row}, col {col}" in text and "Phong" in text
    assert f"R {float(phong[row, col, 0]):#.5g}  G {float(phong[row, col, 1]):#.5g}  B 0.20000" in text
    keys(browser, "2")                        # flipping under a still mouse updates the readout
    assert "Gouraud" in browser.find_element("id", "viewer-readout").text

    shown = browser.find_element("id", "viewer-zoom-value").text
    browser.find_element("id", "viewer-zoom-in").click()
    s2 = browser.execute_script("return shadecmpViewer.scale")
    assert s2 > s and browser.find_element("id", "viewer-zoom-value").text != shown
    assert canvas.value_of_css_property("width") == f"{W * s2:g}px"

    ActionChains(browser).scroll_from_origin(ScrollOrigin.from_element(browser.find_element("id", "viewer-viewport")),
                                             0, -120).perform()
    s3 = browser.execute_script("return shadecmpViewer.scale")
    assert s3 > s2, "the wheel should zoom in"
    keys(browser, "[")
    assert browser.execute_script("return shadecmpViewer.scale") == s2

    left = browser.execute_script("return parseFloat(document.getElementById('viewer-canvas').style.left)")
    viewport = browser.find_element("id", "viewer-viewport")
    ActionChains(browser).move_to_element(viewport).click_and_hold().move_by_offset(40, 0).release().perform()
    assert browser.execute_script("return parseFloat(document.getElementById('viewer-canvas').style.left)") == left + 40

    keys(browser, "f")
    assert browser.execute_script("return shadecmpViewer.scale") == s

    shot = tmp_path / "report.png"
    assert browser.save_screenshot(str(shot))
    data = shot.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000


def test_float16_pixels_decode_to_the_same_display(browser, tmp_path):
    build_report(tmp_path, pixel_type="float16")
    assert (tmp_path / "images" / "phong.js").stat().st_size < W * H * 3 * 4
    open_report(browser, tmp_path)
    phong16 = synthetic_images()[0].astype(np.float16)
    for row, col in ((5, 10), (23, 31)):
        assert pixel(browser, row, col) == expected_rgb8(phong16[row, col]) + [255]
    keys(browser, "3")
    assert pixel(browser, 0, 0) == list(NAN_A) + [255]
    assert [e for e in browser.get_log("browser") if e["level"] in ("SEVERE", "WARNING")] == []


def test_float16_readout_shows_the_linear_values_to_3_significant_digits(browser, tmp_path):
    from selenium.webdriver.common.action_chains import ActionChains

    build_report(tmp_path, pixel_type="float16")
    open_report(browser, tmp_path)
    drawn(browser)
    canvas = browser.find_element("id", "viewer-canvas")
    browser.execute_script("document.getElementById('viewer').scrollIntoView()")
    s = browser.execute_script("return shadecmpViewer.scale")
    row, col = 5, 10
    ActionChains(browser).move_to_element_with_offset(canvas, int((col + 0.5 - W / 2) * s),
                                                      int((row + 0.5 - H / 2) * s)).perform()
    text = browser.find_element("id", "viewer-readout").text
    v = synthetic_images()[0][row, col].astype(np.float16).astype(np.float64)
    assert f"row {row}, col {col}" in text
    assert f"R {v[0]:#.3g}  G {v[1]:#.3g}  B {v[2]:#.3g}" in text, text


def realistic_images(n=9, size=500):
    """n images of a shaded sphere on black, size × size, with a little noise: the payload
    of a real report (seed-example-2 covers about a fifth of its pixels)."""
    rng = np.random.default_rng(1)
    y, x = (np.mgrid[0:size, 0:size] + 0.5) / size * 2 - 1
    r2 = x * x + y * y
    inside = r2 < 0.22
    z = np.sqrt(np.clip(0.22 - r2, 0, None)) / np.sqrt(0.22)
    out = []
    for k in range(n):
        shade = (0.1 + 0.8 * z + 0.5 * z ** (20 + k)) * inside
        img = np.stack([shade * 0.9, shade * 0.8, shade * 0.7], -1) + inside[..., None] * rng.normal(0, 0.003 * k, (size, size, 3))
        out.append(img.astype(np.float32))
    return out


def test_the_first_image_of_a_500_pixel_report_is_drawn_soon_after_the_page_opens(browser, tmp_path):
    """Records the time from navigation to the first drawn image (printed, never asserted:
    this machine is shared), for nine 500×500 images."""
    images = [{"key": f"im{k}", "label": f"image {k}", "linear": im} for k, im in enumerate(realistic_images())]
    write_report(tmp_path, {"title": "timing", "images": images})
    size = sum(p.stat().st_size for p in (tmp_path / "images").glob("*.js"))
    times = []
    for _ in range(3):
        open_report(browser, tmp_path)
        drawn(browser)
        times.append(float(browser.execute_script("return document.getElementById('viewer').dataset.firstDrawMs")))
    print(f"\nfirst image drawn {', '.join(f'{t:.0f}' for t in times)} ms after navigation (three loads; "
          f"nine 500×500 payloads, {size / 1e6:.2f} MB of .js in all)")
    assert all(t > 0 for t in times)
    keys(browser, "9")
    drawn(browser)
    assert pixel(browser, 250, 250)[:3] != [0, 0, 0]


# ---- The A/B split, the difference view, the region (issue 27) ---------------------------------

def drawn_as(driver, key):
    """Wait until the viewer has drawn the view ``key`` ("split 0 2", "diff 0 2 signed", ...)."""
    from selenium.webdriver.support.ui import WebDriverWait

    WebDriverWait(driver, 15).until(lambda d: d.execute_script(
        "return document.getElementById('viewer').dataset.drawnKey") == key)


def at_pixel(driver, element, row, col):
    """An ActionChains offset (from ``element``'s centre) to the centre of image pixel (row, col)."""
    s = driver.execute_script("return shadecmpViewer.scale")
    rect = driver.execute_script("var r = arguments[0].getBoundingClientRect(); return [r.width, r.height];", element)
    canvas = driver.execute_script("var r = document.getElementById('viewer-canvas').getBoundingClientRect();"
                                   "var e = arguments[0].getBoundingClientRect(); return [r.left - e.left, r.top - e.top];",
                                   element)
    return int(canvas[0] + (col + 0.5) * s - rect[0] / 2), int(canvas[1] + (row + 0.5) * s - rect[1] / 2)


def test_the_split_shows_a_left_and_b_right_of_a_divider_dragged_by_mouse_and_keys(browser, report_dir):
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.keys import Keys
    from selenium.webdriver.support.ui import Select

    open_report(browser, report_dir)
    browser.execute_script("document.getElementById('viewer').scrollIntoView()")
    phong, gouraud, reference = synthetic_images()
    assert browser.execute_script("return shadecmpViewer.b") == 2          # the image marked reference
    keys(browser, "s")
    drawn_as(browser, "split 0 2")
    split = browser.execute_script("return shadecmpViewer.split")
    assert split == W // 2
    assert browser.find_element("id", "viewer-current").text == "A: 1 Phong"
    assert browser.find_element("id", "viewer-current-b").text == "B: 3 Reference"

    def columns_show(cut):
        for row in (6, 20):
            for col in (0, cut - 1, cut, W - 1):
                img = phong if col < cut else reference
                assert pixel(browser, row, col) == expected_rgb8(img[row, col]) + [255], (row, col, cut)

    columns_show(split)
    divider = browser.find_element("id", "viewer-divider")
    s = browser.execute_script("return shadecmpViewer.scale")
    ActionChains(browser).move_to_element(divider).click_and_hold().move_by_offset(int(-5 * s), 0).release().perform()
    assert browser.execute_script("return shadecmpViewer.split") == split - 5
    drawn_as(browser, "split 0 2")
    columns_show(split - 5)
    left = browser.execute_script("return parseFloat(document.getElementById('viewer-canvas').style.left)")
    assert abs(float(divider.value_of_css_property("left")[:-2]) - (left + (split - 5) * s)) < 1
    keys(browser, Keys.ARROW_RIGHT, Keys.ARROW_RIGHT)                       # one image pixel each
    assert browser.execute_script("return shadecmpViewer.split") == split - 3
    columns_show(split - 3)
    Select(browser.find_element("id", "viewer-b")).select_by_value("1")    # B: Gouraud
    drawn_as(browser, "split 0 1")
    assert pixel(browser, 6, W - 1) == expected_rgb8(gouraud[6, W - 1]) + [255]
    ActionChains(browser).key_down(Keys.SHIFT).send_keys("3").key_up(Keys.SHIFT).perform()   # Shift+3: B
    drawn_as(browser, "split 0 2")
    keys(browser, "x")                                                      # swap A and B
    drawn_as(browser, "split 2 0")
    assert pixel(browser, 6, 0) == expected_rgb8(reference[6, 0]) + [255]
    keys(browser, "s")
    drawn_as(browser, "flip 2")
    assert not browser.find_element("id", "viewer-divider").is_displayed()


def test_the_difference_view_maps_a_minus_b_at_the_exposure_onto_its_colour_bar(browser, report_dir):
    """|A − B| of each pixel's largest channel through viridis over [0, 2^-EV], A − B through
    cool-warm over [-2^-EV, 2^-EV]; the maps checked against matplotlib's own (within the
    8-bit rounding of 33 control points), NaN in either image is the checker, and the
    readout gives A − B per channel."""
    import matplotlib
    from selenium.webdriver.common.action_chains import ActionChains

    open_report(browser, report_dir)
    browser.execute_script("document.getElementById('viewer').scrollIntoView()")
    phong, _, reference = synthetic_images()
    d = phong.astype(np.float64) - reference.astype(np.float64)
    big = np.take_along_axis(d, np.abs(d).argmax(axis=2)[..., None], axis=2)[..., 0]   # by hand: the largest channel

    def expected(name, t):
        return [round(255 * v) for v in matplotlib.colormaps[name](float(np.clip(t, 0, 1)))[:3]]

    def close(got, want, tol=5):
        assert max(abs(a - b) for a, b in zip(got[:3], want)) <= tol, (got, want)

    keys(browser, "d")
    drawn_as(browser, "diff 0 2")
    bar = browser.find_element("id", "viewer-colorbar")
    assert bar.is_displayed() and float(bar.get_attribute("data-max")) == 1.0 and float(bar.get_attribute("data-min")) == 0
    assert browser.find_element("id", "viewer-current").text == "|A − B|: 1 Phong − 3 Reference"
    for row, col in ((6, 10), (20, 30), (12, 0), (23, 31)):
        close(pixel(browser, row, col), expected("viridis", abs(big[row, col])))
    assert pixel(browser, 1, 1)[:3] == list(NAN_A) and pixel(browser, 10, 20)[:3] == list(NAN_B)
    keys(browser, "+", "+", "+", "+")                                       # +2 EV: the bar ends at 1/4
    drawn_as(browser, "diff 0 2")
    assert float(bar.get_attribute("data-max")) == 0.25
    assert bar.find_element("css selector", ".viewer-colorbar-max").text == "0.250"
    for row, col in ((6, 10), (20, 30), (12, 0)):
        close(pixel(browser, row, col), expected("viridis", 4 * abs(big[row, col])))
    bar_px = browser.execute_script(
        "var c = document.querySelector('#viewer .viewer-colorbar-canvas'), d = c.getContext('2d')"
        ".getImageData(0, 5, c.width, 1).data; return Array.from(d);")
    bar_rgb = np.asarray(bar_px).reshape(-1, 4)[:, :3]
    for x in (0, 64, 128, 255):
        close(list(bar_rgb[x]), expected("viridis", (x + 0.5) / 256))

    keys(browser, "d")                                                      # signed
    drawn_as(browser, "diff 0 2 signed")
    assert float(bar.get_attribute("data-min")) == -0.25
    assert browser.find_element("id", "viewer-current").text == "A − B: 1 Phong − 3 Reference"
    for row, col in ((6, 10), (20, 30), (12, 0), (23, 31)):
        close(pixel(browser, row, col), expected("coolwarm", (4 * big[row, col] + 1) / 2))
    assert big[12, 0] < 0 and pixel(browser, 12, 0)[2] > pixel(browser, 12, 0)[0]   # negative: the blue side

    viewport = browser.find_element("id", "viewer-viewport")
    row, col = 20, 30
    ActionChains(browser).move_to_element_with_offset(viewport, *at_pixel(browser, viewport, row, col)).perform()
    text = browser.find_element("id", "viewer-readout").text
    assert f"row {row}, col {col}" in text and "A − B: R " in text
    assert f"R {d[row, col, 0]:#.5g}  G {d[row, col, 1]:#.5g}  B {d[row, col, 2]:#.5g}" in text, text
    keys(browser, "d")
    drawn_as(browser, "flip 0")
    assert not bar.is_displayed()
    assert [e for e in browser.get_log("browser") if e["level"] in ("SEVERE", "WARNING")] == []


def region_by_hand(images, b, x0, y0, x1, y1):
    """Each image's mean, 95th percentile (numpy's linear) and max per channel over the
    pixels of the rectangle with no NaN, and ΔE00 against image b (colour-science)."""
    from colour_by_hand import de2000_by_hand

    rows = []
    ref = images[b][y0:y1 + 1, x0:x1 + 1].reshape(-1, 3).astype(np.float64)
    for i, img in enumerate(images):
        v = img[y0:y1 + 1, x0:x1 + 1].reshape(-1, 3).astype(np.float64)
        ok = np.isfinite(v).all(axis=1)
        row = {"pixels": int(ok.sum()), "mean": v[ok].mean(axis=0), "p95": np.percentile(v[ok], 95, axis=0),
               "max": v[ok].max(axis=0), "de2000": None}
        if i != b:
            both = ok & np.isfinite(ref).all(axis=1)
            e = de2000_by_hand(v[both], ref[both])
            row["de2000"] = {"pixels": int(both.sum()), "mean": e.mean(), "p95": np.percentile(e, 95), "max": e.max()}
        rows.append(row)
    return rows


def assert_region(got, want):
    assert len(got["rows"]) == len(want)
    for g, w in zip(got["rows"], want):
        assert g["pixels"] == w["pixels"]
        for k in ("mean", "p95", "max"):
            np.testing.assert_allclose(g[k], w[k], rtol=1e-12, atol=1e-15, err_msg=f"{g['label']} {k}")
        if w["de2000"] is None:
            assert g["de2000"] is None
        else:
            assert g["de2000"]["pixels"] == w["de2000"]["pixels"]
            for k in ("mean", "p95", "max"):
                assert abs(g["de2000"][k] - w["de2000"][k]) < 1e-6, (g["label"], k, g["de2000"], w["de2000"])


def test_a_dragged_region_gives_each_images_statistics_and_de2000_as_numpy_and_colour_science(browser, report_dir):
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.keys import Keys
    from selenium.webdriver.support.ui import WebDriverWait

    open_report(browser, report_dir)
    browser.execute_script("document.getElementById('viewer').scrollIntoView()")
    images = list(synthetic_images())
    viewport = browser.find_element("id", "viewer-viewport")

    def region_done(previous):
        WebDriverWait(browser, 30).until(lambda d: d.execute_script(
            "return document.getElementById('viewer').dataset.region") not in (None, previous))
        return browser.execute_script("return document.getElementById('viewer').dataset.region")

    # Shift+drag from pixel (row 2, col 3) to (row 13, col 25): the rectangle includes NaN pixels of the reference
    s = browser.execute_script("return shadecmpViewer.scale")
    start = at_pixel(browser, viewport, 2, 3)
    (ActionChains(browser).key_down(Keys.SHIFT).move_to_element_with_offset(viewport, *start).click_and_hold()
     .move_by_offset(int(22 * s), int(11 * s)).release().key_up(Keys.SHIFT).perform())
    run = region_done(None)
    got = browser.execute_script("return shadecmpViewer.region")
    assert (got["x0"], got["y0"], got["x1"], got["y1"], got["reference"]) == (3, 2, 25, 13, 2)
    want = region_by_hand(images, 2, 3, 2, 25, 13)
    assert want[2]["pixels"] == 12 * 23 - 2 * 5 - 1               # NaN: rows 2-3 of cols 3-7, and (10, 20)
    assert_region(got, want)
    table = browser.find_element("id", "viewer-region-stats").text
    assert "Region: columns 3–25, rows 2–13" in table and "(B)" in table
    assert f"{want[0]['de2000']['mean']:#.3g} / {want[0]['de2000']['p95']:#.3g} / {want[0]['de2000']['max']:#.3g}" in table

    # r, then a plain drag; B changed: ΔE00 against the new B
    keys(browser, "r")
    ActionChains(browser).move_to_element_with_offset(viewport, *at_pixel(browser, viewport, 20, 30)).click_and_hold() \
        .move_by_offset(int(-9 * s), int(-4 * s)).release().perform()
    run = region_done(run)
    assert_region(browser.execute_script("return shadecmpViewer.region"), region_by_hand(images, 2, 21, 16, 30, 20))
    browser.execute_script("shadecmpViewer.selectB(1)")
    run = region_done(run)
    assert_region(browser.execute_script("return shadecmpViewer.region"), region_by_hand(images, 1, 21, 16, 30, 20))
    keys(browser, Keys.ESCAPE)
    assert browser.execute_script("return shadecmpViewer.region") is None
    assert not browser.find_element("id", "viewer-region-stats").is_displayed()


def test_the_viewers_de2000_is_colour_sciences_and_sharmas(browser, report_dir):
    """The page's CIEDE2000 (viewer-colour.js) against colour-science on linear sRGB
    colours (test_metrics' pipeline, written out in colour_by_hand) and against Sharma, Wu
    & Dalal's published pairs in L*a*b*."""
    from colour_by_hand import de2000_by_hand
    from test_metrics import SHARMA_2005

    open_report(browser, report_dir)
    rng = np.random.default_rng(7)
    a = np.concatenate([rng.uniform(0, 1, (150, 3)), rng.uniform(0, 4, (30, 3)) ** 2, rng.uniform(0, 0.003, (20, 3)),
                        [[0, 0, 0], [1, 1, 1], [0.18, 0.18, 0.18], [1, 0, 0], [0, 1, 0], [0, 0, 1]]])
    b = np.concatenate([np.clip(a[:100] + rng.normal(0, 0.02, (100, 3)), 0, None), rng.uniform(0, 1, (len(a) - 100, 3))])
    got = np.asarray(browser.execute_script(
        "var A = arguments[0], B = arguments[1]; return A.map(function (x, i) { return shadecmpColour.deltaE00(x, B[i]); });",
        a.tolist(), b.tolist()))
    want = de2000_by_hand(a, b)
    assert np.abs(got - want).max() < 1e-9, np.abs(got - want).max()
    lab = browser.execute_script("return shadecmpColour.linearRGB_to_Lab(1, 1, 1)")
    assert abs(lab[0] - 100) < 1e-9 and abs(lab[1]) < 1e-9 and abs(lab[2]) < 1e-9
    pairs = SHARMA_2005[:, 1:7].tolist()
    got = browser.execute_script("return arguments[0].map(function (p) { return "
                                 "shadecmpColour.deltaE00Lab(p.slice(0, 3), p.slice(3)); });", pairs)
    assert np.abs(np.asarray(got) - SHARMA_2005[:, 7]).max() < 5e-5


def test_percentiles_follow_numpys_linear_interpolation(browser, report_dir):
    open_report(browser, report_dir)
    for n in (1, 2, 7, 100, 101):
        x = np.sort(np.random.default_rng(n).normal(size=n))
        for q in (0, 5, 50, 95, 99.5, 100):
            got = browser.execute_script("return shadecmpColour.percentile(arguments[0], arguments[1])", x.tolist(), q)
            assert got == pytest.approx(np.percentile(x, q), rel=1e-14, abs=1e-15), (n, q)


# ---- In a notebook cell: compare.show --------------------------------------------------------

def test_a_notebook_cell_holds_its_viewer_whole_and_its_keys_act_only_with_the_focus(browser, tmp_path):
    """Two compare.show cells on one page (as in a notebook): each self-contained (inline
    script, style and data; no file beside it), each with its own ids, keys 1–9 only while
    a viewer has the focus, so that Jupyter's keys stay Jupyter's."""
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.support.ui import WebDriverWait

    import compare

    phong, gouraud, reference = synthetic_images()
    first = compare.show(phong, gouraud, reference, labels=["Phong", "Gouraud", "Reference"])
    second = compare.show(gouraud, phong, labels=["G", "P"])
    for cell in (first.html, second.html):
        assert not re.search(r"https?:|\bsrc=\"(?!data:)", cell), "a cell must not load anything"
    page = tmp_path / "notebook.html"
    page.write_text("<!DOCTYPE html><html><head><meta charset='utf-8'><title>cells</title></head><body>"
                    "<p>cell 1</p>" + first.html + "<p>cell 2</p>" + second.html + "</body></html>", "utf-8")
    browser.get_log("browser"), browser.get_log("performance")
    browser.get(page.as_uri())
    roots = browser.find_elements("css selector", ".viewer")
    assert len(roots) == 2 and roots[0].get_attribute("id") != roots[1].get_attribute("id")
    WebDriverWait(browser, 15).until(lambda d: all(r.get_attribute("data-drawn") == "0" for r in roots))

    def shown(root):
        return root.find_element("css selector", ".viewer-current").text

    def px(root, row, col):
        return browser.execute_script(
            "var d = arguments[0].querySelector('.viewer-canvas').getContext('2d')"
            ".getImageData(arguments[2], arguments[1], 1, 1).data; return [d[0], d[1], d[2]];", root, row, col)

    assert px(roots[0], 5, 10) == expected_rgb8(phong.astype(np.float16)[5, 10])
    keys(browser, "2")                                   # nothing has the focus: no flip
    assert shown(roots[0]) == "1 Phong" and shown(roots[1]) == "1 G"
    ActionChains(browser).move_to_element(roots[0].find_element("css selector", ".viewer-viewport")).click().perform()
    keys(browser, "3")
    WebDriverWait(browser, 15).until(lambda d: roots[0].get_attribute("data-drawn") == "2")
    assert shown(roots[0]) == "3 Reference" and shown(roots[1]) == "1 G"
    assert px(roots[0], 0, 0) == list(NAN_A)
    keys(browser, "+", "+")                              # exposure, in this viewer only
    assert roots[0].find_element("css selector", ".viewer-exposure-value").text == "+1.0 EV"
    assert roots[1].find_element("css selector", ".viewer-exposure-value").text == "+0.0 EV"
    assert [e for e in browser.get_log("browser") if e["level"] in ("SEVERE", "WARNING")] == []
    assert [u for u in requested(browser) if not u.startswith(("file://", "data:"))] == []


def test_a_notebook_cells_viewer_has_the_split_difference_and_region_too(browser, tmp_path):
    """compare.show(..., reference=k): B is image k at first; with the focus, d shows the
    difference and Shift+drag a region, in that cell only."""
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.keys import Keys
    from selenium.webdriver.support.ui import WebDriverWait

    import compare

    phong, gouraud, reference = synthetic_images()
    with pytest.raises(ValueError, match="reference must index one of the 2 images"):
        compare.show(phong, gouraud, reference=2)
    cell = compare.show(phong, gouraud, reference, labels=["Phong", "Gouraud", "Reference"], reference=2,
                        pixel_type="float32")
    page = tmp_path / "cell.html"
    page.write_text("<!DOCTYPE html><html><head><meta charset='utf-8'><title>cell</title></head><body>"
                    + cell.html + "</body></html>", "utf-8")
    browser.get(page.as_uri())
    root = browser.find_element("css selector", ".viewer")
    assert root.get_attribute("data-reference") == "2"
    WebDriverWait(browser, 15).until(lambda d: root.get_attribute("data-drawn") == "0")
    viewport = root.find_element("css selector", ".viewer-viewport")
    ActionChains(browser).move_to_element(viewport).click().perform()
    keys(browser, "d")
    WebDriverWait(browser, 15).until(lambda d: root.get_attribute("data-drawn-key") == "diff 0 2")
    s = float(root.get_attribute("data-scale"))
    canvas = root.find_element("css selector", ".viewer-canvas")
    (ActionChains(browser).key_down(Keys.SHIFT)
     .move_to_element_with_offset(canvas, int((4.5 - W / 2) * s), int((5.5 - H / 2) * s)).click_and_hold()
     .move_by_offset(int(6 * s), int(3 * s)).release().key_up(Keys.SHIFT).perform())
    WebDriverWait(browser, 15).until(lambda d: root.get_attribute("data-region"))
    text = root.find_element("css selector", ".viewer-region-stats").text
    assert "columns 4–10, rows 5–8" in text and "ΔE00 against B (Reference)" in text
    assert [e for e in browser.get_log("browser") if e["level"] in ("SEVERE", "WARNING")] == []
