/* shadecmp viewer: the colour science and statistics the viewer computes in the page.
 *
 * Pure functions on numbers and typed arrays, no page access, exposed as
 * window.shadecmpColour (compare/report/html.py writes this file and viewer.js as one
 * assets/viewer.js; a notebook cell inlines both):
 *
 *   srgb8(c)                  linear value -> sRGB-encoded 8-bit code (IEC 61966-2-1), clipped
 *   RGB_to_XYZ_matrix()       linear sRGB -> CIE XYZ (white Y = 1), derived from the primaries
 *   linearRGB_to_Lab(r, g, b) linear sRGB -> CIE L*a*b* (D65, 2 degree observer)
 *   linearRGB_to_Lab_array(px)  the same for interleaved pixels
 *   deltaE00Lab(L1, L2)       CIEDE2000 of two L*a*b* triples (Sharma, Wu & Dalal 2005);
 *                             deltaE00Of(L1, a1, b1, L2, a2, b2) the same on six numbers
 *   deltaE00(rgb1, rgb2)      the same for two linear sRGB triples
 *   percentile(sorted, q)     numpy's default ("linear") percentile of sorted values
 *   colormap(name, t)         [r, g, b] 8-bit of a colour map at t in [0, 1]
 *
 * The pipeline is compare.metrics' (the report's ΔE00 maps): linear sRGB -> XYZ by the
 * matrix derived from the sRGB primaries and the D65 whitepoint (not the rounded published
 * one), XYZ -> L*a*b* against D65's XYZ with Y = 1, then CIEDE2000 with k_L = k_C = k_H = 1.
 *
 * References: IEC 61966-2-1:1999 (sRGB); CIE 15:2004 (L*a*b*); G. Sharma, W. Wu and
 * E. N. Dalal, "The CIEDE2000 color-difference formula: implementation notes, supplementary
 * test data, and mathematical observations", Color Res. Appl. 30(1), 2005 (equations 1-17).
 */
(function () {
  "use strict";
  if (window.shadecmpColour) return;

  /** Linear value -> sRGB-encoded 8-bit code (IEC 61966-2-1), clipped to [0, 1]. */
  function srgb8(c) {
    if (!(c > 0)) return 0;          // negative, zero (NaN is handled by the caller)
    if (c >= 1) return 255;
    var e = c <= 0.0031308 ? 12.92 * c : 1.055 * Math.pow(c, 1 / 2.4) - 0.055;
    return Math.round(e * 255);
  }

  // ---- linear sRGB -> XYZ -> L*a*b* ---------------------------------------------------------

  var PRIMARIES = [[0.64, 0.33], [0.30, 0.60], [0.15, 0.06]];     // IEC 61966-2-1: R, G, B (x, y)
  var WHITE_D65 = [0.3127, 0.3290];                              // CIE D65, 2 degree observer (x, y)

  function xy_to_XYZ(xy) { return [xy[0] / xy[1], 1, (1 - xy[0] - xy[1]) / xy[1]]; }

  function solve3(M, v) {            // M x = v, Cramer's rule (M is 3 x 3)
    function det(A) {
      return A[0][0] * (A[1][1] * A[2][2] - A[1][2] * A[2][1]) - A[0][1] * (A[1][0] * A[2][2] - A[1][2] * A[2][0]) +
        A[0][2] * (A[1][0] * A[2][1] - A[1][1] * A[2][0]);
    }
    var d = det(M), out = [];
    for (var k = 0; k < 3; k++) {
      var A = M.map(function (row, i) { return row.map(function (x, j) { return j === k ? v[i] : x; }); });
      out.push(det(A) / d);
    }
    return out;
  }

  var MATRIX = null;
  /** The normalised primary matrix: columns are the primaries' XYZ scaled so that RGB (1, 1, 1) is D65's XYZ. */
  function RGB_to_XYZ_matrix() {
    if (MATRIX) return MATRIX;
    var P = PRIMARIES.map(xy_to_XYZ);                              // rows: R, G, B
    var columns = [[P[0][0], P[1][0], P[2][0]], [P[0][1], P[1][1], P[2][1]], [P[0][2], P[1][2], P[2][2]]];
    var S = solve3(columns, xy_to_XYZ(WHITE_D65));
    MATRIX = columns.map(function (row) { return row.map(function (x, j) { return x * S[j]; }); });
    return MATRIX;
  }

  var WHITE_XYZ = xy_to_XYZ(WHITE_D65);
  var EPS = 216 / 24389, KAPPA = 24389 / 27;                     // CIE 15: (6/29)^3 and (29/3)^3

  function labF(t) { return t > EPS ? Math.cbrt(t) : (KAPPA * t + 16) / 116; }

  /** Linear sRGB pixels (interleaved R, G, B) -> interleaved L*, a*, b* (a Float64Array). */
  function linearRGB_to_Lab_array(px) {
    var out = new Float64Array(px.length);
    for (var i = 0; i < px.length; i += 3) {
      var lab = linearRGB_to_Lab(px[i], px[i + 1], px[i + 2]);
      out[i] = lab[0]; out[i + 1] = lab[1]; out[i + 2] = lab[2];
    }
    return out;
  }

  /** Linear sRGB (white 1) -> [L*, a*, b*] (D65), L* in [0, 100] for [0, 1]. */
  function linearRGB_to_Lab(r, g, b) {
    var M = RGB_to_XYZ_matrix();
    var X = M[0][0] * r + M[0][1] * g + M[0][2] * b;
    var Y = M[1][0] * r + M[1][1] * g + M[1][2] * b;
    var Z = M[2][0] * r + M[2][1] * g + M[2][2] * b;
    var fx = labF(X / WHITE_XYZ[0]), fy = labF(Y / WHITE_XYZ[1]), fz = labF(Z / WHITE_XYZ[2]);
    return [116 * fy - 16, 500 * (fx - fy), 200 * (fy - fz)];
  }

  // ---- CIEDE2000 (Sharma, Wu & Dalal 2005) --------------------------------------------------

  var DEG = Math.PI / 180, POW25_7 = Math.pow(25, 7);

  function hueDegrees(b, ap) {       // eq. 4: h' = atan2(b*, a'), in [0, 360); 0 when both are 0
    if (b === 0 && ap === 0) return 0;
    var h = Math.atan2(b, ap) / DEG;
    return h < 0 ? h + 360 : h;
  }

  /** ΔE00 of two L*a*b* triples (k_L = k_C = k_H = 1). */
  function deltaE00Lab(lab1, lab2) { return deltaE00Of(lab1[0], lab1[1], lab1[2], lab2[0], lab2[1], lab2[2]); }

  /** The same on six numbers (no arrays: a region's loop calls it for every pixel). */
  function deltaE00Of(L1, a1, b1, L2, a2, b2) {
    // eq. 2-5: a' with the G correction, C' and h'
    var Cab = (Math.hypot(a1, b1) + Math.hypot(a2, b2)) / 2, Cab7 = Math.pow(Cab, 7);
    var G = 0.5 * (1 - Math.sqrt(Cab7 / (Cab7 + POW25_7)));
    var ap1 = (1 + G) * a1, ap2 = (1 + G) * a2;
    var Cp1 = Math.hypot(ap1, b1), Cp2 = Math.hypot(ap2, b2);
    var hp1 = hueDegrees(b1, ap1), hp2 = hueDegrees(b2, ap2);
    // eq. 8-10: ΔL', ΔC', Δh', ΔH'
    var dL = L2 - L1, dC = Cp2 - Cp1, dh = 0, CC = Cp1 * Cp2;
    if (CC !== 0) {
      dh = hp2 - hp1;
      if (dh > 180) dh -= 360; else if (dh < -180) dh += 360;
    }
    var dH = 2 * Math.sqrt(CC) * Math.sin(dh / 2 * DEG);
    // eq. 12-14: the means L̄', C̄', h̄'
    var Lm = (L1 + L2) / 2, Cm = (Cp1 + Cp2) / 2, hm = hp1 + hp2;
    if (CC !== 0) {
      if (Math.abs(hp1 - hp2) <= 180) hm = hm / 2;
      else hm = hm < 360 ? (hm + 360) / 2 : (hm - 360) / 2;
    }
    // eq. 15-17: the weights and the rotation term
    var T = 1 - 0.17 * Math.cos((hm - 30) * DEG) + 0.24 * Math.cos(2 * hm * DEG) +
      0.32 * Math.cos((3 * hm + 6) * DEG) - 0.20 * Math.cos((4 * hm - 63) * DEG);
    var dTheta = 30 * Math.exp(-Math.pow((hm - 275) / 25, 2));
    var Cm7 = Math.pow(Cm, 7), RC = 2 * Math.sqrt(Cm7 / (Cm7 + POW25_7));
    var Lm50 = (Lm - 50) * (Lm - 50);
    var SL = 1 + 0.015 * Lm50 / Math.sqrt(20 + Lm50), SC = 1 + 0.045 * Cm, SH = 1 + 0.015 * Cm * T;
    var RT = -Math.sin(2 * dTheta * DEG) * RC;
    var l = dL / SL, c = dC / SC, h = dH / SH;
    return Math.sqrt(l * l + c * c + h * h + RT * c * h);
  }

  /** ΔE00 of two linear sRGB triples (the report's de2000). */
  function deltaE00(rgb1, rgb2) {
    return deltaE00Lab(linearRGB_to_Lab(rgb1[0], rgb1[1], rgb1[2]), linearRGB_to_Lab(rgb2[0], rgb2[1], rgb2[2]));
  }

  // ---- Statistics ---------------------------------------------------------------------------

  /** The q-th percentile (0-100) of ascending ``sorted`` values, as numpy.percentile's default:
   * linear interpolation between the values at ranks floor and ceil of (n - 1) q / 100. */
  function percentile(sorted, q) {
    var n = sorted.length;
    if (!n) return NaN;
    var pos = (n - 1) * q / 100, lo = Math.floor(pos), hi = Math.min(lo + 1, n - 1), f = pos - lo;
    return f === 0 ? sorted[lo] : sorted[lo] + (sorted[hi] - sorted[lo]) * f;
  }

  // ---- Colour maps (8-bit sRGB control points, linearly interpolated) -----------------------

  var MAPS = {
    // viridis (van der Walt & Smith 2015, matplotlib's) at t = 0, 1/32, ..., 1
    viridis: [[68, 1, 84], [71, 13, 96], [72, 24, 106], [72, 35, 116], [71, 45, 123], [69, 55, 129], [66, 64, 134],
              [62, 73, 137], [59, 82, 139], [55, 91, 141], [51, 99, 141], [47, 107, 142], [44, 114, 142], [41, 122, 142],
              [38, 130, 142], [35, 137, 142], [33, 145, 140], [31, 152, 139], [31, 160, 136], [34, 167, 133],
              [40, 174, 128], [50, 182, 122], [63, 188, 115], [78, 195, 107], [94, 201, 98], [112, 207, 87],
              [132, 212, 75], [152, 216, 62], [173, 220, 48], [194, 223, 35], [216, 226, 25], [236, 229, 27],
              [253, 231, 37]],
    // cool to warm (Moreland 2009, matplotlib's coolwarm) at t = 0, 1/32, ..., 1: -max, 0 (grey), +max
    coolwarm: [[59, 76, 192], [68, 90, 204], [78, 104, 216], [88, 117, 225], [98, 130, 234], [108, 143, 241],
               [119, 154, 247], [130, 166, 251], [141, 176, 254], [152, 185, 255], [163, 194, 254], [174, 201, 252],
               [185, 208, 249], [195, 213, 244], [204, 217, 237], [213, 219, 229], [221, 220, 220], [229, 216, 209],
               [236, 211, 197], [241, 204, 184], [245, 196, 172], [247, 186, 159], [247, 176, 147], [246, 165, 134],
               [244, 152, 122], [240, 139, 110], [235, 125, 98], [228, 110, 86], [221, 95, 75], [212, 78, 65],
               [202, 59, 55], [190, 36, 46], [180, 4, 38]]
  };

  /** [r, g, b] 8-bit of colour map ``name`` at t in [0, 1] (clipped). */
  function colormap(name, t) {
    var stops = MAPS[name], k = stops.length - 1;
    t = t !== t ? 0 : Math.max(0, Math.min(1, t)) * k;
    var i = Math.min(Math.floor(t), k - 1), f = t - i, a = stops[i], b = stops[i + 1];
    return [Math.round(a[0] + (b[0] - a[0]) * f), Math.round(a[1] + (b[1] - a[1]) * f),
            Math.round(a[2] + (b[2] - a[2]) * f)];
  }

  window.shadecmpColour = {
    srgb8: srgb8, RGB_to_XYZ_matrix: RGB_to_XYZ_matrix, linearRGB_to_Lab: linearRGB_to_Lab,
    linearRGB_to_Lab_array: linearRGB_to_Lab_array, deltaE00Lab: deltaE00Lab, deltaE00Of: deltaE00Of,
    deltaE00: deltaE00, percentile: percentile, colormap: colormap, MAPS: MAPS
  };
})();
