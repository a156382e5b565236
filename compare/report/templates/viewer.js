/* shadecmp report: the flip viewer and the copy buttons.
 *
 * Images arrive as <script src="images/<key>.js"> files that set
 * window.SHADECMP_IMAGES[key] = {width, height, type: "float32" | "float16", data: base64},
 * the pixels linear RGB, row 0 at the top, little-endian. Nothing is requested at run time:
 * Chromium refuses requests and <img> pixel reads on file:// pages, but runs local scripts.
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

  function halfToFloat(h) {
    var s = (h & 0x8000) ? -1 : 1, e = (h >> 10) & 0x1f, f = h & 0x3ff;
    if (e === 0) return s * f * Math.pow(2, -24);
    if (e === 31) return f ? NaN : s * Infinity;
    return s * (1 + f / 1024) * Math.pow(2, e - 15);
  }

  /** base64 little-endian float32/float16 → Float32Array of width × height × 3 values. */
  function decodePixels(img) {
    var bin = atob(img.data), n = bin.length, bytes = new Uint8Array(n);
    for (var i = 0; i < n; i++) bytes[i] = bin.charCodeAt(i);
    var count = img.width * img.height * 3, view = new DataView(bytes.buffer), out = new Float32Array(count);
    if (img.type === "float16") {
      if (n !== count * 2) throw new Error("image data: expected " + count * 2 + " bytes, got " + n);
      for (var j = 0; j < count; j++) out[j] = halfToFloat(view.getUint16(2 * j, true));
    } else {
      if (n !== count * 4) throw new Error("image data: expected " + count * 4 + " bytes, got " + n);
      for (var k = 0; k < count; k++) out[k] = view.getFloat32(4 * k, true);
    }
    return out;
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

  function fmt(v) {
    if (v !== v) return "NaN";
    if (!isFinite(v)) return v > 0 ? "+inf" : "-inf";
    if (v === 0) return "0";
    var a = Math.abs(v);
    return (a >= 1e-4 && a < 1e5) ? v.toPrecision(5) : v.toExponential(4);
  }

  // ---- Viewer --------------------------------------------------------------------------

  function setupViewer(root) {
    var buttons = Array.prototype.slice.call(root.querySelectorAll("button.flip"));
    var notes = Array.prototype.slice.call(root.querySelectorAll(".image-note"));
    var canvas = root.querySelector("#viewer-canvas");
    // Pixels are made on the CPU and put whole; a CPU-backed canvas also reads back cheaply.
    var ctx = canvas.getContext("2d", { willReadFrequently: true });
    var viewport = root.querySelector("#viewer-viewport");
    var currentLabel = root.querySelector("#viewer-current");
    var readout = root.querySelector("#viewer-readout");
    var slider = root.querySelector("#viewer-exposure");
    var evOut = root.querySelector("#viewer-exposure-value");
    var zoomOut = root.querySelector("#viewer-zoom-value");
    var store = window.SHADECMP_IMAGES || {};

    var images = buttons.map(function (btn) {
      var key = btn.getAttribute("data-key"), img = store[key];
      if (!img) throw new Error("viewer: images/" + key + ".js did not load (is it beside index.html?)");
      return {
        key: key, label: btn.querySelector(".flip-label").textContent,
        digit: (btn.querySelector("kbd") || {}).textContent || "",
        width: img.width, height: img.height, px: decodePixels(img)
      };
    });
    var W = images[0].width, H = images[0].height;
    var state = { current: 0, ev: 0, scale: 1, panX: 0, panY: 0, fitted: true, mouse: null };
    var cache = {};          // image index → ImageData at state.ev

    function render() {
      var i = state.current;
      if (!cache[i]) cache[i] = toImageData(ctx, images[i].px, W, H, state.ev);
      ctx.putImageData(cache[i], 0, 0);
      updateReadout();
    }

    function select(i) {
      if (i < 0 || i >= images.length) return;
      state.current = i;
      buttons.forEach(function (b, j) { b.setAttribute("aria-pressed", j === i ? "true" : "false"); });
      notes.forEach(function (p, j) { p.hidden = j !== i; });
      currentLabel.textContent = (images[i].digit ? images[i].digit + " " : "") + images[i].label;
      render();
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
      var px = images[state.current].px, o = 3 * (p.row * W + p.col), g = Math.pow(2, state.ev);
      var r = px[o], gr = px[o + 1], b = px[o + 2], nan = r !== r || gr !== gr || b !== b;
      readout.textContent = "row " + p.row + ", col " + p.col + " · " + images[state.current].label +
        " · linear R " + fmt(r) + "  G " + fmt(gr) + "  B " + fmt(b) +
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
    root.querySelector("#viewer-exposure-reset").addEventListener("click", function () { setExposure(0); });
    root.querySelector("#viewer-zoom-in").addEventListener("click", function () { step(1); });
    root.querySelector("#viewer-zoom-out").addEventListener("click", function () { step(-1); });
    root.querySelector("#viewer-zoom-fit").addEventListener("click", fit);
    root.querySelector("#viewer-zoom-one").addEventListener("click", function () { zoomTo(1); });

    document.addEventListener("keydown", function (e) {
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

  function start() {
    Array.prototype.forEach.call(document.querySelectorAll("button.copy"), setupCopy);
    var root = document.getElementById("viewer");
    if (root) window.shadecmpViewer = setupViewer(root);
  }
  if (document.readyState === "loading") document.addEventListener("DOMContentLoaded", start);
  else start();
})();
