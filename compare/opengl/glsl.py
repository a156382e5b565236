"""Per-pixel Phong shading in real OpenGL: a GLSL 1.20 program over the fixed-function state.

The program reads OpenGL's own lighting state — ``gl_LightSource[i]`` (position and spot
direction as GL transformed them at ``glLightfv``, colours, cutoff and its cosine,
exponent, attenuation), ``gl_FrontMaterial``/``gl_BackMaterial``, ``gl_LightModel.ambient``
— which :mod:`compare.opengl.state` sets with the same calls as for the fixed-function
pipeline, so GL transforms the light positions itself. What GLSL 1.20 has no built-in for
is passed as uniforms set from the same scene values given to ``glLightModeli``:
``local_viewer``, ``two_side``, ``separate_specular``, and ``options.specular``
(``phong_specular``: the seed's R·V instead of Blinn's half vector), ``options.clamp``
(``clamp_colors``) and, per object, ``lit`` (``GL_LIGHTING``).

Per fragment, exactly docs/design.md §3 (OpenGL 2.1 section 2.14.1 evaluated per pixel):

- the vertex shader passes the eye-space position V = (modelview · vertex).xyz and
  normal N = ``gl_NormalMatrix`` · normal (not normalised) as varyings, which GL
  interpolates perspective-correctly; ``gl_Position = ftransform()`` (the fixed-function
  position, so coverage is the fixed-function pipeline's);
- the fragment shader renormalises n = N/|N| (0 stays 0); two-sided lighting with
  ``!gl_FrontFacing`` takes the back material and −n;
- c = e_m + a_m·a_global + Σ_i att_i·spot_i·[a_m·a_i + (n⊙L_i)·d_m·d_i + f_i·(n⊙h_i)^s·s_m·s_i]
  with L_i = normalize(P_i.xyz/P_i.w − V), att_i = 1/(k0 + k1·d + k2·d²) (positional),
  L_i = normalize(P_i.xyz), att_i = 1 (w = 0); spot_i = (−L_i·ŝ)^e inside
  ``spotCosCutoff``, 0 outside, 1 at cutoff 180 (directional lights too); f_i = [n·L_i > 0];
  h_i = normalize(L_i + E) with E = (0, 0, 1) or normalize(−V) (local viewer), or R·E with
  R = 2(n·L)n − L (``phong_specular``); x^0 = 1 for shininess and spot exponent 0;
- separate specular: the specular sum is a second colour; with ``clamp_colors`` each sum
  is clamped to [0, 1] (GL's vertex-colour clamp), then their sum (the colour-sum clamp);
  ``GL_CLAMP_FRAGMENT_COLOR`` clamps once more (a no-op then);
- alpha: the material's diffuse alpha (lit), ``gl_Color``'s alpha (unlit).

The program is compiled once per light count (:func:`program`) and bound for a frame by
:func:`use_program`; :func:`compare.opengl.frames.frames_of` draws Phong's frames with it,
and :func:`compare.opengl.render.render_glsl` reads one back (the GL calls, in order, are
listed there).
"""

from __future__ import annotations

__all__ = ["VERTEX_SHADER", "FRAGMENT_SHADER", "UNIFORMS", "program", "use_program"]

VERTEX_SHADER = """#version 120
// Eye-space position and normal, interpolated perspective-correctly (smooth varyings).
varying vec3 V;     // eye space
varying vec3 N;     // eye space: inverse transpose of the modelview's upper 3x3, not normalised

void main()
{
    vec4 P = gl_ModelViewMatrix * gl_Vertex;
    V = P.xyz / P.w;
    N = gl_NormalMatrix * gl_Normal;
    gl_FrontColor = gl_Color;
    gl_Position = ftransform();
}
"""

FRAGMENT_SHADER = """#version 120
#define NUM_LIGHTS {num_lights}

uniform bool phong_specular;     // options.specular = "phong": (R.E)^s instead of (n.h)^s
uniform bool local_viewer;       // GL_LIGHT_MODEL_LOCAL_VIEWER
uniform bool two_side;           // GL_LIGHT_MODEL_TWO_SIDE
uniform bool separate_specular;  // GL_LIGHT_MODEL_COLOR_CONTROL = GL_SEPARATE_SPECULAR_COLOR
uniform bool clamp_colors;       // options.clamp (GL_CLAMP_VERTEX_COLOR / _FRAGMENT_COLOR)
uniform bool lit;                // GL_LIGHTING for this object

varying vec3 V;
varying vec3 N;

vec3 unit(vec3 v)                // v / |v|; the zero vector stays zero
{{
    float q = dot(v, v);
    return q > 0.0 ? v * inversesqrt(q) : vec3(0.0);
}}

float power(float x, float e)    // x^e for x >= 0, with OpenGL's 0^0 = 1
{{
    return e == 0.0 ? 1.0 : pow(x, e);
}}

void main()
{{
    if (!lit) {{
        gl_FragColor = clamp_colors ? clamp(gl_Color, 0.0, 1.0) : gl_Color;
        return;
    }}

    // ---- Side: back faces of two-sided lighting use the back material and -n ----
    bool back = two_side && !gl_FrontFacing;
    vec3 n = unit(N);
    vec4 e_m = gl_FrontMaterial.emission, a_m = gl_FrontMaterial.ambient;
    vec4 d_m = gl_FrontMaterial.diffuse, s_m = gl_FrontMaterial.specular;
    float shininess = gl_FrontMaterial.shininess;
    if (back) {{
        n = -n;
        e_m = gl_BackMaterial.emission; a_m = gl_BackMaterial.ambient;
        d_m = gl_BackMaterial.diffuse; s_m = gl_BackMaterial.specular;
        shininess = gl_BackMaterial.shininess;
    }}

    // ---- Emission and global ambient ----
    vec3 c = e_m.rgb + a_m.rgb * gl_LightModel.ambient.rgb;
    vec3 spec_sum = vec3(0.0);
    vec3 E = local_viewer ? unit(-V) : vec3(0.0, 0.0, 1.0);

    for (int i = 0; i < NUM_LIGHTS; ++i) {{
        // ---- Light vector and distance attenuation ----
        vec4 P = gl_LightSource[i].position;          // eye space (GL applied the modelview)
        vec3 L;
        float att = 1.0;
        if (P.w != 0.0) {{
            vec3 VP = P.xyz / P.w - V;
            float d = length(VP);
            L = d > 0.0 ? VP / d : vec3(0.0);
            att = 1.0 / (gl_LightSource[i].constantAttenuation + gl_LightSource[i].linearAttenuation * d
                         + gl_LightSource[i].quadraticAttenuation * d * d);
        }} else {{
            L = unit(P.xyz);
        }}

        // ---- Spotlight: (-L.s)^e inside the cone, 0 outside, 1 without a cone ----
        float spot = 1.0;
        if (gl_LightSource[i].spotCutoff != 180.0) {{
            float cos_angle = -dot(L, unit(gl_LightSource[i].spotDirection));
            spot = cos_angle >= gl_LightSource[i].spotCosCutoff
                 ? power(max(cos_angle, 0.0), gl_LightSource[i].spotExponent) : 0.0;
        }}

        // ---- Ambient + diffuse ----
        float nL = dot(n, L);
        vec3 term = a_m.rgb * gl_LightSource[i].ambient.rgb
                  + max(nL, 0.0) * d_m.rgb * gl_LightSource[i].diffuse.rgb;

        // ---- Specular: f_i (n.h)^s (Blinn) or f_i (R.E)^s (the seed's Phong) ----
        float cos_s = phong_specular ? dot(2.0 * nL * n - L, E) : dot(n, unit(L + E));
        float f = nL > 0.0 ? 1.0 : 0.0;
        vec3 spec = f * power(max(cos_s, 0.0), shininess) * s_m.rgb * gl_LightSource[i].specular.rgb;

        // ---- Accumulate ----
        c += (att * spot) * term;
        if (separate_specular)
            spec_sum += (att * spot) * spec;
        else
            c += (att * spot) * spec;
    }}

    // ---- Colour sum, clamped as GL clamps ----
    if (clamp_colors) {{
        c = clamp(c, 0.0, 1.0);
        spec_sum = clamp(spec_sum, 0.0, 1.0);
    }}
    vec3 sum = c + spec_sum;
    float alpha = d_m.a;
    if (clamp_colors) {{
        sum = clamp(sum, 0.0, 1.0);
        alpha = clamp(alpha, 0.0, 1.0);
    }}
    gl_FragColor = vec4(sum, alpha);
}}
"""

_PROGRAMS: dict[int, int] = {}
UNIFORMS = ("phong_specular", "local_viewer", "two_side", "separate_specular", "clamp_colors", "lit")


def _compile(kind, source: str) -> int:
    from OpenGL import GL
    shader = GL.glCreateShader(kind)
    GL.glShaderSource(shader, source)
    GL.glCompileShader(shader)
    if not GL.glGetShaderiv(shader, GL.GL_COMPILE_STATUS):
        log = GL.glGetShaderInfoLog(shader)
        raise RuntimeError(f"GLSL compile error: {log.decode() if isinstance(log, bytes) else log}")
    return shader


def program(num_lights: int) -> int:
    """The linked program for ``num_lights`` lights (compiled once per light count).

    GL calls: ``glCreateShader``, ``glShaderSource``, ``glCompileShader`` (vertex and
    fragment), ``glCreateProgram``, ``glAttachShader``, ``glLinkProgram``. Call inside
    :func:`compare.opengl.context.current`.
    """
    if num_lights not in _PROGRAMS:
        from OpenGL import GL
        vs = _compile(GL.GL_VERTEX_SHADER, VERTEX_SHADER)
        fs = _compile(GL.GL_FRAGMENT_SHADER, FRAGMENT_SHADER.format(num_lights=num_lights))
        prog = GL.glCreateProgram()
        GL.glAttachShader(prog, vs)
        GL.glAttachShader(prog, fs)
        GL.glLinkProgram(prog)
        if not GL.glGetProgramiv(prog, GL.GL_LINK_STATUS):
            log = GL.glGetProgramInfoLog(prog)
            raise RuntimeError(f"GLSL link error: {log.decode() if isinstance(log, bytes) else log}")
        GL.glDeleteShader(vs)
        GL.glDeleteShader(fs)
        _PROGRAMS[num_lights] = prog
    return _PROGRAMS[num_lights]


def use_program(data: dict):
    """``glUseProgram`` of the scene's program and ``glUniform1i`` of its scene-wide
    uniforms; returns ``before_draw(k, obj)`` for :func:`~compare.opengl.state.draw_objects`,
    which sets ``lit`` per object."""
    from OpenGL import GL
    prog = program(len(data["lights"]))
    GL.glUseProgram(prog)
    loc = {name: GL.glGetUniformLocation(prog, name) for name in UNIFORMS}
    if missing := [name for name, at in loc.items() if at == -1]:   # an unset uniform would read as false
        raise RuntimeError(f"the GLSL program has no uniform {', '.join(missing)}")
    lm, opt = data["light_model"], data["options"]
    values = {"phong_specular": opt["specular"] == "phong", "local_viewer": lm["local_viewer"],
              "two_side": lm["two_side"], "separate_specular": lm["separate_specular"],
              "clamp_colors": opt["clamp"]}
    for name, v in values.items():
        GL.glUniform1i(loc[name], int(bool(v)))

    def before_draw(k: int, obj: dict) -> None:
        GL.glUniform1i(loc["lit"], int(bool(obj["lit"])))
    return before_draw
