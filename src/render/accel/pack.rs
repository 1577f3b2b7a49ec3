//! Eight triangles side by side (structure of arrays), tested against one
//! ray at once with the watertight test of [`TriRay::intersect`], lane by
//! lane the same arithmetic, so a pack finds exactly the hits the scalar
//! test finds.

use crate::render::shape::{delta_t_det, TriRay};
use glam::Vec3;
use wide::f32x8;

/// Triangles per pack: the lanes of one AVX2 register.
pub const LANES: usize = 8;

/// Up to eight triangles: `v[vertex][axis]`, one lane each, and the
/// primitive id of each lane (its index in the list the accel was built
/// from). A pack of fewer repeats its last triangle in the spare lanes (the
/// same hits again). 320 bytes, five cache lines: the ids share the last
/// line with the vertices, so a hit's id costs no further memory access.
#[derive(Clone, Copy, Debug)]
#[repr(C, align(64))]
pub struct TriPack {
    pub v: [[f32x8; 3]; 3],
    pub ids: [u32; LANES],
}

/// How a pack's lanes group ([`TriPack::pairs`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Pairs {
    /// Lanes holding triangles of their own: the first `lanes`.
    pub lanes: u8,
    /// Bit l: lanes l and l + 1 are triangles (a, b, c) and (a, c, d), in
    /// this order or (`swapped`, bit l) the other.
    pub pairs: u8,
    pub swapped: u8,
}

impl Pairs {
    /// The lanes of the group lane `l` starts: (a, b, c)'s and (a, c, d)'s
    /// if it starts a pair.
    #[inline(always)]
    pub fn pair(self, l: usize) -> Option<(usize, usize)> {
        if self.pairs & (1 << l) == 0 {
            return None;
        }
        Some(if self.swapped & (1 << l) != 0 {
            (l + 1, l)
        } else {
            (l, l + 1)
        })
    }
}

/// What one pack test found, per lane.
pub struct LaneHits {
    /// Lanes hit with 0 < t < t_max.
    pub hits: u32,
    /// Lanes with an edge function exactly zero in f32, left to the scalar
    /// test (which decides them in f64).
    pub on_edge: u32,
    pub t: [f32; LANES],
    pub b1: [f32; LANES],
    pub b2: [f32; LANES],
}

impl TriPack {
    /// A pack of `tris` (one to eight) with their primitive ids.
    pub fn new(tris: &[[Vec3; 3]], ids: &[u32]) -> Self {
        debug_assert!(!tris.is_empty() && tris.len() <= LANES && ids.len() == tris.len());
        let mut arr = [[[0.0f32; LANES]; 3]; 3];
        for l in 0..LANES {
            let p = tris[l.min(tris.len() - 1)];
            for (vtx, q) in p.iter().enumerate() {
                arr[vtx][0][l] = q.x;
                arr[vtx][1][l] = q.y;
                arr[vtx][2][l] = q.z;
            }
        }
        TriPack {
            v: arr.map(|vtx| vtx.map(f32x8::from)),
            ids: std::array::from_fn(|l| ids[l.min(ids.len() - 1)]),
        }
    }

    /// The vertices of lane `l`.
    #[inline]
    pub fn triangle(&self, l: usize) -> [Vec3; 3] {
        self.v.map(|vtx| {
            let [x, y, z] = vtx.map(|c| c.as_array()[l]);
            Vec3::new(x, y, z)
        })
    }

    /// How the pack's lanes group: the lanes holding triangles of their own
    /// (a pack of fewer repeats its last triangle in the rest), and which
    /// neighbouring lanes, none of them in `skip`, are two triangles
    /// (a, b, c), (a, c, d) sharing the edge a–c (a quad, a cube's face, a
    /// fan). Lanes are paired first come, first paired, each at most once.
    pub fn pairs(&self, skip: u8) -> Pairs {
        let same =
            |p: Vec3, q: Vec3| p.to_array().map(f32::to_bits) == q.to_array().map(f32::to_bits);
        let lanes = (1..LANES)
            .find(|&l| self.ids[l] == self.ids[l - 1])
            .unwrap_or(LANES);
        let mut out = Pairs {
            lanes: lanes as u8,
            pairs: 0,
            swapped: 0,
        };
        let mut l = 0;
        while l + 1 < lanes {
            if skip & (3 << l) != 0 {
                l += 1;
                continue;
            }
            let (t1, t2) = (self.triangle(l), self.triangle(l + 1));
            let shared = same(t1[0], t2[0]);
            if shared && same(t1[2], t2[1]) {
                out.pairs |= 1 << l;
            } else if shared && same(t1[1], t2[2]) {
                out.pairs |= 1 << l;
                out.swapped |= 1 << l;
            } else {
                l += 1;
                continue;
            }
            l += 2;
        }
        out
    }

    /// The watertight test of every lane against one ray.
    #[inline(always)]
    pub fn test(&self, tr: &TriRay, t_max: f32) -> LaneHits {
        let [kx, ky, kz] = tr.k;
        let (ox, oy, oz) = (
            f32x8::splat(tr.o[kx]),
            f32x8::splat(tr.o[ky]),
            f32x8::splat(tr.o[kz]),
        );
        let (sx, sy, sz) = (
            f32x8::splat(tr.s.x),
            f32x8::splat(tr.s.y),
            f32x8::splat(tr.s.z),
        );
        let rel = |v: &[f32x8; 3]| {
            let (x, y, z) = (v[kx] - ox, v[ky] - oy, v[kz] - oz);
            (sub_mul(x, sx, z), sub_mul(y, sy, z), sz * z)
        };
        let (ax, ay, az) = rel(&self.v[0]);
        let (bx, by, bz) = rel(&self.v[1]);
        let (cx, cy, cz) = rel(&self.v[2]);
        let u = cx * by - cy * bx;
        let v = ax * cy - ay * cx;
        let w = bx * ay - by * ax;
        let zero = f32x8::ZERO;
        let on_edge = u.simd_eq(zero) | v.simd_eq(zero) | w.simd_eq(zero);
        let neg = u.simd_lt(zero) | v.simd_lt(zero) | w.simd_lt(zero);
        let pos = u.simd_gt(zero) | v.simd_gt(zero) | w.simd_gt(zero);
        let outside = neg & pos;
        let edge_bits = on_edge.to_bitmask() & !outside.to_bitmask();
        // All three edge functions nonzero and of one sign (so det ≠ 0).
        let inside = !outside & !on_edge;
        let mut out = LaneHits {
            hits: 0,
            on_edge: edge_bits,
            t: [0.0; LANES],
            b1: [0.0; LANES],
            b2: [0.0; LANES],
        };
        // Most packs hold no triangle the ray passes through: stop before
        // the division and the error bound.
        if inside.to_bitmask() == 0 {
            return out;
        }
        let det = u + v + w;
        let t_scaled = u * az + v * bz + w * cz;
        // Every value is finite (finite vertices and ray), so the maxima
        // need no NaN ordering.
        let dt_det = delta_t_det(
            ax.abs().fast_max(bx.abs()).fast_max(cx.abs()),
            ay.abs().fast_max(by.abs()).fast_max(cy.abs()),
            az.abs().fast_max(bz.abs()).fast_max(cz.abs()),
            u.abs().fast_max(v.abs()).fast_max(w.abs()),
        );
        // t·|det|: t_scaled with det's sign taken off.
        let det_abs = det.abs();
        let t_det = t_scaled ^ (det ^ det_abs);
        let ok = inside & t_det.simd_gt(dt_det) & t_det.simd_lt(f32x8::splat(t_max) * det_abs);
        out.hits = ok.to_bitmask();
        if out.hits != 0 {
            out.t = (t_scaled / det).to_array();
            out.b1 = (v / det).to_array();
            out.b2 = (w / det).to_array();
        }
        out
    }
}

/// `c − a·b` rounded once, as `TriRay::shear` computes it.
#[inline(always)]
fn sub_mul(c: f32x8, a: f32x8, b: f32x8) -> f32x8 {
    #[cfg(all(target_feature = "avx", target_feature = "fma"))]
    {
        a.mul_neg_add(b, c)
    }
    #[cfg(not(all(target_feature = "avx", target_feature = "fma")))]
    {
        let (a, b, c) = (a.to_array(), b.to_array(), c.to_array());
        f32x8::from(std::array::from_fn::<f32, 8, _>(|i| {
            (-a[i]).mul_add(b[i], c[i])
        }))
    }
}
