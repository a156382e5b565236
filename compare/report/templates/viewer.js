/* shadecmp report: the flip viewer and the copy buttons.
 *
 * An image is a payload {width, height, type: "float16" | "float32", encoding:
 * "deflate-planes", data: base64}: the pixels linear RGB, row 0 at the top, as little-endian
 * values in three channel planes, their bytes split into byte planes and stored as
 * differences to the byte before (mod 256), zlib-deflated (compare.report.html.viewer_payload;
 * inflated here by the browser's own DecompressionStream). On the report page each payload
 * is a file images/<key>.js that sets window.SHADECMP_IMAGES[key]; the first is loaded with
 * the page, every other one by a <script> element added when its image is first shown
 * (Chromium refuses requests and <img> pixel reads on file:// pages, but runs local
 * scripts). In a notebook cell (compare.show) the payloads sit in the viewer itself, as
 * <script type="application/json" class="viewer-payload"> elements, read when first shown.
 *
 * Display: linear × 2^EV, clipped to [0, 1], sRGB-encoded (IEC 61966-2-1), rounded to 8 bits.
 * NaN in any channel: a magenta checker (4×4 image pixels per square).
 */
(function () {
  "use strict";

  var NAN_A = [255, 0, 255], NAN_B = [140, 0, 140];
  var EV_MIN = -8, EV_MAX = 8, EV_KEY_STEP = 0.5;
  var ZOOMS = [1 / 16, 1 / 8, 1 / 4, 1 / 3, 1 / 2, 2 / 3, 1, 2, 3, 4, 6, 8, 12, 16, 24, 32, 48, 64, 96, 128];

  // ---- Encoding ------------------------------------------------------------------------

  /** Linear value → sRGB-encoded 8-bit code (IEC 61966-2-1), clipped to [0, 1]. */
  function srgb8(c) {
    if (!(c > 0)) return 0;          // negative, zero (NaN is handled by the caller)
    if (c >= 1) return 255;
    var e = c <= 0.0031308 ? 12.92 * c : 1.055 * Math.pow(c, 1 / 2.4) - 0.055;
    return Math.round(e * 255);
  }

  var HALF = null;              // float16 bit pattern → value, built on first use
  function halfTable() {
    if (HALF) return HALF;
    HALF = new Float32Array(65536);
    for (var h = 0; h < 65536; h++) {
      var s = (h & 0x8000) ? -1 : 1, e = (h >> 10) & 0x1f, f = h & 0x3ff;
      HALF[h] = e === 0 ? s * f * Math.pow(2, -24) : e === 31 ? (f ? NaN : s * Infinity)
        : s * (1 + f / 1024) * Math.pow(2, e - 15);
    }
    return HALF;
  }

  function base64Bytes(text) {
    var bin = atob(text), n = bin.length, bytes = new Uint8Array(n);
    for (var i = 0; i < n; i++) bytes[i] = bin.charCodeAt(i);
    return bytes;
  }

  /** zlib-deflated bytes → Promise of their inflated ArrayBuffer (the browser's own inflate). */
  function inflate(bytes) {
    if (typeof DecompressionStream === "undefined")
      return Promise.reject(new Error("this browser has no DecompressionStream (Chrome 80, Firefox 113, " +
        "Safari 16.4 or newer): the images are also in the folder as PNG and in images.exr"));
    var stream = new Blob([bytes]).stream().pipeThrough(new DecompressionStream("deflate"));
    return new Response(stream).arrayBuffer();
  }

  /** A payload → Promise of a Float32Array of width × height × 3 linear values, interleaved RGB. */
  function decodePixels(img) {
    if (img.encoding !== "deflate-planes") return Promise.reject(new Error("image data: unknown encoding " + img.encoding));
    return inflate(base64Bytes(img.data)).then(function (buf) {
      var n = img.width * img.height, count = 3 * n, size = img.type === "float16" ? 2 : 4;
      var d = new Uint8Array(buf);
      if (d.length !== count * size) throw new Error("image data: expected " + count * size + " bytes, got " + d.length);
      for (var i = 1; i < d.length; i++) d[i] = (d[i] + d[i - 1]) & 255;        // undo the differences
      var bytes = new Uint8Array(count * size);                                  // undo the byte planes
      for (var j = 0; j < size; j++) for (var k = 0, o = j * count; k < count; k++) bytes[k * size + j] = d[o + k];
      var planes = size === 2 ? new Uint16Array(bytes.buffer) : new Float32Array(bytes.buffer);   // little-endian
      var table = size === 2 ? halfTable() : null, out = new Float32Array(count);
      for (var c = 0; c < 3; c++) for (var p = 0, q = c * n; p < n; p++) {
        var v = planes[q + p];
        out[3 * p + c] = table ? table[v] : v;
      }
      return out;
    });
  }

  function toImageData(ctx, px, w, h, ev) {
    var out = ctx.createImageData(w, h), d = out.data, g = Math.pow(2, ev);
    for (var i = 0, n = w * h; i < n; i++) {
      var r = px[3 * i], gr = px[3 * i + 1], b = px[3 * i + 2], o = 4 * i;
      if (r !== r || gr !== gr || b !== b) {
        var x = i % w, y = (i / w) | 0, c = (((x >> 2) + (y >> 2)) & 1) ? NAN_B : NAN_A;
        d[o] = c[0]; d[o + 1] = c[1]; d[o + 2] = c[2];
      } else {
        d[o] = srgb8(r * g); d[o + 1] = srgb8(gr * g); d[o + 2] = srgb8(b * g);
      }
      d[o + 3] = 255;
    }
    return out;
  }

  /** A linear value with the significant digits its payload holds (float16: 3, float32: 5). */
  function fmt(v, digits) {
    if (v !== v) return "NaN";
    if (!isFinite(v)) return v > 0 ? "+inf" : "-inf";
    if (v === 0) return "0";
    var a = Math.abs(v);
    return (a >= 1e-4 && a < 1e5) ? v.toPrecision(digits) : v.toExponential(digits - 1);
  }

  // ---- Viewer --------------------------------------------------------------------------

  function setupViewer(root) {
    function part(name) { return root.querySelector("." + name); }
    var buttons = Array.prototype.slice.call(root.querySelectorAll("button.flip"));
    var notes = Array.prototype.slice.call(root.querySelectorAll(".image-note"));
    var canvas = part("viewer-canvas");
    // Pixels are made on the CPU and put whole; a CPU-backed canvas also reads back cheaply.
    var ctx = canvas.getContext("2d", { willReadFrequently: true });
    var viewport = part("viewer-viewport");
    var currentLabel = part("viewer-current");
    var readout = part("viewer-readout");
    var slider = part("viewer-exposure");
    var evOut = part("viewer-exposure-value");
    var zoomOut = part("viewer-zoom-value");

    var images = buttons.map(function (btn) {
      return {
        key: btn.getAttribute("data-key"), src: btn.getAttribute("data-src"),
        label: btn.querySelector(".flip-label").textContent,
        digit: (btn.querySelector("kbd") || {}).textContent || "",
        px: null, digits: 5, loading: null
      };
    });
    var W = canvas.width, H = canvas.height;
    var state = { current: 0, ev: 0, scale: 1, panX: 0, panY: 0, fitted: true, mouse: null };
    var cache = {};          // image index → ImageData at state.ev

    // ---- Loading: each image's payload when it is first shown ----
    function payload(im) {
      var inline = root.querySelector('script.viewer-payload[data-key="' + im.key + '"]');
      if (inline) return Promise.resolve(JSON.parse(inline.textContent));
      var store = window.SHADECMP_IMAGES = window.SHADECMP_IMAGES || {};
      if (store[im.key]) return Promise.resolve(store[im.key]);
      return new Promise(function (resolve, reject) {
        var missing = new Error("viewer: " + im.src + " did not load (is it beside index.html?)");
        if (!im.src) { reject(missing); return; }
        var tag = document.createElement("script");
        tag.src = im.src;
        tag.onload = function () { store[im.key] ? resolve(store[im.key]) : reject(missing); };
        tag.onerror = function () { reject(missing); };
        document.head.appendChild(tag);
      });
    }

    function load(i) {
      var im = images[i];
      if (!im.loading) {
        im.loading = payload(im).then(function (p) {
          if (p.width !== W || p.height !== H)
            throw new Error("viewer: image " + im.key + " is " + p.width + "×" + p.height + ", expected " + W + "×" + H);
          im.digits = p.type === "float16" ? 3 : 5;
          return decodePixels(p);
        }).then(function (px) { im.px = px; return im; });
      }
      return im.loading;
    }

    function render() {
      var i = state.current;
      if (!images[i].px) { updateReadout(); return; }
      if (!cache[i]) cache[i] = toImageData(ctx, images[i].px, W, H, state.ev);
      ctx.putImageData(cache[i], 0, 0);
      if (!root.hasAttribute("data-first-draw-ms")) root.setAttribute("data-first-draw-ms", performance.now().toFixed(1));
      root.setAttribute("data-drawn", String(i));
      root.classList.remove("viewer-loading");
      updateReadout();
    }

    function select(i) {
      if (i < 0 || i >= images.length) return;
      state.current = i;
      buttons.forEach(function (b, j) { b.setAttribute("aria-pressed", j === i ? "true" : "false"); });
      notes.forEach(function (p, j) { p.hidden = j !== i; });
      currentLabel.textContent = (images[i].digit ? images[i].digit + " " : "") + images[i].label;
      if (images[i].px) { render(); return; }
      root.classList.add("viewer-loading");
      currentLabel.textContent += " (loading…)";
      load(i).then(function () {
        if (state.current !== i) return;
        currentLabel.textContent = (images[i].digit ? images[i].digit + " " : "") + images[i].label;
        render();
      }, function (err) {
        currentLabel.textContent = (images[i].digit ? images[i].digit + " " : "") + images[i].label + ": not shown";
        readout.textContent = String(err.message || err);
        readout.classList.add("viewer-error");
        throw err;              // reported on the console too
      });
    }

    function setExposure(ev) {
      ev = Math.max(EV_MIN, Math.min(EV_MAX, Math.round(ev * 10) / 10));
      if (ev !== state.ev) { state.ev = ev; cache = {}; }
      slider.value = String(ev);
      evOut.textContent = (ev >= 0 ? "+" : "−") + Math.abs(ev).toFixed(1) + " EV";
      render();
    }

    // ---- Zoom and pan ----
    function place() {
      canvas.style.width = W * state.scale + "px";
      canvas.style.height = H * state.scale + "px";
      canvas.style.left = Math.round(state.panX) + "px";
      canvas.style.top = Math.round(state.panY) + "px";
      var pct = state.scale * 100;
      zoomOut.textContent = (pct >= 10 ? Math.round(pct) : pct.toFixed(1)) + "%";
      root.setAttribute("data-scale", String(state.scale));
    }

    function zoomTo(s, ax, ay) {      // keep the image point under (ax, ay) (viewport px) fixed
      if (ax === undefined) { ax = viewport.clientWidth / 2; ay = viewport.clientHeight / 2; }
      var u = (ax - state.panX) / state.scale, v = (ay - state.panY) / state.scale;
      state.scale = s;
      state.panX = ax - u * s; state.panY = ay - v * s;
      state.fitted = false;
      place(); updateReadout();
    }

    function step(dir, ax, ay) {
      var s = state.scale, next = s;
      if (dir > 0) { for (var i = 0; i < ZOOMS.length; i++) if (ZOOMS[i] > s * 1.0001) { next = ZOOMS[i]; break; } }
      else { for (var j = ZOOMS.length - 1; j >= 0; j--) if (ZOOMS[j] < s / 1.0001) { next = ZOOMS[j]; break; } }
      if (next !== s) zoomTo(next, ax, ay);
    }

    function fit() {
      var vw = viewport.clientWidth, vh = viewport.clientHeight;
      if (!vw || !vh) return;         // not laid out yet: the ResizeObserver fits it later
      var s = Math.min(vw / W, vh / H);
      s = s >= 1 ? Math.floor(s) : s;
      state.scale = s; state.panX = (vw - W * s) / 2; state.panY = (vh - H * s) / 2;
      state.fitted = true;
      place(); updateReadout();
    }

    function pixelAt(mx, my) {
      var col = Math.floor((mx - Math.round(state.panX)) / state.scale);
      var row = Math.floor((my - Math.round(state.panY)) / state.scale);
      return (col >= 0 && col < W && row >= 0 && row < H) ? { row: row, col: col } : null;
    }

    function updateReadout() {
      var p = state.mouse && pixelAt(state.mouse.x, state.mouse.y);
      if (!p) { readout.textContent = "Point at the image to read a pixel."; return; }
      var im = images[state.current], px = im.px, o = 3 * (p.row * W + p.col), g = Math.pow(2, state.ev);
      if (!px) { readout.textContent = "row " + p.row + ", col " + p.col + " · " + im.label + " · loading…"; return; }
      var r = px[o], gr = px[o + 1], b = px[o + 2], nan = r !== r || gr !== gr || b !== b, n = im.digits;
      readout.textContent = "row " + p.row + ", col " + p.col + " · " + im.label +
        " · linear R " + fmt(r, n) + "  G " + fmt(gr, n) + "  B " + fmt(b, n) +
        (nan ? " · NaN" : " · shown sRGB " + srgb8(r * g) + " " + srgb8(gr * g) + " " + srgb8(b * g));
      readout.setAttribute("data-row", p.row);
      readout.setAttribute("data-col", p.col);
    }

    var drag = null, wheelAcc = 0;
    function local(e) {
      var rect = viewport.getBoundingClientRect();
      return { x: e.clientX - rect.left - viewport.clientLeft, y: e.clientY - rect.top - viewport.clientTop };
    }
    viewport.addEventListener("pointerdown", function (e) {
      if (e.button !== 0) return;
      drag = { x: e.clientX, y: e.clientY, panX: state.panX, panY: state.panY };
      viewport.setPointerCapture(e.pointerId);
      viewport.classList.add("dragging");
      e.preventDefault();
    });
    viewport.addEventListener("pointermove", function (e) {
      state.mouse = local(e);
      if (drag) {
        state.panX = drag.panX + e.clientX - drag.x; state.panY = drag.panY + e.clientY - drag.y;
        state.fitted = false;
        place();
      }
      updateReadout();
    });
    function endDrag(e) {
      if (!drag) return;
      drag = null;
      viewport.classList.remove("dragging");
      if (viewport.hasPointerCapture(e.pointerId)) viewport.releasePointerCapture(e.pointerId);
    }
    viewport.addEventListener("pointerup", endDrag);
    viewport.addEventListener("pointercancel", endDrag);
    viewport.addEventListener("pointerleave", function () { if (!drag) { state.mouse = null; updateReadout(); } });
    viewport.addEventListener("wheel", function (e) {
      e.preventDefault();
      wheelAcc += e.deltaY * (e.deltaMode === 1 ? 40 : e.deltaMode === 2 ? 800 : 1);
      if (Math.abs(wheelAcc) >= 50) {
        var m = local(e);
        step(wheelAcc < 0 ? 1 : -1, m.x, m.y);
        wheelAcc = 0;
      }
    }, { passive: false });
    viewport.addEventListener("dblclick", fit);
    window.addEventListener("resize", function () { if (state.fitted) fit(); });

    // ---- Controls ----
    buttons.forEach(function (b, i) { b.addEventListener("click", function () { select(i); }); });
    slider.addEventListener("input", function () { setExposure(parseFloat(slider.value)); });
    part("viewer-exposure-reset").addEventListener("click", function () { setExposure(0); });
    part("viewer-zoom-in").addEventListener("click", function () { step(1); });
    part("viewer-zoom-out").addEventListener("click", function () { step(-1); });
    part("viewer-zoom-fit").addEventListener("click", fit);
    part("viewer-zoom-one").addEventListener("click", function () { zoomTo(1); });

    // Keys: anywhere on a report page; in a notebook only while the viewer has the focus
    // (click it), so that Jupyter's own keys keep working.
    var pageKeys = root.getAttribute("data-keys") !== "focus";
    if (!pageKeys) {
      root.tabIndex = 0;
      viewport.addEventListener("pointerdown", function () { root.focus({ preventScroll: true }); });
    }
    (pageKeys ? document : root).addEventListener("keydown", function (e) {
      if (e.ctrlKey || e.metaKey || e.altKey) return;
      var t = e.target, tag = t && t.tagName;
      if (tag === "TEXTAREA" || tag === "SELECT" || (t && t.isContentEditable) ||
          (tag === "INPUT" && t.type !== "range")) return;
      var k = e.key;
      if (k >= "1" && k <= "9" && k.length === 1) select(Number(k) - 1);
      else if (k === "+" || k === "=") setExposure(state.ev + EV_KEY_STEP);
      else if (k === "-" || k === "_") setExposure(state.ev - EV_KEY_STEP);
      else if (k === "0") setExposure(0);
      else if (k === "]") step(1);
      else if (k === "[") step(-1);
      else if (k === "f" || k === "F") fit();
      else return;
      e.preventDefault();
    });

    // A viewer inserted before it is laid out (a notebook cell) has no size yet: fit when it gets one.
    if (window.ResizeObserver) new ResizeObserver(function () { if (state.fitted) fit(); }).observe(viewport);
    fit();
    select(0);
    setExposure(0);
    root.setAttribute("data-ready", "true");
    return {
      get current() { return state.current; }, get label() { return images[state.current].label; },
      get exposure() { return state.ev; }, get scale() { return state.scale; },
      get width() { return W; }, get height() { return H; },
      select: select, setExposure: setExposure, zoomTo: zoomTo, fit: fit
    };
  }

  // ---- Copy buttons --------------------------------------------------------------------

  function setupCopy(btn) {
    btn.addEventListener("click", function () {
      var pre = document.getElementById(btn.getAttribute("data-copy"));
      var text = pre.textContent, label = btn.textContent;
      function done(msg) { btn.textContent = msg; setTimeout(function () { btn.textContent = label; }, 1500); }
      function selectIt() {
        var range = document.createRange(); range.selectNodeContents(pre);
        var sel = window.getSelection(); sel.removeAllRanges(); sel.addRange(range);
        done("Selected: press Ctrl+C");
      }
      if (navigator.clipboard && navigator.clipboard.writeText) {
        navigator.clipboard.writeText(text).then(function () { done("Copied"); }, selectIt);
      } else selectIt();
    });
  }

  /** Set up every viewer in ``scope`` not set up yet; the report page's is window.shadecmpViewer. */
  function start(scope) {
    scope = scope || document;
    Array.prototype.forEach.call(scope.querySelectorAll("button.copy:not([data-ready])"), function (b) {
      b.setAttribute("data-ready", "true"); setupCopy(b);
    });
    Array.prototype.forEach.call(scope.querySelectorAll(".viewer:not([data-ready])"), function (root) {
      var v = setupViewer(root);
      if (root.id === "viewer") window.shadecmpViewer = v;
    });
  }

  var here = document.currentScript && document.currentScript.parentNode;
  if (window.shadecmp && window.shadecmp.start) { window.shadecmp.start(here || document); return; }
  window.shadecmp = { setupViewer: setupViewer, start: start };
  if (document.readyState === "loading") document.addEventListener("DOMContentLoaded", function () { start(); });
  else start(here && here.querySelector && here.querySelector(".viewer") ? here : document);
})();
