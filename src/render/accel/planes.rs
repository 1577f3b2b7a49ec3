//! A shadow segment that stays on one side of a triangle's plane cannot be
//! blocked by it, and telling which side its two ends are on costs two dot
//! products, a fraction of the watertight triangle test. In a room (the
//! Cornell box) every shadow segment starts and ends inside, so none of the
//! walls can block one: the flat list's walls then cost a plane test each
//! instead of a triangle test.
//!
//! Each group of a flat pack — a triangle, or the two of a pair (see
//! [`TriPack::pairs`]) — gets a slab: a plane through its first vertex a
//! with normal n (of unit length in f64, rounded to f32), and a
//! half-thickness h that holds every vertex of the group. A pair's two
//! triangles need not be coplanar in f32 (a folded pair is not at all), and
//! the slab holds them both anyway.
//!
//! A segment is cleared when both its ends are beyond the slab on the same
//! side by more than a bound on the rounding of their side (`clear`):
//! - The origin's side is taken relative to a, s = fl(n·(o − a)), which is
//!   within γ(4)·Σ|nᵢ·(oᵢ − aᵢ)| of the exact n·(o − a). On a wall square
//!   to an axis (a room's: n's other components are within rounding of 0)
//!   and for a point just off it, that is far below the point's distance,
//!   however far the point is from a or from the world's origin: the terms
//!   along the wall are all but zero, and the one across it is the exact
//!   difference of two nearby coordinates. So a shadow ray spawned off such
//!   a wall clears that wall too. (On an oblique wall the terms cancel, and
//!   their rounding is as large as the spawn offset: the wall a segment
//!   starts from is then tested.)
//! - The end o + d is one or two roundings (of d·t_max, then the sum) away
//!   from the exact end, which moves its side by at most u·(|e|₁ + |d|₁),
//!   and its side's evaluation is within γ(4)·(|e|₁ + |a|₁) (|n|'s
//!   components are at most 1). The end of a shadow segment is on a light,
//!   well off the other surfaces, so this coarser bound costs nothing.
//!
//! Every margin taken is 2⁻²⁰ = 16u times those magnitudes, several times
//! the bound, which also covers the rounding of the comparisons; h is
//! rounded up. So a segment that is cleared lies, in exact arithmetic,
//! wholly on one side of the slab and meets none of its triangles. (The
//! watertight test could at most have found a hit within rounding of the
//! segment's ends; clearing those too is right.)
//!
//! Both queries that walk the flat list — the accel's one-ray query and
//! the packet loop's lanes — clear with this one function, generic over
//! the lane type, so with the same inputs they clear the same lanes and
//! still find the same occluders.

use super::pack::{Pairs, TriPack, LANES};
use crate::render::simd::avx2::F8;
use crate::render::simd::{Float, Mask, V3};
use glam::{DVec3, Vec3};

/// The margin on a side's rounding, relative to the magnitudes it was
/// computed from: 2⁻²⁰.
const MARGIN: f32 = 1.0 / (1u32 << 20) as f32;

/// The slabs of a flat pack's groups, one per lane (a pair's two lanes hold
/// the same): normal n, point a, half-thickness h and the end's h (h with
/// the margin of a's magnitude). A lane that no segment can be cleared of
/// (a degenerate group) has h = ∞.
#[derive(Clone, Copy, Debug)]
pub struct PlanePack {
    n: [[f32; LANES]; 3],
    a: [[f32; LANES]; 3],
    h: [f32; LANES],
    h_end: [f32; LANES],
}

/// One lane of a [`PlanePack`].
#[derive(Clone, Copy, Debug, PartialEq)]
struct Slab {
    n: [f32; 3],
    a: [f32; 3],
    h: f32,
    h_end: f32,
}

impl Slab {
    const NONE: Slab = Slab {
        n: [0.0; 3],
        a: [0.0; 3],
        h: f32::INFINITY,
        h_end: f32::INFINITY,
    };
}

impl PlanePack {
    /// The slabs of `pack`'s groups (`groups`, its [`TriPack::pairs`]). The
    /// spare lanes of a pack of fewer than eight repeat its last lane's
    /// slab, as they repeat its triangle.
    pub fn new(pack: &TriPack, groups: Pairs) -> Self {
        let mut out = PlanePack {
            n: [[0.0; LANES]; 3],
            a: [[0.0; LANES]; 3],
            h: [f32::INFINITY; LANES],
            h_end: [f32::INFINITY; LANES],
        };
        let lanes = (groups.lanes as usize).max(1);
        let mut l = 0;
        while l < lanes {
            let size = if groups.pairs & (1 << l) != 0 { 2 } else { 1 };
            let tris: Vec<[Vec3; 3]> = (l..l + size).map(|k| pack.triangle(k)).collect();
            let slab = slab(&tris);
            for k in l..l + size {
                out.set(k, slab);
            }
            l += size;
        }
        let last = out.slab(lanes - 1);
        for k in lanes..LANES {
            out.set(k, last);
        }
        out
    }

    fn set(&mut self, l: usize, s: Slab) {
        for axis in 0..3 {
            self.n[axis][l] = s.n[axis];
            self.a[axis][l] = s.a[axis];
        }
        self.h[l] = s.h;
        self.h_end[l] = s.h_end;
    }

    fn slab(&self, l: usize) -> Slab {
        Slab {
            n: [self.n[0][l], self.n[1][l], self.n[2][l]],
            a: [self.a[0][l], self.a[1][l], self.a[2][l]],
            h: self.h[l],
            h_end: self.h_end[l],
        }
    }

    /// The lanes (bit per lane) whose slab clears `seg`, one segment
    /// against the eight slabs.
    #[inline(always)]
    pub fn clear8(&self, seg: &Segment<F8>) -> u32 {
        let v = |c: &[[f32; LANES]; 3]| V3::new(F8::load(&c[0]), F8::load(&c[1]), F8::load(&c[2]));
        clear(
            seg,
            v(&self.n),
            v(&self.a),
            F8::load(&self.h),
            F8::load(&self.h_end),
        )
        .bits()
    }

    /// Lane `l`'s slab against every lane's segment.
    #[inline(always)]
    pub fn clear_lanes<F: Float>(&self, l: usize, seg: &Segment<F>) -> F::M {
        // (No closures in lane code: they would not inherit the caller's
        // target features.)
        let (n, a) = (&self.n, &self.a);
        clear(
            seg,
            V3::new(F::splat(n[0][l]), F::splat(n[1][l]), F::splat(n[2][l])),
            V3::new(F::splat(a[0][l]), F::splat(a[1][l]), F::splat(a[2][l])),
            F::splat(self.h[l]),
            F::splat(self.h_end[l]),
        )
    }
}

/// The slab around `tris`' vertices: normal (the unit mean of their
/// normals), the first vertex, and the half-thicknesses rounded up (see
/// the module's note); h = ∞ where the triangles have no normal or the slab
/// is out of f32's range.
fn slab(tris: &[[Vec3; 3]]) -> Slab {
    let area: DVec3 = tris
        .iter()
        .map(|t| {
            let [a, b, c] = t.map(Vec3::as_dvec3);
            (b - a).cross(c - a)
        })
        .sum();
    let n = area.normalize_or_zero();
    if n == DVec3::ZERO || !n.is_finite() {
        return Slab::NONE;
    }
    let n = n.as_vec3().clamp(Vec3::splat(-1.0), Vec3::splat(1.0));
    let (n64, a) = (n.as_dvec3(), tris[0][0]);
    let a64 = a.as_dvec3();
    // Each vertex's side in f64: the differences and products of f32 are
    // exact, the sums round by 2⁻⁵³ of their magnitudes (taken four times
    // over).
    let h = tris
        .iter()
        .flatten()
        .map(|v| {
            let r = v.as_dvec3() - a64;
            n64.dot(r).abs() + n64.abs().dot(r.abs()) * 2f64.powi(-51)
        })
        .fold(0.0f64, f64::max);
    // Rounded up: ×(1 + 2⁻²⁰) is more than the 2⁻²⁴ of the conversion.
    let up = 1.0 + MARGIN as f64;
    let h_end = (h + MARGIN as f64 * a64.abs().element_sum()) * up;
    let (h, h_end) = ((h * up) as f32, h_end as f32);
    if !h_end.is_finite() {
        return Slab::NONE;
    }
    Slab {
        n: n.to_array(),
        a: a.to_array(),
        h,
        h_end,
    }
}

/// A segment from `o` to `o + d` (its ends, per lane), with the margin of
/// its end's side.
pub struct Segment<F: Float> {
    o: V3<F>,
    e: V3<F>,
    margin_e: F,
}

impl<F: Float> Segment<F> {
    #[inline(always)]
    pub fn new(o: V3<F>, d: V3<F>) -> Self {
        let e = o + d;
        Segment {
            o,
            e,
            margin_e: F::splat(MARGIN) * (l1(e) + l1(d)),
        }
    }
}

/// |v|₁.
#[inline(always)]
fn l1<F: Float>(v: V3<F>) -> F {
    v.x.abs() + v.y.abs() + v.z.abs()
}

/// The lanes where the slab (n, a, h, h_end) clears the segment: both its
/// ends beyond the slab on one side, by more than their margins.
#[inline(always)]
pub fn clear<F: Float>(seg: &Segment<F>, n: V3<F>, a: V3<F>, h: F, h_end: F) -> F::M {
    let r = (seg.o - a).mul_elem(n);
    let so = r.x + r.y + r.z;
    let margin_o = F::splat(MARGIN) * l1(r);
    let se = (seg.e - a).dot(n);
    let above = (so - margin_o).gt(h) & (se - seg.margin_e).gt(h_end);
    let below = (so + margin_o).lt(-h) & (se + seg.margin_e).lt(-h_end);
    above | below
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::render::sampler::Pcg;
    use crate::render::simd::scalar::F1;

    /// The sign of det[b − a, c − a, p − a] in f64, if the determinant is
    /// clear of its rounding (None within it). The differences of f32 are
    /// exact in f64 at the tests' scales, and the products' rounding is
    /// below 1e-15 of the sum of their magnitudes.
    fn orient(t: &[Vec3; 3], p: DVec3) -> Option<f64> {
        let [a, b, c] = t.map(Vec3::as_dvec3);
        let (u, v, w) = (b - a, c - a, p - a);
        let det = u.cross(v).dot(w);
        let (u, v, w) = (u.abs(), v.abs(), w.abs());
        let mag = (u.y * v.z + u.z * v.y) * w.x
            + (u.z * v.x + u.x * v.z) * w.y
            + (u.x * v.y + u.y * v.x) * w.z;
        (det.abs() > mag * 1e-14).then_some(det.signum())
    }

    /// Whether `sl` clears the segment from `o` to `o + (e − o)`.
    fn clears(sl: &Slab, o: Vec3, e: Vec3) -> bool {
        let seg = Segment::new(V3::<F1>::splat(o), V3::splat(e - o));
        let (n, a) = (V3::splat(Vec3::from(sl.n)), V3::splat(Vec3::from(sl.a)));
        clear(&seg, n, a, F1(sl.h), F1(sl.h_end)).0
    }

    fn v(rng: &mut Pcg, s: f32) -> Vec3 {
        Vec3::new(rng.next_f32(), rng.next_f32(), rng.next_f32()) * 2.0 * s - Vec3::splat(s)
    }

    /// A segment the slab of a triangle, or of a quad or a folded pair,
    /// clears lies strictly on one side of each of its triangles, in f64:
    /// at scales 1e-4 to 1e5 and 1e5 from the origin, for segments whose
    /// ends are from 1e-7 of the scale to the scale off the plane, on
    /// either side of it, and segments through it.
    #[test]
    fn a_cleared_segment_misses_every_triangle_of_its_slab() {
        let mut rng = Pcg::new(5);
        let (mut cleared, mut clear_cases) = (0, 0);
        for (scale, offset) in [(1.0f32, 0.0f32), (1e-4, 0.0), (1e5, 0.0), (1.0, 1e5)] {
            for case in 0..3000 {
                let at = Vec3::splat(offset);
                let a = at + v(&mut rng, scale);
                let b = at + v(&mut rng, scale);
                let c = at + v(&mut rng, scale);
                // A quad (a, b, c), (a, c, d) with d near the plane, or
                // folded off it.
                let fold = if case % 2 == 0 { 1e-6 } else { 0.3 };
                let n = (b - a).cross(c - a).normalize();
                let d = a + (c - b) + n * fold * scale * (rng.next_f32() - 0.5);
                let tris: Vec<[Vec3; 3]> = if case % 3 == 0 {
                    vec![[a, b, c]]
                } else {
                    vec![[a, b, c], [a, c, d]]
                };
                let sl = slab(&tris);
                assert!(sl.h_end.is_finite());
                // Ends at a distance from 1e-7 to 1 of the scale, on the
                // same side or not.
                let end = |rng: &mut Pcg, side: f32| {
                    let dist = scale * 10f32.powf(-7.0 * rng.next_f32()) * side;
                    let p = a + (b - a) * rng.next_f32() + (c - a) * rng.next_f32() * 0.5;
                    p + n * dist * (1.0 + fold)
                };
                let side = if rng.next_f32() < 0.5 { 1.0 } else { -1.0 };
                let o = end(&mut rng, side);
                let e_side = if case % 5 == 0 { -side } else { side };
                let e = end(&mut rng, e_side);
                let is_clear = clears(&sl, o, e);
                if e_side == side {
                    clear_cases += 1;
                }
                if !is_clear {
                    continue;
                }
                cleared += 1;
                // The segment's exact end: o + d, exact in f64.
                let oe = o.as_dvec3() + (e - o).as_dvec3();
                for t in &tris {
                    let (so, se) = (orient(t, o.as_dvec3()), orient(t, oe));
                    assert!(
                        so.is_some() && so == se,
                        "scale {scale} offset {offset} case {case}: cleared a segment \
                         not wholly on one side of {t:?}: {o} to {oe}"
                    );
                }
            }
        }
        // Not vacuous: many of them were cleared.
        assert!(
            cleared * 4 > clear_cases,
            "cleared {cleared} of {clear_cases} one-sided segments"
        );
    }

    /// A shadow segment as the renderer spawns one, from a point on a wall
    /// (its barycentric error bound, `spawn_origin`) to a point well off its
    /// plane on the side it leaves to, is cleared by the wall's slab, a
    /// triangle's or a quad's: the wall a ray starts from costs a plane test
    /// too. The walls are a room's, square to an axis but for the tilt of a
    /// rotation by a right angle in f32 (cos π/2 = −4.4e-8), as the Cornell
    /// box's are. At scales 1e-4 to 1e5; 1e5 from the origin the end's
    /// margin grows with its distance from the origin (about 6e-6 of it),
    /// so the end is taken farther off there. (On an oblique wall the side
    /// of a point in f32 rounds by as much as the spawn offset, and the
    /// wall a segment starts from is tested as before.)
    #[test]
    fn a_shadow_segment_leaving_a_wall_is_cleared_of_it() {
        use crate::render::geometry::{barycentric_error, spawn_origin};
        let mut rng = Pcg::new(9);
        let tilt = (std::f32::consts::FRAC_PI_2).cos();
        for (scale, offset, far) in [
            (1.0f32, 0.0f32, 0.01f32),
            (1e-4, 0.0, 0.01),
            (1e5, 0.0, 0.01),
            (1.0, 1e5, 2.0),
        ] {
            for case in 0..2000 {
                let k = case % 3;
                let (i, j) = ((k + 1) % 3, (k + 2) % 3);
                let level = offset + scale * (2.0 * rng.next_f32() - 1.0);
                let corner = |u: f32, w: f32| {
                    let (u, w) = (offset + u * scale, offset + w * scale);
                    let mut p = [0.0f32; 3];
                    (p[i], p[j], p[k]) = (u, w, level + tilt * u);
                    Vec3::from(p)
                };
                let (a, b, c, d) = (
                    corner(-1.0, -1.0),
                    corner(1.0, -1.0),
                    corner(1.0, 1.0),
                    corner(-1.0, 1.0),
                );
                let tris: Vec<[Vec3; 3]> = if case % 2 == 0 {
                    vec![[a, b, c]]
                } else {
                    vec![[a, b, c], [a, c, d]]
                };
                let tri = [a, b, c];
                let ng = (b - a).cross(c - a).normalize();
                let (b1, b2) = (rng.next_f32() * 0.5, rng.next_f32() * 0.5);
                let b0 = 1.0 - b1 - b2;
                let p = a * b0 + b * b1 + c * b2;
                let side = if case % 4 < 2 { 1.0 } else { -1.0 };
                let lift = far * scale.max(1.0) + rng.next_f32() * scale;
                let e = p + ng * side * lift + (b - a) * 0.3 * rng.next_f32();
                let o = spawn_origin(p, barycentric_error(&tri, b0, b1, b2), ng, e - p);
                let sl = slab(&tris);
                let cleared = clears(&sl, o, e);
                assert!(
                    cleared,
                    "scale {scale} offset {offset} case {case}: not cleared: {o} to {e}, {sl:?}"
                );
            }
        }
    }
}
