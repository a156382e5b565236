/* shadecmp report: the flip viewer and the copy buttons.
 *
 * Views (keys in brackets): flip between the images [1-9]; an A/B split with a draggable
 * divider [s; B is picked with Shift+1-9 or the B menu, the divider moved by dragging it or
 * with the arrow keys, x swaps A and B]; the difference of A and B [d: |A − B|, again:
 * A − B, again: off] as a colour map with its colour bar, in linear values at the chosen
 * exposure (the bar's ends are ±2^-EV); a region [drag with Shift, or r then drag; Escape
 * clears it]: the mean, 95th percentile and maximum of each channel of every image inside
 * it, and ΔE00 against B (the reference unless another is picked), computed here from the
 * same linear values the page shows (viewer-colour.js, the pipeline of compare.metrics).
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

  var C = window.shadecmpColour, srgb8 = C.srgb8;

  // ---- Encoding ------------------------------------------------------------------------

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

  function nanColour(i, w) {
    var x = i % w, y = (i / w) | 0;
    return (((x >> 2) + (y >> 2)) & 1) ? NAN_B : NAN_A;
  }

  function toImageData(ctx, px, w, h, ev) {
    var out = ctx.createImageData(w, h), d = out.data, g = Math.pow(2, ev);
    for (var i = 0, n = w * h; i < n; i++) {
      var r = px[3 * i], gr = px[3 * i + 1], b = px[3 * i + 2], o = 4 * i;
      if (r !== r || gr !== gr || b !== b) {
        var c = nanColour(i, w);
        d[o] = c[0]; d[o + 1] = c[1]; d[o + 2] = c[2];
      } else {
        d[o] = srgb8(r * g); d[o + 1] = srgb8(gr * g); d[o + 2] = srgb8(b * g);
      }
      d[o + 3] = 255;
    }
    return out;
  }

  /** The difference A − B as a colour map: per pixel the channel of largest |A − B|, its
   * |difference| (viridis over [0, 2^-EV]) or its signed difference (cool-warm over
   * [-2^-EV, 2^-EV]); NaN in either image: the checker. */
  function diffImageData(ctx, pa, pb, w, h, ev, signed) {
    var out = ctx.createImageData(w, h), d = out.data, g = Math.pow(2, ev);
    for (var i = 0, n = w * h; i < n; i++) {
      var o = 4 * i, k = 3 * i, c;
      var d0 = pa[k] - pb[k], d1 = pa[k + 1] - pb[k + 1], d2 = pa[k + 2] - pb[k + 2];
      if (d0 !== d0 || d1 !== d1 || d2 !== d2) c = nanColour(i, w);
      else {
        var v = largest(d0, d1, d2);
        c = signed ? C.colormap("coolwarm", (v * g + 1) / 2) : C.colormap("viridis", Math.abs(v) * g);
      }
      d[o] = c[0]; d[o + 1] = c[1]; d[o + 2] = c[2]; d[o + 3] = 255;
    }
    return out;
  }

  /** The difference of largest magnitude among three (the first of equals), with its sign. */
  function largest(d0, d1, d2) {
    var v = d0;
    if (Math.abs(d1) > Math.abs(v)) v = d1;
    if (Math.abs(d2) > Math.abs(v)) v = d2;
    return v;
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
    var labelB = part("viewer-current-b");
    var readout = part("viewer-readout");
    var slider = part("viewer-exposure");
    var evOut = part("viewer-exposure-value");
    var zoomOut = part("viewer-zoom-value");
    var divider = part("viewer-divider");
    var menuB = part("viewer-b");
    var bar = part("viewer-colorbar"), barCanvas = part("viewer-colorbar-canvas");
    var box = part("viewer-region-box"), statsPanel = part("viewer-region-stats");
    var viewButtons = Array.prototype.slice.call(root.querySelectorAll("button.viewer-view"));
    var regionButton = part("viewer-region-tool");

    var images = buttons.map(function (btn) {
      return {
        key: btn.getAttribute("data-key"), src: btn.getAttribute("data-src"),
        label: btn.querySelector(".flip-label").textContent,
        digit: (btn.querySelector("kbd") || {}).textContent || "",
        px: null, digits: 5, loading: null
      };
    });
    var W = canvas.width, H = canvas.height;
    var reference = Math.max(0, Math.min(images.length - 1, parseInt(root.getAttribute("data-reference") || "0", 10)));
    var state = { current: 0, b: reference, view: "flip", signed: false, split: Math.round(W / 2), ev: 0, scale: 1,
                  panX: 0, panY: 0, fitted: true, mouse: null, regionTool: false, region: null, stats: null };
    var cache = {};          // image index → ImageData at state.ev
    var diffCache = null;    // {key, data}
    var regionRun = 0;

    function name(i) { return (images[i].digit ? images[i].digit + " " : "") + images[i].label; }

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

    // ---- Drawing: the view of A (and B) at the exposure ----
    function shown() { return state.view === "flip" ? [state.current] : [state.current, state.b]; }
    function drawKey() { return state.view + " " + shown().join(" ") + (state.view === "diff" && state.signed ? " signed" : ""); }

    function imageData(i) {
      if (!cache[i]) cache[i] = toImageData(ctx, images[i].px, W, H, state.ev);
      return cache[i];
    }

    function composite() {          // A left of the divider, B from it on
      var a = imageData(state.current).data, b = imageData(state.b).data;
      var out = ctx.createImageData(W, H), d = out.data, cut = 4 * state.split, row = 4 * W;
      for (var y = 0; y < H; y++) {
        var o = y * row;
        d.set(a.subarray(o, o + cut), o);
        d.set(b.subarray(o + cut, o + row), o + cut);
      }
      return out;
    }

    function render() {
      var need = shown();
      if (need.some(function (i) { return !images[i].px; })) { updateReadout(); return; }
      if (state.view === "flip") ctx.putImageData(imageData(state.current), 0, 0);
      else if (state.view === "split") ctx.putImageData(composite(), 0, 0);
      else {
        var key = drawKey() + " " + state.ev;
        if (!diffCache || diffCache.key !== key)
          diffCache = { key: key, data: diffImageData(ctx, images[state.current].px, images[state.b].px, W, H,
                                                      state.ev, state.signed) };
        ctx.putImageData(diffCache.data, 0, 0);
      }
      if (!root.hasAttribute("data-first-draw-ms")) root.setAttribute("data-first-draw-ms", performance.now().toFixed(1));
      root.setAttribute("data-drawn", String(state.current));
      root.setAttribute("data-drawn-key", drawKey());
      root.classList.remove("viewer-loading");
      labels(); drawBar(); updateReadout();
    }

    function labels() {
      var a = name(state.current), b = name(state.b);
      currentLabel.textContent = state.view === "flip" ? a : state.view === "split" ? "A: " + a
        : (state.signed ? "A − B: " : "|A − B|: ") + a + " − " + b;
      labelB.textContent = "B: " + b;
      labelB.hidden = state.view !== "split";
    }

    function show() {
      var need = shown();
      buttons.forEach(function (btn, j) { btn.setAttribute("aria-pressed", j === state.current ? "true" : "false"); });
      notes.forEach(function (p, j) { p.hidden = j !== state.current; });
      viewButtons.forEach(function (btn) {
        btn.setAttribute("aria-pressed", btn.getAttribute("data-view") === state.view ? "true" : "false");
      });
      menuB.value = String(state.b);
      root.setAttribute("data-view", state.view);
      divider.hidden = state.view !== "split";
      bar.hidden = state.view !== "diff";
      place();
      labels();
      if (need.every(function (i) { return images[i].px; })) { render(); return; }
      root.classList.add("viewer-loading");
      currentLabel.textContent += " (loading…)";
      var key = drawKey();
      Promise.all(need.map(load)).then(function () {
        if (drawKey() === key) render();
      }, function (err) {
        currentLabel.textContent = name(state.current) + ": not shown";
        readout.textContent = String(err.message || err);
        readout.classList.add("viewer-error");
        throw err;              // reported on the console too
      });
    }

    function select(i) {
      if (i < 0 || i >= images.length) return;
      state.current = i;
      show();
    }

    function selectB(i) {
      if (i < 0 || i >= images.length) return;
      state.b = i;
      show();
      if (state.region) computeRegion();
    }

    function setView(view, signed) {
      state.view = view;
      if (signed !== undefined) state.signed = signed;
      show();
    }

    function cycleDiff() {          // off → |A − B| → A − B → off
      if (state.view !== "diff") setView("diff", false);
      else if (!state.signed) setView("diff", true);
      else setView("flip");
    }

    function setExposure(ev) {
      ev = Math.max(EV_MIN, Math.min(EV_MAX, Math.round(ev * 10) / 10));
      if (ev !== state.ev) { state.ev = ev; cache = {}; }
      slider.value = String(ev);
      evOut.textContent = (ev >= 0 ? "+" : "−") + Math.abs(ev).toFixed(1) + " EV";
      render();
    }

    function setSplit(col) {
      state.split = Math.max(0, Math.min(W, Math.round(col)));
      divider.setAttribute("aria-valuenow", String(state.split));
      place();
      if (state.view === "split") render();
    }

    // ---- The colour bar of the difference view ----
    function drawBar() {
      if (state.view !== "diff") return;
      var bw = barCanvas.width, bctx = barCanvas.getContext("2d"), img = bctx.createImageData(bw, 1);
      for (var x = 0; x < bw; x++) {
        var t = (x + 0.5) / bw, c = C.colormap(state.signed ? "coolwarm" : "viridis", t);
        img.data[4 * x] = c[0]; img.data[4 * x + 1] = c[1]; img.data[4 * x + 2] = c[2]; img.data[4 * x + 3] = 255;
      }
      for (var y = 0; y < barCanvas.height; y++) bctx.putImageData(img, 0, y);
      var top = Math.pow(2, -state.ev), lo = state.signed ? -top : 0;
      bar.setAttribute("data-min", String(lo));
      bar.setAttribute("data-max", String(top));
      part("viewer-colorbar-min").textContent = fmt(lo, 3);
      part("viewer-colorbar-mid").textContent = fmt(state.signed ? 0 : top / 2, 3);
      part("viewer-colorbar-max").textContent = fmt(top, 3);
      part("viewer-colorbar-what").textContent = (state.signed ? "A − B" : "|A − B|") +
        " of the channel with the largest |A − B|, linear, at " + evOut.textContent;
    }

    // ---- Zoom and pan ----
    function place() {
      canvas.style.width = W * state.scale + "px";
      canvas.style.height = H * state.scale + "px";
      canvas.style.left = Math.round(state.panX) + "px";
      canvas.style.top = Math.round(state.panY) + "px";
      divider.style.left = Math.round(state.panX) + state.split * state.scale + "px";
      var pct = state.scale * 100;
      zoomOut.textContent = (pct >= 10 ? Math.round(pct) : pct.toFixed(1)) + "%";
      root.setAttribute("data-scale", String(state.scale));
      placeBox();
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

    function pixelAt(mx, my, clamp) {
      var col = Math.floor((mx - Math.round(state.panX)) / state.scale);
      var row = Math.floor((my - Math.round(state.panY)) / state.scale);
      if (clamp) return { row: Math.max(0, Math.min(H - 1, row)), col: Math.max(0, Math.min(W - 1, col)) };
      return (col >= 0 && col < W && row >= 0 && row < H) ? { row: row, col: col } : null;
    }

    function values(i, o) {
      var im = images[i], px = im.px, n = im.digits;
      return "R " + fmt(px[o], n) + "  G " + fmt(px[o + 1], n) + "  B " + fmt(px[o + 2], n);
    }

    function updateReadout() {
      var p = state.mouse && pixelAt(state.mouse.x, state.mouse.y);
      if (!p) { readout.textContent = "Point at the image to read a pixel."; return; }
      var o = 3 * (p.row * W + p.col), g = Math.pow(2, state.ev), where = "row " + p.row + ", col " + p.col;
      var i = state.view === "split" && p.col >= state.split ? state.b : state.current, im = images[i];
      if (shown().some(function (j) { return !images[j].px; })) { readout.textContent = where + " · loading…"; return; }
      var px = im.px, r = px[o], gr = px[o + 1], b = px[o + 2], nan = r !== r || gr !== gr || b !== b;
      if (state.view === "diff") {
        var pa = images[state.current].px, pb = images[state.b].px, n = Math.min(images[state.current].digits,
                                                                                 images[state.b].digits);
        var d0 = pa[o] - pb[o], d1 = pa[o + 1] - pb[o + 1], d2 = pa[o + 2] - pb[o + 2];
        readout.textContent = where + " · A − B: R " + fmt(d0, n) + "  G " + fmt(d1, n) + "  B " + fmt(d2, n) +
          " · A " + values(state.current, o) + " · B " + values(state.b, o);
      } else {
        readout.textContent = where + " · " + im.label + " · linear " + values(i, o) +
          (nan ? " · NaN" : " · shown sRGB " + srgb8(r * g) + " " + srgb8(gr * g) + " " + srgb8(b * g));
      }
      readout.setAttribute("data-row", p.row);
      readout.setAttribute("data-col", p.col);
    }

    // ---- The region: a rectangle of image pixels, its statistics ----
    function placeBox() {
      var r = state.region;
      box.hidden = !r;
      if (!r) return;
      box.style.left = Math.round(state.panX) + r.x0 * state.scale + "px";
      box.style.top = Math.round(state.panY) + r.y0 * state.scale + "px";
      box.style.width = (r.x1 - r.x0 + 1) * state.scale + "px";
      box.style.height = (r.y1 - r.y0 + 1) * state.scale + "px";
    }

    function setRegion(x0, y0, x1, y1) {    // inclusive pixel bounds, any order
      state.region = { x0: Math.min(x0, x1), y0: Math.min(y0, y1), x1: Math.max(x0, x1), y1: Math.max(y0, y1) };
      placeBox();
    }

    function clearRegion() {
      state.region = null; state.stats = null; regionRun++;
      placeBox();
      statsPanel.hidden = true;
      root.removeAttribute("data-region");
    }

    function stats(sorted, sum) {
      var n = sorted.length;
      return { mean: n ? sum / n : NaN, p95: C.percentile(sorted, 95), max: n ? sorted[n - 1] : NaN };
    }

    function labOf(i) {            // an image's L*a*b*, made once (the region's ΔE00)
      if (!images[i].lab) images[i].lab = C.linearRGB_to_Lab_array(images[i].px);
      return images[i].lab;
    }

    function regionStats(r) {
      var ref = images[state.b].px, rows = [], wr = r.x1 - r.x0 + 1, count = wr * (r.y1 - r.y0 + 1);
      var refLab = labOf(state.b);
      images.forEach(function (im, i) {
        var px = im.px, ch = [new Float64Array(count), new Float64Array(count), new Float64Array(count)];
        var lab = i === state.b ? null : labOf(i);
        var sums = [0, 0, 0], n = 0, de = i === state.b ? null : new Float64Array(count), nd = 0, deSum = 0;
        for (var y = r.y0; y <= r.y1; y++) for (var x = r.x0; x <= r.x1; x++) {
          var o = 3 * (y * W + x), v0 = px[o], v1 = px[o + 1], v2 = px[o + 2];
          if (v0 !== v0 || v1 !== v1 || v2 !== v2 || !isFinite(v0 + v1 + v2)) continue;
          ch[0][n] = v0; ch[1][n] = v1; ch[2][n] = v2; sums[0] += v0; sums[1] += v1; sums[2] += v2; n++;
          if (de) {
            var q0 = ref[o], q1 = ref[o + 1], q2 = ref[o + 2];
            if (q0 !== q0 || q1 !== q1 || q2 !== q2 || !isFinite(q0 + q1 + q2)) continue;
            var e = C.deltaE00Of(lab[o], lab[o + 1], lab[o + 2], refLab[o], refLab[o + 1], refLab[o + 2]);
            de[nd++] = e; deSum += e;
          }
        }
        var per = ch.map(function (a, c) { return stats(a.subarray(0, n).sort(), sums[c]); });
        rows.push({ index: i, label: im.label, pixels: n,
                    mean: per.map(function (s) { return s.mean; }), p95: per.map(function (s) { return s.p95; }),
                    max: per.map(function (s) { return s.max; }),
                    de2000: de ? Object.assign({ pixels: nd }, stats(de.subarray(0, nd).sort(), deSum)) : null });
      });
      return { x0: r.x0, y0: r.y0, x1: r.x1, y1: r.y1, width: wr, height: r.y1 - r.y0 + 1, reference: state.b,
               reference_label: images[state.b].label, rows: rows };
    }

    function computeRegion() {
      var r = state.region, run = ++regionRun;
      if (!r) return;
      statsPanel.hidden = false;
      statsPanel.textContent = "Region " + r.x0 + "–" + r.x1 + " × " + r.y0 + "–" + r.y1 + ": computing…";
      Promise.all(images.map(function (im, i) { return load(i); })).then(function () {
        if (run !== regionRun) return;
        state.stats = regionStats(r);
        showStats(state.stats);
        root.setAttribute("data-region", String(run));
      });
    }

    function cell(tr, text, cls) {
      var td = document.createElement(tr.parentNode && tr.parentNode.tagName === "THEAD" ? "th" : "td");
      td.textContent = text;
      if (cls) td.className = cls;
      tr.appendChild(td);
      return td;
    }

    function showStats(s) {
      statsPanel.textContent = "";
      var cap = document.createElement("p");
      cap.className = "region-caption";
      cap.textContent = "Region: columns " + s.x0 + "–" + s.x1 + ", rows " + s.y0 + "–" + s.y1 + " (" + s.width + "×" +
        s.height + " pixels). Linear R, G, B: mean / 95th percentile / max of the pixels with no NaN; ΔE00 against B (" +
        s.reference_label + "): mean / 95th percentile / max.";
      statsPanel.appendChild(cap);
      var table = document.createElement("table"), head = document.createElement("thead"),
        body = document.createElement("tbody"), tr = document.createElement("tr");
      head.appendChild(tr);
      ["image", "pixels", "mean R G B", "p95 R G B", "max R G B", "ΔE00 vs B"].forEach(function (t) { cell(tr, t); });
      table.appendChild(head); table.appendChild(body);
      s.rows.forEach(function (row) {
        var r = document.createElement("tr");
        body.appendChild(r);
        r.setAttribute("data-index", row.index);
        cell(r, (images[row.index].digit ? images[row.index].digit + " " : "") + row.label, "text");
        cell(r, String(row.pixels), "num");
        ["mean", "p95", "max"].forEach(function (k) {
          cell(r, row[k].map(function (v) { return fmt(v, 4); }).join("  "), "num");
        });
        cell(r, row.de2000 ? [row.de2000.mean, row.de2000.p95, row.de2000.max].map(function (v) { return fmt(v, 3); })
          .join(" / ") : "(B)", "num");
      });
      statsPanel.appendChild(table);
    }

    function setRegionTool(on) {
      state.regionTool = on;
      regionButton.setAttribute("aria-pressed", on ? "true" : "false");
      viewport.classList.toggle("region-tool", on);
    }

    // ---- Pointer: pan, drag the divider, draw a region ----
    var drag = null, wheelAcc = 0;
    function local(e) {
      var rect = viewport.getBoundingClientRect();
      return { x: e.clientX - rect.left - viewport.clientLeft, y: e.clientY - rect.top - viewport.clientTop };
    }
    viewport.addEventListener("pointerdown", function (e) {
      if (e.button !== 0) return;
      var m = local(e);
      if (e.target === divider || divider.contains(e.target)) drag = { kind: "divider" };
      else if (e.shiftKey || state.regionTool) {
        var p = pixelAt(m.x, m.y, true);
        drag = { kind: "region", row: p.row, col: p.col };
        setRegion(p.col, p.row, p.col, p.row);
      } else drag = { kind: "pan", x: e.clientX, y: e.clientY, panX: state.panX, panY: state.panY };
      viewport.setPointerCapture(e.pointerId);
      viewport.classList.add("dragging");
      e.preventDefault();
    });
    viewport.addEventListener("pointermove", function (e) {
      state.mouse = local(e);
      if (drag && drag.kind === "pan") {
        state.panX = drag.panX + e.clientX - drag.x; state.panY = drag.panY + e.clientY - drag.y;
        state.fitted = false;
        place();
      } else if (drag && drag.kind === "divider") {
        setSplit((state.mouse.x - Math.round(state.panX)) / state.scale);
      } else if (drag && drag.kind === "region") {
        var p = pixelAt(state.mouse.x, state.mouse.y, true);
        setRegion(drag.col, drag.row, p.col, p.row);
      }
      updateReadout();
    });
    function endDrag(e) {
      if (!drag) return;
      var kind = drag.kind;
      drag = null;
      viewport.classList.remove("dragging");
      if (viewport.hasPointerCapture(e.pointerId)) viewport.releasePointerCapture(e.pointerId);
      if (kind === "region") computeRegion();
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
    viewButtons.forEach(function (b) {
      b.addEventListener("click", function () {
        var v = b.getAttribute("data-view");
        setView(v, v === "diff" ? b.getAttribute("data-signed") === "true" : undefined);
      });
    });
    menuB.addEventListener("change", function () { selectB(parseInt(menuB.value, 10)); menuB.blur(); });  // keys act again
    regionButton.addEventListener("click", function () { setRegionTool(!state.regionTool); });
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
      var k = e.key, digit = /^Digit[1-9]$/.test(e.code || "") ? Number(e.code.slice(5)) : 0;
      if (e.shiftKey && digit) selectB(digit - 1);                 // Shift+1-9: B
      else if (k >= "1" && k <= "9" && k.length === 1) select(Number(k) - 1);
      else if (k === "+" || k === "=") setExposure(state.ev + EV_KEY_STEP);
      else if (k === "-" || k === "_") setExposure(state.ev - EV_KEY_STEP);
      else if (k === "0") setExposure(0);
      else if (k === "]") step(1);
      else if (k === "[") step(-1);
      else if (k === "f" || k === "F") fit();
      else if (k === "s" || k === "S") setView(state.view === "split" ? "flip" : "split");
      else if (k === "d" || k === "D") cycleDiff();
      else if (k === "x" || k === "X") { var a = state.current; state.current = state.b; state.b = a; show(); }
      else if (k === "r" || k === "R") setRegionTool(!state.regionTool);
      else if (k === "Escape" && (state.region || state.regionTool)) { if (state.region) clearRegion(); else setRegionTool(false); }
      else if ((k === "ArrowLeft" || k === "ArrowRight") && state.view === "split")
        setSplit(state.split + (k === "ArrowLeft" ? -1 : 1) * (e.shiftKey ? 10 : 1));
      else return;
      e.preventDefault();
    });

    // A viewer inserted before it is laid out (a notebook cell) has no size yet: fit when it gets one.
    if (window.ResizeObserver) new ResizeObserver(function () { if (state.fitted) fit(); }).observe(viewport);
    divider.setAttribute("aria-valuemax", String(W));
    setSplit(state.split);
    fit();
    select(0);
    setExposure(0);
    root.setAttribute("data-ready", "true");
    return {
      get current() { return state.current; }, get label() { return images[state.current].label; },
      get b() { return state.b; }, get view() { return state.view; }, get signed() { return state.signed; },
      get split() { return state.split; }, get drawKey() { return drawKey(); },
      get region() { return state.stats; },
      get exposure() { return state.ev; }, get scale() { return state.scale; },
      get width() { return W; }, get height() { return H; },
      select: select, selectB: selectB, setView: setView, setSplit: setSplit, setExposure: setExposure,
      setRegion: function (x0, y0, x1, y1) { setRegion(x0, y0, x1, y1); computeRegion(); }, clearRegion: clearRegion,
      zoomTo: zoomTo, fit: fit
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
