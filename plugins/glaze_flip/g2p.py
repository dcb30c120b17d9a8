"""G2P: grid velocity back to the liquid particles (FLIP/PIC blend, or APIC).

Sampling is trilinear over the *valid* faces only (the faces P2G marks liquid, and solid
faces holding 0: ``face_mark_*``), renormalised by the weight found, so particles near
the free surface are not dragged toward the zero velocity of empty faces; a component
with no valid face around a particle keeps its value (ballistic). Rain in flight
(``particle_in_flight``) is not on the grid and keeps its velocity.

- ``g2p/flip``: v_p ← α·(v_p + u_new(x_p) − u_p2g(x_p)) + (1 − α)·u_new(x_p), α =
  ``flip_ratio`` (1 = pure FLIP, noisy and energy-keeping; 0 = PIC, dissipative).
- ``g2p/apic``: v_p ← u_new(x_p) and the affine rows C_p,a = Σ_f (u_f − v_p,a)·∇N_f over the valid faces
  (Jiang et al. 2015 with trilinear weights), carried to the next ``p2g/apic``.
"""

from __future__ import annotations

import warp as wp
from pydantic import Field

from glaze_core import Stage, StageParams
from glaze_core.phases import is_liquid

from .common import lattice, sample_face, sample_face_gradient
from .fields import APIC_FIELDS, FACE_FIELDS, FACE_MARK_FIELDS, FACE_P2G_FIELDS, FaceMarks


def flip_ratio_field():
    """The FLIP/PIC blend parameter, shared by ``g2p/flip`` and the gather fused into ``advect/rk``."""
    return Field(0.95, ge=0.0, le=1.0, description="FLIP/PIC blend α: 1 pure FLIP, 0 pure PIC [1]")


class FlipParams(StageParams):
    flip_ratio: float = flip_ratio_field()


@wp.func
def blend_component(vp: float, face: wp.array3d(dtype=wp.float32), face_old: wp.array3d(dtype=wp.float32),
                    mark: FaceMarks, q: wp.vec3, alpha: float) -> float:
    s = sample_face(face, mark, q)
    if s[1] <= 0.0:
        return vp
    pic = s[0] / s[1]
    old = sample_face(face_old, mark, q)
    return alpha * (vp + pic - old[0] / s[1]) + (1.0 - alpha) * pic


@wp.func
def flip_velocity(p: wp.vec3, vel: wp.vec3, u: wp.array3d(dtype=wp.float32), vv: wp.array3d(dtype=wp.float32),
                  w: wp.array3d(dtype=wp.float32), u0: wp.array3d(dtype=wp.float32),
                  v0: wp.array3d(dtype=wp.float32), w0: wp.array3d(dtype=wp.float32), mu: FaceMarks, mv: FaceMarks,
                  mw: FaceMarks, origin: wp.vec3, inv_h: float, alpha: float) -> wp.vec3:
    """The FLIP/PIC blend of a particle at p with velocity vel [m/s] (u, vv, w: the projected face velocity;
    u0, v0, w0: P2G's copy); a component with no valid face keeps vel's."""
    return wp.vec3(blend_component(vel[0], u, u0, mu, lattice(p, origin, inv_h, 0), alpha),
                   blend_component(vel[1], vv, v0, mv, lattice(p, origin, inv_h, 1), alpha),
                   blend_component(vel[2], w, w0, mw, lattice(p, origin, inv_h, 2), alpha))


@wp.kernel
def gather_flip(x: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3), phase: wp.array(dtype=wp.int32),
                in_flight: wp.array(dtype=wp.int32),
                count: wp.array(dtype=wp.int32), u: wp.array3d(dtype=wp.float32), vv: wp.array3d(dtype=wp.float32),
                w: wp.array3d(dtype=wp.float32), u0: wp.array3d(dtype=wp.float32), v0: wp.array3d(dtype=wp.float32),
                w0: wp.array3d(dtype=wp.float32), mu: FaceMarks, mv: FaceMarks,
                mw: FaceMarks, origin: wp.vec3, inv_h: float, alpha: float):
    i = wp.tid()
    if i >= count[0]:
        return
    if not is_liquid(phase[i]) or in_flight[i] != 0:  # rain in flight keeps its own velocity
        return
    v[i] = flip_velocity(x[i], v[i], u, vv, w, u0, v0, w0, mu, mv, mw, origin, inv_h, alpha)


@wp.func
def apic_component(vp: float, face: wp.array3d(dtype=wp.float32), mark: FaceMarks, q: wp.vec3,
                   inv_h: float) -> wp.vec4:
    s = sample_face(face, mark, q)
    if s[1] <= 0.0:
        return wp.vec4(vp, 0.0, 0.0, 0.0)
    pic = s[0] / s[1]
    # not renormalised: with few valid faces (tiny weight sum) a division would blow the gradient up
    g = sample_face_gradient(face, mark, q, pic, inv_h)
    return wp.vec4(pic, g[0], g[1], g[2])


@wp.kernel
def gather_apic(x: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3), phase: wp.array(dtype=wp.int32),
                in_flight: wp.array(dtype=wp.int32),
                count: wp.array(dtype=wp.int32), u: wp.array3d(dtype=wp.float32), vv: wp.array3d(dtype=wp.float32),
                w: wp.array3d(dtype=wp.float32), mu: FaceMarks, mv: FaceMarks,
                mw: FaceMarks, origin: wp.vec3, inv_h: float, cu: wp.array(dtype=wp.vec3),
                cv: wp.array(dtype=wp.vec3),
                cw: wp.array(dtype=wp.vec3)):
    i = wp.tid()
    if i >= count[0]:
        return
    if not is_liquid(phase[i]) or in_flight[i] != 0:  # rain in flight keeps its own velocity
        return
    p = x[i]
    vel = v[i]
    a = apic_component(vel[0], u, mu, lattice(p, origin, inv_h, 0), inv_h)
    b = apic_component(vel[1], vv, mv, lattice(p, origin, inv_h, 1), inv_h)
    c = apic_component(vel[2], w, mw, lattice(p, origin, inv_h, 2), inv_h)
    v[i] = wp.vec3(a[0], b[0], c[0])
    cu[i] = wp.vec3(a[1], a[2], a[3])
    cv[i] = wp.vec3(b[1], b[2], b[3])
    cw[i] = wp.vec3(c[1], c[2], c[3])


class _G2P(Stage):
    slot = "g2p"
    reads = ("particle_x", "particle_v", "particle_phase", "particle_in_flight", *FACE_FIELDS, *FACE_MARK_FIELDS)
    writes = ("particle_v",)

    def setup(self, state) -> None:
        self.origin = wp.vec3(*self.ctx.grid.origin)
        self.inv_h = 1.0 / self.ctx.grid.cell_size


class FlipG2P(_G2P):
    """G2P by a FLIP/PIC blend (flip_ratio), sampling only faces that hold liquid or are solid."""

    name = "flip"
    Params = FlipParams
    reads = (*_G2P.reads, *FACE_P2G_FIELDS)

    def step(self, state) -> None:
        wp.launch(gather_flip, dim=state.capacity,
                  inputs=[state.particle_x, state.particle_v, state.particle_phase, state.particle_in_flight, state.particle_count,
                          state.face_u, state.face_v, state.face_w, state.face_u_p2g, state.face_v_p2g,
                          state.face_w_p2g, state.face_mark_u, state.face_mark_v, state.face_mark_w, self.origin,
                          self.inv_h, self.params.flip_ratio],
                  device=self.ctx.device)


class ApicG2P(_G2P):
    """G2P by APIC: PIC velocity plus the affine velocity gradient per particle (pair with p2g/apic)."""

    name = "apic"
    requires = ("p2g/apic",)
    writes = ("particle_v", *APIC_FIELDS)

    def step(self, state) -> None:
        wp.launch(gather_apic, dim=state.capacity,
                  inputs=[state.particle_x, state.particle_v, state.particle_phase, state.particle_in_flight, state.particle_count,
                          state.face_u, state.face_v, state.face_w, state.face_mark_u, state.face_mark_v,
                          state.face_mark_w, self.origin, self.inv_h, state.particle_apic_cu,
                          state.particle_apic_cv, state.particle_apic_cw],
                  device=self.ctx.device)
