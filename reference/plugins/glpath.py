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

Two more entry points serve the model-error decomposition (:mod:`reference.decomposition`),
which renders several models along the same first hits and paths:
:meth:`GLPathIntegrator.first_lights` evaluates the delta lights with a BSDF and lights
given by the caller (the GL-side models), and :meth:`GLPathIntegrator.sample_beyond_split`
returns, from one path, what ``visibility = false`` with ``max_depth = 2``, ``max_depth = 2``
(Mitsuba's ``direct``) and this integrator would each have returned with the same random
numbers.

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
    ``visibility``     bool      true     false: light reaches every point as if nothing
                                          were in its way: no shadow rays to the delta
                                          lights, area emitters sampled without a shadow
                                          ray (weight 1, no MIS), and the environment seen
                                          along the first BSDF sample whatever it meets.
                                          Direct illumination only (``max_depth`` 1 or 2):
                                          light reflected by other surfaces cannot ignore
                                          them
    =================  ========  =======  =================================================

    ``visibility = false`` is the unshadowed direct illumination of every emitter: the
    same as Mitsuba's ``direct`` on a scene without the occluders (the surfaces a point
    sees), which ``tests/test_decomposition.py`` checks.

    The dictionary that instantiates it::

        mi.load_dict({"type": "glpath", "max_depth": -1, "rr_depth": 5, "visibility": True})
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
        self.visibility = prop_bool(props, "visibility", True)
        if not self.visibility and self.max_depth > 2:
            raise ValueError(f"glpath: 'visibility' = false needs 'max_depth' 1 or 2 (direct illumination), "
                             f"got {max_depth}: light reflected by other surfaces cannot ignore them")

    # ---- mi.SamplingIntegrator interface ----

    def sample(self, scene, sampler, ray, medium=None, active=True):
        ray = mi.Ray3f(ray)
        pi = scene.ray_intersect_preliminary(ray, coherent=True, active=mi.Bool(active))
        return self.sample_hit(scene, sampler, ray, pi, active), pi.is_valid(), []

    def aov_names(self):
        return []

    def to_string(self):
        return (f"GLPathIntegrator[max_depth = {self.max_depth}, rr_depth = {self.rr_depth}, "
                f"visibility = {self.visibility}]")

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
        return self.first_emission(scene, si, active) + self.first_lights(scene, si, active=active)

    def first_emission(self, scene, si, active=True):
        """The emission seen at the first hits ``si`` (an area emitter's radiance), 0 where
        the scene has no emitter a path can meet."""
        if not self._emitters(scene)[2]:
            return mi.Spectrum(0.0)
        return si.emitter(scene, mi.Bool(active)).eval(si, mi.Bool(active))

    def first_lights(self, scene, si, bsdf=None, lights=None, active=True):
        """The direct light of every delta light at the first hits ``si``:
        Σ_k f(ω_k, ωo)·cosθ_k·(I_k/d_k² or E_k)·V_k, V_k the shadow ray's verdict (1
        with ``visibility = false``); 0 with ``max_depth = 1``.

        ``bsdf``: a BSDF or a ``mi.BSDFPtr`` per lane to evaluate instead of the hits' own
        (``si.bsdf()``); ``lights``: delta emitters to use instead of the scene's (objects
        outside the scene, evaluated at ``si``; the scene casts their shadow rays; a
        directional one needs ``set_scene(scene)`` first, for the scene's bounds). Both
        for the model-error decomposition, which evaluates several models on one set of
        first hits."""
        if self.max_depth <= 1:
            return mi.Spectrum(0.0)
        bsdf = si.bsdf() if bsdf is None else bsdf
        active_em = mi.Bool(active) & si.is_valid() & mi.has_flag(bsdf.flags(), mi.BSDFFlags.Smooth)
        return self._delta_lights(scene, si, bsdf, mi.Spectrum(1.0), active_em, lights)

    def sample_beyond(self, scene, sampler, ray, si, active=True):
        """The random part of the radiance along ``ray`` whose first hit is ``si``: area
        emitters sampled from ``si``, and everything the path from the BSDF sample at
        ``si`` on brings back (one path; ``sampler`` seeded). With ``visibility = false``
        the unoccluded direct light of the area emitters and the environment."""
        state, L_free = self._vertex(scene, si, self._start(sampler, ray, si, active), first=True,
                                     unoccluded=not self.visibility)
        if not self.visibility:
            return L_free
        return dr.while_loop(state, self._cond, self._body(scene), label="glpath")[3]

    def sample_beyond_split(self, scene, sampler, ray, si, active=True):
        """One path's random part three ways, from the same random numbers:
        ``(L_unoccluded, L_direct, L)``.

        - ``L_unoccluded``: what ``glpath`` with ``visibility = false, max_depth = 2``
          returns from :meth:`sample_beyond`: area emitters without shadow rays, the
          environment along the first BSDF sample whatever it meets;
        - ``L_direct``: what ``max_depth = 2`` (Mitsuba's ``direct``) returns: the path
          up to the emission met by the first BSDF sample;
        - ``L``: this integrator's own :meth:`sample_beyond` (its ``max_depth``).

        Each equals the other configuration's value on the first path after seeding (the
        configurations draw the same random numbers at the first vertex); differences of
        the three are the per-path differences the decomposition's noise comes from.
        Needs ``visibility = true``.
        """
        if not self.visibility:
            raise ValueError("glpath.sample_beyond_split needs visibility = true")
        state, L_free = self._vertex(scene, si, self._start(sampler, ray, si, active), first=True, unoccluded=True)
        # ---- The second vertex's emission completes direct illumination ----
        ray2, pi2 = state[0], state[1]
        si2 = pi2.compute_surface_interaction(ray2, mi.RayFlags.All, state[8])
        state = self._emission(scene, si2, state)
        L_direct = state[3]
        state, _ = self._scatter(scene, si2, state, first=False)
        L = dr.while_loop(state, self._cond, self._body(scene), label="glpath split")[3]
        return L_free, L_direct, L

    # ---- the path's loop ----

    def _start(self, sampler, ray, si, active):
        """The loop state before the first vertex: ray, preliminary intersection, β, L,
        depth, previous interaction, its BSDF pdf and delta flag, active, sampler."""
        return (mi.Ray3f(ray), dr.zeros(mi.PreliminaryIntersection3f), mi.Spectrum(1.0), mi.Spectrum(0.0),
                mi.UInt32(0), dr.zeros(mi.Interaction3f), mi.Float(1.0), mi.Bool(True),
                mi.Bool(active) & si.is_valid(), sampler)

    @staticmethod
    def _cond(ray, pi, β, L, depth, prev_si, prev_bsdf_pdf, prev_bsdf_delta, active, sampler):
        return active

    def _body(self, scene):
        def body(*state):
            ray, pi = state[0], state[1]
            return self._vertex(scene, pi.compute_surface_interaction(ray, mi.RayFlags.All), state, first=False)[0]
        return body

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

    def _delta_lights(self, scene, si, bsdf, β, active, lights=None):
        """β · Σ_k f·cosθ·(I_k/d_k² or E_k) · visibility over every delta light k (the
        scene's, or ``lights``)."""
        ctx = mi.BSDFContext()
        L = mi.Spectrum(0.0)
        for light in self._emitters(scene)[0] if lights is None else lights:
            ds, weight = light.sample_direction(si, mi.Point2f(0.5), active)
            visible = active & (ds.pdf != 0.0)
            if self.visibility:
                visible &= ~scene.ray_test(si.spawn_ray_to(ds.p), visible)
            f = bsdf.eval(ctx, si, si.to_local(ds.d), visible)
            L = L + dr.select(visible, β * f * weight, 0.0)
        return L

    def _vertex(self, scene, si, state, first: bool, unoccluded: bool = False):
        """One step of Mitsuba's ``path`` loop at ``si``, with every delta light sampled
        (skipped, with the emission, at the ``first`` vertex: :meth:`first_direct`).
        Returns (state, L_unoccluded): with ``unoccluded`` (first vertex only) the
        visibility-free direct light of :meth:`sample_beyond_split`, else 0."""
        if not first:
            state = self._emission(scene, si, state)
        return self._scatter(scene, si, state, first, unoccluded)

    def _emission(self, scene, si, state):
        """The emission met by the previous direction (an area emitter, the environment),
        with the MIS weight against area-emitter sampling."""
        ray, pi, β, L, depth, prev_si, prev_bsdf_pdf, prev_bsdf_delta, active, sampler = state
        _lights, sample_area, hit_emitters = self._emitters(scene)
        # ---- Emission met by the previous direction (area emitter, environment) ----
        if hit_emitters:
            ds = mi.DirectionSample3f(scene, si, prev_si)
            em_pdf = mi.Float(0.0)
            if sample_area:
                em_pdf = scene.pdf_emitter_direction(prev_si, ds, ~prev_bsdf_delta)
            mis_bsdf = _mis_weight(prev_bsdf_pdf, em_pdf)
            Le = β * ds.emitter.eval(si, prev_bsdf_pdf > 0.0) * mis_bsdf
            L = L + dr.select(active, Le, 0.0)
        return ray, pi, β, L, depth, prev_si, prev_bsdf_pdf, prev_bsdf_delta, active, sampler

    def _scatter(self, scene, si, state, first: bool, unoccluded: bool = False):
        """Next-event estimation, the BSDF sample, Russian roulette and the next ray at
        ``si`` (see :meth:`_vertex`)."""
        ray, pi, β, L, depth, prev_si, prev_bsdf_pdf, prev_bsdf_delta, active, sampler = state
        _lights, sample_area, hit_emitters = self._emitters(scene)
        ctx = mi.BSDFContext()
        L_free = mi.Spectrum(0.0)

        active_next = active & (depth + 1 < self.max_depth) & si.is_valid()
        bsdf = si.bsdf(ray)
        active_em = active_next & mi.has_flag(bsdf.flags(), mi.BSDFFlags.Smooth)

        # ---- Next-event estimation: every delta light ----
        if not first:
            L = L + self._delta_lights(scene, si, bsdf, β, active_em)

        # ---- Next-event estimation: one area emitter, with MIS ----
        if sample_area:
            # (unoccluded: the sample without its shadow ray first, then the shadow ray
            # that test_visibility = True would cast)
            ds, em_weight = scene.sample_emitter_direction(si, sampler.next_2d(), not unoccluded, active_em)
            sampled = active_em & (ds.pdf != 0.0)
            f, f_pdf = bsdf.eval_pdf(ctx, si, si.to_local(ds.d), sampled)
            if unoccluded:
                L_free = L_free + dr.select(sampled, β * f * em_weight, 0.0)
                sampled &= ~scene.ray_test(si.spawn_ray_to(ds.p), sampled)
            mis_em = dr.select(ds.delta, 1.0, _mis_weight(ds.pdf, f_pdf))
            L = L + dr.select(sampled, β * f * em_weight * mis_em, 0.0)

        # ---- BSDF sampling ----
        bs, bsdf_weight = bsdf.sample(ctx, si, sampler.next_1d(), sampler.next_2d(), active_next)
        ray = si.spawn_ray(si.to_world(bs.wo))
        if unoccluded and scene.environment() is not None:
            # ---- The environment along the sample, whatever the ray meets ----
            far = dr.zeros(mi.SurfaceInteraction3f)
            far.wi = -ray.d
            L_free = L_free + dr.select(active_next, β * bsdf_weight * scene.environment().eval(far, active_next),
                                        0.0)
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
        return (ray, pi, β, L, depth, prev_si, prev_bsdf_pdf, prev_bsdf_delta, active, sampler), L_free


mi.register_integrator("glpath", lambda props: GLPathIntegrator(props))
