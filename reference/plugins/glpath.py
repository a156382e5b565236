"""``glpath``: a path tracer that samples every light at every vertex, as Mitsuba 3 integrator.

OpenGL sums its lighting equation over every light; a physical rendering of the same
scene is linear in the emitters as well. Mitsuba's ``path`` picks one emitter at random per
vertex for next-event estimation, so a scene with N lights pays the noise of that choice;
rendering each light apart (one scene and one path per light) removes it but traces the
camera ray, its first hit and the bounces N times. ``glpath`` is Mitsuba's ``path`` with
next-event estimation to *every* delta light (point, spot, directional) at every vertex:
each light's direct term is as noiseless as when rendered alone, and all of them share
one path. Area emitters are sampled as ``path`` does (one, by the scene's emitter sampling
weights, with multiple importance sampling against the BSDF); the environment is reached
by BSDF sampling alone.

Importing this module registers the plugin (``mi.load_dict({"type": "glpath", ...})``);
``mi.render`` works with it as with any integrator. A caller tracing many paths along the
same camera rays intersects them once and splits the radiance in two:
:meth:`GLPathIntegrator.first_direct` (what is the same for every path: the emission seen
at the first hit and its direct light from every delta light, with its shadow rays), once
per ray, and :meth:`GLPathIntegrator.sample_beyond` (the rest, random), once per path.

Conventions
-----------
- Radiance in linear RGB (Mitsuba's ``rgb`` variants), not clamped.
- Delta lights are those with ``DeltaPosition`` or ``DeltaDirection`` flags; they are
  never sampled through the scene's emitter distribution (set their ``sampling_weight``
  to 0 when the scene has area emitters, so that the scene samples those alone). The
  scene's emitter sampling is used only where it has area emitters of positive weight;
  otherwise every emitter met by a BSDF sample counts in full.
- The loop follows ``src/integrators/path.cpp`` (Mitsuba 3.9): the same MIS weights,
  Russian roulette (from ``rr_depth`` on, survival min(max β, 0.95)) and ray spawning.

References
----------
- E. Veach, *Robust Monte Carlo Methods for Light Transport Simulation*, PhD thesis,
  Stanford University, 1997, chapter 9 (multiple importance sampling, the power heuristic
  used here).
- W. Jakob et al., Mitsuba 3 renderer, ``src/integrators/path.cpp``.
"""

from __future__ import annotations

from localmodel._platform import dr, mi

from .common import prop_bool

__all__ = ["GLPathIntegrator"]


def _mis_weight(pdf_a, pdf_b):
    """The power heuristic pdf_a² / (pdf_a² + pdf_b²) (Veach's β = 2; Mitsuba's ``mis_weight``)."""
    a2 = dr.square(pdf_a)
    w = a2 / (a2 + dr.square(pdf_b))
    return dr.select(dr.isfinite(w), w, 0.0)


class GLPathIntegrator(mi.SamplingIntegrator):
    r"""Unidirectional path tracer with next-event estimation to every delta light.

    At each vertex x with outgoing direction ωo (towards the previous vertex), for every
    delta light k (sampled by its own ``sample_direction``, visibility by a shadow ray),

    .. math::

        L \mathrel{+}= \beta \, f(x, \omega_k, \omega_o)\cos\theta_k \, \frac{I_k}{d_k^2}

    (or the light's irradiance for a directional one); then one area emitter is sampled
    (if the scene has any) with MIS, the BSDF is sampled for the next direction, and an
    emitter met by it (an area emitter or the environment) adds β·L_e with the MIS weight
    against area-emitter sampling (1 for the environment, which the scene does not sample).

    Parameters
    ----------

    =================  ========  =======  =================================================
    Parameter          Type      Default  Meaning
    =================  ========  =======  =================================================
    ``max_depth``      integer   −1       longest path in vertices after the camera ray
                                          (−1: unbounded; 2: direct illumination only)
    ``rr_depth``       integer   5        depth from which Russian roulette may end a path
    ``hide_emitters``  bool      false    hide directly visible emitters (not supported:
                                          must be false)
    =================  ========  =======  =================================================

    The dictionary that instantiates it::

        mi.load_dict({"type": "glpath", "max_depth": -1, "rr_depth": 5})
    """

    def __init__(self, props):
        mi.SamplingIntegrator.__init__(self, props)
        max_depth = int(props.get("max_depth", -1))
        if max_depth < -1 or max_depth == 0:
            raise ValueError(f"glpath: 'max_depth' must be -1 or >= 1, got {max_depth}")
        self.max_depth = 0xFFFFFFFF if max_depth == -1 else max_depth
        self.rr_depth = int(props.get("rr_depth", 5))
        if self.rr_depth < 1:
            raise ValueError(f"glpath: 'rr_depth' must be >= 1, got {self.rr_depth}")
        if prop_bool(props, "hide_emitters", False):
            raise ValueError("glpath: 'hide_emitters' is not supported")

    # ---- mi.SamplingIntegrator interface ----

    def sample(self, scene, sampler, ray, medium=None, active=True):
        ray = mi.Ray3f(ray)
        pi = scene.ray_intersect_preliminary(ray, coherent=True, active=mi.Bool(active))
        return self.sample_hit(scene, sampler, ray, pi, active), pi.is_valid(), []

    def aov_names(self):
        return []

    def to_string(self):
        return f"GLPathIntegrator[max_depth = {self.max_depth}, rr_depth = {self.rr_depth}]"

    # ---- the path ----

    def sample_hit(self, scene, sampler, ray, pi, active=True):
        """Radiance (``mi.Spectrum``) along ``ray``, whose first intersection with ``scene``
        is ``pi`` (a ``PreliminaryIntersection3f``)."""
        si = pi.compute_surface_interaction(ray, mi.RayFlags.All, mi.Bool(active))
        return self.first_direct(scene, ray, si, active) + self.sample_beyond(scene, sampler, ray, si, active)

    def first_direct(self, scene, ray, si, active=True):
        """The deterministic part of the radiance along ``ray`` whose first hit is ``si``:
        the emission seen there and the direct light of every delta light (with its
        shadow ray). The same for every path of the ray, so a caller tracing many paths
        along one ray computes it once and adds :meth:`sample_beyond`'s mean."""
        L = mi.Spectrum(0.0)
        if self._emitters(scene)[2]:
            L = L + si.emitter(scene, mi.Bool(active)).eval(si, mi.Bool(active))
        if self.max_depth > 1:
            bsdf = si.bsdf(ray)
            active_em = mi.Bool(active) & si.is_valid() & mi.has_flag(bsdf.flags(), mi.BSDFFlags.Smooth)
            L = L + self._delta_lights(scene, si, bsdf, mi.Spectrum(1.0), active_em)
        return L

    def sample_beyond(self, scene, sampler, ray, si, active=True):
        """The random part of the radiance along ``ray`` whose first hit is ``si``: area
        emitters sampled from ``si``, and everything the path from the BSDF sample at
        ``si`` on brings back (one path; ``sampler`` seeded)."""
        _lights, sample_area, hit_emitters = self._emitters(scene)
        state = (mi.Ray3f(ray), dr.zeros(mi.PreliminaryIntersection3f), mi.Spectrum(1.0), mi.Spectrum(0.0),
                 mi.UInt32(0), dr.zeros(mi.Interaction3f), mi.Float(1.0), mi.Bool(True),
                 mi.Bool(active) & si.is_valid(), sampler)
        # ---- The first vertex: no emission, no delta lights (first_direct has them) ----
        state = self._vertex(scene, si, state, first=True)

        def cond(ray, pi, β, L, depth, prev_si, prev_bsdf_pdf, prev_bsdf_delta, active, sampler):
            return active

        def body(*state):
            ray, pi = state[0], state[1]
            return self._vertex(scene, pi.compute_surface_interaction(ray, mi.RayFlags.All), state, first=False)

        return dr.while_loop(state, cond, body, label="glpath")[3]

    # ---- one vertex ----

    def _emitters(self, scene):
        """(delta lights, whether the scene samples area emitters, whether a path can meet
        an emitter: an area emitter or the environment)."""
        emitters = scene.emitters()
        lights = [e for e in emitters if mi.has_flag(e.flags(), mi.EmitterFlags.DeltaPosition)
                  or mi.has_flag(e.flags(), mi.EmitterFlags.DeltaDirection)]
        sample_area = any(mi.has_flag(e.flags(), mi.EmitterFlags.Surface) and e.sampling_weight() > 0
                          for e in emitters)
        hit_emitters = any(not mi.has_flag(e.flags(), mi.EmitterFlags.Delta) for e in emitters)
        return lights, sample_area, hit_emitters

    def _delta_lights(self, scene, si, bsdf, β, active):
        """β · Σ_k f·cosθ·(I_k/d_k² or E_k) · visibility over every delta light k."""
        ctx = mi.BSDFContext()
        L = mi.Spectrum(0.0)
        for light in self._emitters(scene)[0]:
            ds, weight = light.sample_direction(si, mi.Point2f(0.5), active)
            visible = active & (ds.pdf != 0.0)
            visible &= ~scene.ray_test(si.spawn_ray_to(ds.p), visible)
            f = bsdf.eval(ctx, si, si.to_local(ds.d), visible)
            L = L + dr.select(visible, β * f * weight, 0.0)
        return L

    def _vertex(self, scene, si, state, first: bool):
        """One step of Mitsuba's ``path`` loop at ``si``, with every delta light sampled
        (skipped, with the emission, at the ``first`` vertex: :meth:`first_direct`)."""
        ray, pi, β, L, depth, prev_si, prev_bsdf_pdf, prev_bsdf_delta, active, sampler = state
        _lights, sample_area, hit_emitters = self._emitters(scene)
        ctx = mi.BSDFContext()

        # ---- Emission met by the previous direction (area emitter, environment) ----
        if hit_emitters and not first:
            ds = mi.DirectionSample3f(scene, si, prev_si)
            em_pdf = mi.Float(0.0)
            if sample_area:
                em_pdf = scene.pdf_emitter_direction(prev_si, ds, ~prev_bsdf_delta)
            mis_bsdf = _mis_weight(prev_bsdf_pdf, em_pdf)
            L = L + β * ds.emitter.eval(si, prev_bsdf_pdf > 0.0) * mis_bsdf

        active_next = active & (depth + 1 < self.max_depth) & si.is_valid()
        bsdf = si.bsdf(ray)
        active_em = active_next & mi.has_flag(bsdf.flags(), mi.BSDFFlags.Smooth)

        # ---- Next-event estimation: every delta light ----
        if not first:
            L = L + self._delta_lights(scene, si, bsdf, β, active_em)

        # ---- Next-event estimation: one area emitter, with MIS ----
        if sample_area:
            ds, em_weight = scene.sample_emitter_direction(si, sampler.next_2d(), True, active_em)
            sampled = active_em & (ds.pdf != 0.0)
            f, f_pdf = bsdf.eval_pdf(ctx, si, si.to_local(ds.d), sampled)
            mis_em = dr.select(ds.delta, 1.0, _mis_weight(ds.pdf, f_pdf))
            L = L + dr.select(sampled, β * f * em_weight * mis_em, 0.0)

        # ---- BSDF sampling ----
        bs, bsdf_weight = bsdf.sample(ctx, si, sampler.next_1d(), sampler.next_2d(), active_next)
        ray = si.spawn_ray(si.to_world(bs.wo))
        β = β * bsdf_weight
        prev_si = mi.Interaction3f(si)
        prev_bsdf_pdf = bs.pdf
        prev_bsdf_delta = mi.has_flag(bs.sampled_type, mi.BSDFFlags.Delta)

        # ---- Russian roulette ----
        depth = dr.select(si.is_valid(), depth + 1, depth)
        β_max = dr.max(β)
        rr_prob = dr.minimum(β_max, 0.95)
        rr_active = depth >= self.rr_depth
        rr_continue = sampler.next_1d() < rr_prob
        β = dr.select(rr_active, β * dr.rcp(rr_prob), β)
        active = active_next & (~rr_active | rr_continue) & (β_max != 0.0)

        pi = scene.ray_intersect_preliminary(ray, coherent=False, active=active)
        return ray, pi, β, L, depth, prev_si, prev_bsdf_pdf, prev_bsdf_delta, active, sampler


mi.register_integrator("glpath", lambda props: GLPathIntegrator(props))
