//! Boxes of the flat list: a `cube` shape (the cube [−1, 1]³ under an
//! affine transform, a parallelepiped) whose twelve triangles are all in
//! the flat list is tested as one box, by its slabs in its own frame,
//! instead of triangle by triangle. Its twelve triangles stay in the packs
//! (what a hit's vertices, primitive and shading are read from) but are
//! masked out of the flat list's triangle tests; a box hit names the
//! triangle of the face it is on and the barycentrics of the point there,
//! so everything downstream of a query sees a triangle hit.
//!
//! Twelve triangles are six pair tests of every lane (`packet::flat`), the
//! box about one: the Cornell box's two blocks are two thirds of its
//! triangles.
//!
//! The test is written once, for lanes of any width ([`Simd`]), and the
//! scalar queries run it with one lane, so a lane of the packet loop finds
//! exactly the hit the scalar query finds. Their one ray's three axes are
//! first worked side by side in one SSE register (`axes_one`, the same
//! operations in the same order), and a box the ray cannot meet is left
//! there, before the face it would enter by is worked out.
//!
//! A box is one closed surface, so nothing slips between its faces. Its
//! hit is where the ray enters it, or, for a ray that starts inside or on
//! it (within the error bound of t), where it leaves: what the triangles'
//! own tests find first. The bound on t's error keeps a ray spawned from
//! the box from finding the face it left, as the triangles' bound does.

use super::{word_of, LANES};
use crate::render::geometry::gamma;
use crate::render::simd::scalar::{Scalar, F1, M1, U1};
use crate::render::simd::{Float, Mask, Simd, Uint, V3};
use glam::{DMat3, DMat4, DVec3, Vec3};

/// What the scene builder knows of a cube it turned into triangles.
#[derive(Clone, Copy, Debug)]
pub struct BoxPrims {
    /// The cube's transform (from [−1, 1]³).
    pub to_world: DMat4,
    /// Its first primitive: it became the twelve from there on, face by
    /// face (axis · 2 + (side > 0)), two triangles each: (c0, c1, c2) and
    /// (c0, c2, c3) of the face's corners (−1, −1), (1, −1), (1, 1),
    /// (−1, 1) in its (axis + 1, axis + 2) plane.
    pub first: u32,
    /// Per face: whether its triangles were stored with their second and
    /// third vertices swapped (to wind them with the face's normal).
    pub swapped: [bool; 6],
}

/// Whether primitive `prim` is one of the twelve of the cube whose first
/// is `first`.
#[inline]
pub fn in_cube(first: u32, prim: u32) -> bool {
    prim.wrapping_sub(first) < 12
}

/// A box as the flat list's queries test it.
#[derive(Clone, Copy, Debug)]
pub struct FlatBox {
    /// The centre, and the inverse transform's linear part row by row
    /// (local = A · (p − c)) with its magnitudes.
    c: [f32; 3],
    a: [[f32; 3]; 3],
    a_abs: [[f32; 3]; 3],
    /// Whether the faces on the + side of their axis hold their triangles
    /// with two vertices swapped (those on the − side then do not: the
    /// sides of a face wind opposite ways in the cube's frame).
    flip: bool,
    /// The first of its twelve primitives (the rest follow in face order).
    pub first: u32,
    /// Each triangle's word in the packs (see `Accel::pack_words`), by
    /// face · 2 + (the second of the face), zero past the twelfth.
    words: [u32; 16],
    /// The same centre and matrices by column, four floats each (the last
    /// zero), for the one-ray test's four-wide registers (`axes_one`).
    c4: [f32; 4],
    cols: [[f32; 4]; 3],
    cols_abs: [[f32; 4]; 3],
}

impl FlatBox {
    /// The box of `p`, whose triangles are at `lanes` (pack · 8 + lane, by
    /// triangle), or None if its transform has no inverse in f32 or the
    /// triangles were wound otherwise than by side (then they stay
    /// triangles).
    pub fn new(p: &BoxPrims, lanes: [u32; 12]) -> Option<Self> {
        let m = DMat3::from_mat4(p.to_world);
        let det = m.determinant();
        let flip = p.swapped[1];
        let by_side = (0..6).all(|f| p.swapped[f] == (flip == (f % 2 == 1)));
        if !(det.is_finite() && det != 0.0 && by_side) {
            return None;
        }
        let inv = m.inverse().transpose();
        let row = |r: DVec3| r.as_vec3().to_array();
        let a = [row(inv.x_axis), row(inv.y_axis), row(inv.z_axis)];
        let c = p.to_world.w_axis.truncate().as_vec3();
        if !(a.iter().flatten().all(|x| x.is_finite()) && c.is_finite()) {
            return None;
        }
        let mut words = [0u32; 16];
        for (w, &l) in words.iter_mut().zip(&lanes) {
            *w = word_of(l as usize / LANES, l as usize % LANES);
        }
        let a_abs = a.map(|r| r.map(f32::abs));
        let col = |m: &[[f32; 3]; 3], j: usize| [m[0][j], m[1][j], m[2][j], 0.0];
        Some(FlatBox {
            c: c.to_array(),
            a,
            a_abs,
            flip,
            first: p.first,
            words,
            c4: [c.x, c.y, c.z, 0.0],
            cols: std::array::from_fn(|j| col(&a, j)),
            cols_abs: std::array::from_fn(|j| col(&a_abs, j)),
        })
    }
}

/// Each lane's ray against a box's slabs.
struct Slabs<S: Simd> {
    /// The ray in the box's frame.
    o: V3<S::F>,
    d: V3<S::F>,
    /// Where it enters and leaves, and the bounds on their errors.
    t_near: S::F,
    t_far: S::F,
    dt_near: S::F,
    dt_far: S::F,
    /// The axis each was on (0 where `is0`, 1 where `is1`, else 2), and
    /// whether on its + side: entered on the side the ray comes from, left
    /// on the one it goes to.
    near0: S::M,
    near1: S::M,
    far0: S::M,
    far1: S::M,
    near_pos: S::M,
    far_pos: S::M,
}

/// Row `r` of a 3 × 3 matrix applied to each lane's `v`: plain products
/// and sums, in one order for every lane width.
#[inline(always)]
fn row<S: Simd>(r: &[f32; 3], v: V3<S::F>) -> S::F {
    S::F::splat(r[0]) * v.x + S::F::splat(r[1]) * v.y + S::F::splat(r[2]) * v.z
}

/// Each lane's ray in a box's frame, and per axis where it crosses the
/// slab's two planes (nearer, farther) and the bound on their error: what
/// `finish` makes `Slabs` of.
struct Axes<S: Simd> {
    o: V3<S::F>,
    d: V3<S::F>,
    near: [S::F; 3],
    far: [S::F; 3],
    dt: [S::F; 3],
}

#[inline(always)]
fn slabs<S: Simd>(b: &FlatBox, o: V3<S::F>, d: V3<S::F>) -> Slabs<S> {
    finish(axes::<S>(b, o, d))
}

/// [`slabs`] of one ray, its three axes side by side in one register where
/// there are four-wide registers: the same operations in the same order,
/// so the same bits (`one_ray_slabs_are_the_lanes_slabs` checks). None if
/// the ray cannot meet the box in (0, `t_max`): it misses the box, or the
/// box is behind it or past `t_max` (then neither query finds anything,
/// and what tells which face is where is not worked out).
#[inline(always)]
fn slabs_one(b: &FlatBox, o: Vec3, d: Vec3, t_max: f32) -> Option<Slabs<Scalar>> {
    #[cfg(target_arch = "x86_64")]
    let a = axes_one(b, o, d);
    #[cfg(not(target_arch = "x86_64"))]
    let a = axes::<Scalar>(b, V3::splat(o), V3::splat(d));
    // As `finish` computes them. A hit is at t_near or t_far, above a
    // bound that is not negative, so both need t_near ≤ t_far, t_far > 0
    // and t_near < t_max (false where any is NaN, as the queries' tests).
    let t_near = a.near[0].max(a.near[1]).max(a.near[2]).0;
    let t_far = a.far[0].min(a.far[1]).min(a.far[2]).0;
    (t_near <= t_far && t_far > 0.0 && t_near < t_max).then(|| finish(a))
}

#[inline(always)]
fn axes<S: Simd>(b: &FlatBox, o: V3<S::F>, d: V3<S::F>) -> Axes<S> {
    let one = S::F::splat(1.0);
    // Relative to the centre first: far from the origin, A·o would cancel
    // two large numbers; o − c is exact for a nearby ray.
    let q = V3::new(
        o.x - S::F::splat(b.c[0]),
        o.y - S::F::splat(b.c[1]),
        o.z - S::F::splat(b.c[2]),
    );
    let ol = V3::new(
        row::<S>(&b.a[0], q),
        row::<S>(&b.a[1], q),
        row::<S>(&b.a[2], q),
    );
    let dl = V3::new(
        row::<S>(&b.a[0], d),
        row::<S>(&b.a[1], d),
        row::<S>(&b.a[2], d),
    );
    let qa = q.abs();
    let (mut near, mut far, mut dt) = ([S::F::zero(); 3], [S::F::zero(); 3], [S::F::zero(); 3]);
    for axis in 0..3 {
        let (oa, da) = match axis {
            0 => (ol.x, dl.x),
            1 => (ol.y, dl.y),
            _ => (ol.z, dl.z),
        };
        let inv = one / da;
        let lo = (-one - oa) * inv;
        let hi = (one - oa) * inv;
        near[axis] = lo.min(hi);
        far[axis] = lo.max(hi);
        // The local coordinate's error: of o − c (half an ulp each), of the
        // three products and two sums, and of A's own rounding, within
        // γ(5) of Σ|a|·|q|; a plane's t moves by that over |d|, and the
        // subtraction and the division add two roundings of t itself.
        dt[axis] = S::F::splat(gamma(7)) * row::<S>(&b.a_abs[axis], qa) * inv.abs();
    }
    Axes {
        o: ol,
        d: dl,
        near,
        far,
        dt,
    }
}

/// [`axes`] of one ray in SSE: a row of the matrix applied to a vector is
/// the columns scaled by its coordinates and summed, lane by lane the same
/// products and sums; `minps`/`maxps` return their second operand where
/// the first is not smaller (larger), as `F1::min`/`max` do.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
fn axes_one(b: &FlatBox, o: Vec3, d: Vec3) -> Axes<Scalar> {
    use std::arch::x86_64::*;
    // SAFETY: SSE is part of x86-64; the loads read four floats of arrays
    // of four.
    unsafe {
        let ld = |v: &[f32; 4]| _mm_loadu_ps(v.as_ptr());
        let lane = |v: __m128, i: i32| -> __m128 {
            match i {
                0 => _mm_shuffle_ps::<0x00>(v, v),
                1 => _mm_shuffle_ps::<0x55>(v, v),
                _ => _mm_shuffle_ps::<0xaa>(v, v),
            }
        };
        let apply = |m: &[[f32; 4]; 3], v: __m128| {
            let x = _mm_mul_ps(ld(&m[0]), lane(v, 0));
            let y = _mm_mul_ps(ld(&m[1]), lane(v, 1));
            let z = _mm_mul_ps(ld(&m[2]), lane(v, 2));
            _mm_add_ps(_mm_add_ps(x, y), z)
        };
        let q = _mm_sub_ps(_mm_setr_ps(o.x, o.y, o.z, 0.0), ld(&b.c4));
        let ol = apply(&b.cols, q);
        let dl = apply(&b.cols, _mm_setr_ps(d.x, d.y, d.z, 0.0));
        let one = _mm_set1_ps(1.0);
        let inv = _mm_div_ps(one, dl);
        let lo = _mm_mul_ps(_mm_sub_ps(_mm_set1_ps(-1.0), ol), inv);
        let hi = _mm_mul_ps(_mm_sub_ps(one, ol), inv);
        let sign = _mm_set1_ps(-0.0);
        let qa = _mm_andnot_ps(sign, q);
        let dt = _mm_mul_ps(
            _mm_mul_ps(_mm_set1_ps(gamma(7)), apply(&b.cols_abs, qa)),
            _mm_andnot_ps(sign, inv),
        );
        let f = |v: __m128| {
            let mut a = [0.0f32; 4];
            _mm_storeu_ps(a.as_mut_ptr(), v);
            [F1(a[0]), F1(a[1]), F1(a[2])]
        };
        let (o3, d3) = (f(ol), f(dl));
        Axes {
            o: V3::new(o3[0], o3[1], o3[2]),
            d: V3::new(d3[0], d3[1], d3[2]),
            near: f(_mm_min_ps(lo, hi)),
            far: f(_mm_max_ps(lo, hi)),
            dt: f(dt),
        }
    }
}

/// Where each lane's ray enters and leaves the box, of its slabs.
#[inline(always)]
fn finish<S: Simd>(a: Axes<S>) -> Slabs<S> {
    let Axes {
        o: ol,
        d: dl,
        near,
        far,
        dt,
    } = a;
    let t_near = near[0].max(near[1]).max(near[2]);
    let t_far = far[0].min(far[1]).min(far[2]);
    let near0 = near[0].eq(t_near);
    let near1 = !near0 & near[1].eq(t_near);
    let far0 = far[0].eq(t_far);
    let far1 = !far0 & far[1].eq(t_far);
    let dl3 = [dl.x, dl.y, dl.z];
    let near_pos = pick::<S>(dl3, near0, near1).lt(S::F::zero());
    let far_pos = pick::<S>(dl3, far0, far1).gt(S::F::zero());
    Slabs {
        o: ol,
        d: dl,
        t_near,
        t_far,
        dt_near: pick::<S>(dt, near0, near1),
        dt_far: pick::<S>(dt, far0, far1),
        near0,
        near1,
        far0,
        far1,
        near_pos,
        far_pos,
    }
}

/// `v[axis]` per lane, the axis named by a mask pair.
#[inline(always)]
fn pick<S: Simd>(v: [S::F; 3], is0: S::M, is1: S::M) -> S::F {
    S::F::select(is0, v[0], S::F::select(is1, v[1], v[2]))
}

/// `a` where `m` holds, else `b`.
#[inline(always)]
fn either<S: Simd>(m: S::M, a: S::M, b: S::M) -> S::M {
    (m & a) | (!m & b)
}

/// The triangle of the box at distance `t` on the face of axis (`is0`,
/// `is1`) and side `pos` (+ where it holds): its index (face · 2 +
/// second) and the point's barycentrics in it.
#[inline(always)]
fn face<S: Simd>(
    b: &FlatBox,
    s: &Slabs<S>,
    t: S::F,
    is0: S::M,
    is1: S::M,
    pos: S::M,
) -> (S::U, S::F, S::F) {
    let one = S::F::splat(1.0);
    let half = S::F::splat(0.5);
    let p = [s.o.x + t * s.d.x, s.o.y + t * s.d.y, s.o.z + t * s.d.z];
    // The face's plane axes: (axis + 1, axis + 2). Clamped to the face (a
    // NaN of a grazing ray becomes −1: max returns its second operand).
    let x = pick::<S>([p[1], p[2], p[0]], is0, is1).max(-one).min(one);
    let y = pick::<S>([p[2], p[0], p[1]], is0, is1).max(-one).min(one);
    let second = x.lt(y);
    let b1 = S::F::select(second, (x + one) * half, (x - y) * half);
    let b2 = S::F::select(second, (y - x) * half, (y + one) * half);
    let swap = if b.flip { pos } else { !pos };
    let (b1, b2) = (S::F::select(swap, b2, b1), S::F::select(swap, b1, b2));
    let axis = S::U::select(
        is0,
        S::U::splat(0),
        S::U::select(is1, S::U::splat(4), S::U::splat(8)),
    );
    (axis | bit::<S>(pos, 2) | bit::<S>(second, 1), b1, b2)
}

/// `v` where `m` holds, else 0.
#[inline(always)]
fn bit<S: Simd>(m: S::M, v: u32) -> S::U {
    S::U::select(m, S::U::splat(v), S::U::splat(0))
}

/// A box's words (or any 16-entry table) per lane.
#[inline(always)]
fn lookup<S: Simd>(table: &[u32; 16], k: S::U) -> S::U {
    if S::W >= 16 {
        k.permute(S::U::load(&table[..S::W]))
    } else {
        // SAFETY: k < 12 in every lane (`face`).
        unsafe { k.gather(table) }
    }
}

/// What a box gave each lane's closest-hit query.
pub struct BoxHit<S: Simd> {
    /// Lanes hit at `dt < t < t_max`.
    pub hit: S::M,
    pub t: S::F,
    /// The triangle hit: its word in the packs, its index among the box's
    /// twelve, and the barycentrics of the point in it.
    pub word: S::U,
    pub k: S::U,
    pub b1: S::F,
    pub b2: S::F,
}

/// The first hit of each lane's ray (o, d) on box `b` below `t_max`.
#[inline(always)]
pub fn closest<S: Simd>(b: &FlatBox, o: V3<S::F>, d: V3<S::F>, t_max: S::F) -> BoxHit<S> {
    hit_of(b, &slabs::<S>(b, o, d), t_max)
}

/// [`closest`] of one ray (o, d): what a lane of it finds.
#[inline(always)]
pub fn closest_one(b: &FlatBox, o: Vec3, d: Vec3, t_max: f32) -> BoxHit<Scalar> {
    match slabs_one(b, o, d, t_max) {
        Some(s) => hit_of(b, &s, F1(t_max)),
        None => BoxHit {
            hit: M1(false),
            t: F1(0.0),
            word: U1(0),
            k: U1(0),
            b1: F1(0.0),
            b2: F1(0.0),
        },
    }
}

/// The first hit below `t_max` of rays whose slabs are `s`.
#[inline(always)]
fn hit_of<S: Simd>(b: &FlatBox, s: &Slabs<S>, t_max: S::F) -> BoxHit<S> {
    let zero = S::F::zero();
    let crosses = s.t_near.le(s.t_far);
    let entry = s.t_near.gt(s.dt_near);
    let t = S::F::select(entry, s.t_near, s.t_far);
    let dt = S::F::select(entry, s.dt_near, s.dt_far);
    let hit = crosses & t.gt(dt) & t.lt(t_max);
    let mut out = BoxHit {
        hit,
        t,
        word: S::U::splat(0),
        k: S::U::splat(0),
        b1: zero,
        b2: zero,
    };
    if hit.none() {
        return out;
    }
    let is0 = either::<S>(entry, s.near0, s.far0);
    let is1 = either::<S>(entry, s.near1, s.far1);
    let pos = either::<S>(entry, s.near_pos, s.far_pos);
    let (k, b1, b2) = face::<S>(b, s, t, is0, is1, pos);
    out.word = lookup::<S>(&b.words, k);
    (out.k, out.b1, out.b2) = (k, b1, b2);
    out
}

/// Whether box `b`, but its primitive `skip` (per lane; any other id
/// skips nothing), blocks each lane's ray (o, d) before `t_max`: whether
/// the ray enters or leaves it in (dt, t_max) on a triangle other than
/// `skip`, as its triangles' tests would find.
#[inline(always)]
pub fn blocks<S: Simd>(b: &FlatBox, o: V3<S::F>, d: V3<S::F>, t_max: S::F, skip: S::U) -> S::M {
    blocked(b, &slabs::<S>(b, o, d), t_max, skip)
}

/// [`blocks`] of one ray (o, d).
#[inline(always)]
pub fn blocks_one(b: &FlatBox, o: Vec3, d: Vec3, t_max: f32, skip: u32) -> bool {
    slabs_one(b, o, d, t_max).is_some_and(|s| blocked(b, &s, F1(t_max), U1(skip)).0)
}

/// Whether box `b` but `skip` blocks rays whose slabs are `s` before
/// `t_max`.
#[inline(always)]
fn blocked<S: Simd>(b: &FlatBox, s: &Slabs<S>, t_max: S::F, skip: S::U) -> S::M {
    let crosses = s.t_near.le(s.t_far);
    let entry = crosses & s.t_near.gt(s.dt_near) & s.t_near.lt(t_max);
    let exit = crosses & s.t_far.gt(s.dt_far) & s.t_far.lt(t_max);
    let first = S::U::splat(b.first);
    // Only a shadow ray aimed at this box (an emitter) skips one of its
    // triangles: the others need not know which face they cross.
    let own = (skip - first).lt(S::U::splat(12));
    if (own & (entry | exit)).none() {
        return entry | exit;
    }
    let (kn, _, _) = face::<S>(b, s, s.t_near, s.near0, s.near1, s.near_pos);
    let (kf, _, _) = face::<S>(b, s, s.t_far, s.far0, s.far1, s.far_pos);
    (entry & !(first + kn).eq(skip)) | (exit & !(first + kf).eq(skip))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::render::geometry::Ray;
    use crate::render::shape::TriRay;

    /// The twelve triangles of a cube under `m`, as the scene builder
    /// makes them (wound with their face's normal), and its `BoxPrims`.
    fn cube(m: DMat4) -> (Vec<[Vec3; 3]>, BoxPrims) {
        let nm = DMat3::from_mat4(m).inverse().transpose();
        let mut tris = Vec::new();
        let mut swapped = [false; 6];
        for axis in 0..3 {
            for (side, sign) in [-1.0f64, 1.0].into_iter().enumerate() {
                let mut n = DVec3::ZERO;
                n[axis] = sign;
                let (mut u, mut v) = (DVec3::ZERO, DVec3::ZERO);
                u[(axis + 1) % 3] = 1.0;
                v[(axis + 2) % 3] = 1.0;
                let c = [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)]
                    .map(|(x, y)| m.transform_point3(n + u * x + v * y));
                let f = nm * n;
                let swap = (c[1] - c[0]).cross(c[2] - c[0]).dot(f) < 0.0;
                swapped[axis * 2 + side] = swap;
                for t in [[c[0], c[1], c[2]], [c[0], c[2], c[3]]] {
                    let mut t = t.map(|p| p.as_vec3());
                    if swap {
                        t.swap(1, 2);
                    }
                    tris.push(t);
                }
            }
        }
        let p = BoxPrims {
            to_world: m,
            first: 0,
            swapped,
        };
        (tris, p)
    }

    /// The one-ray tests find what one lane finds, and their slabs are the
    /// lanes' to the bit, NaN or not: for rays in every direction, along
    /// the box's axes (zero components, infinite reciprocals), from its
    /// planes and its centre, at every scale; so a shadow or closest-hit
    /// query finds what its lane of the packet loop finds.
    #[test]
    fn one_ray_slabs_are_the_lanes_slabs() {
        let mut rng = crate::render::sampler::Pcg::new(17);
        let mut r = || Vec3::new(rng.next_f32(), rng.next_f32(), rng.next_f32()) * 2.0 - Vec3::ONE;
        let bits = |v: F1| v.0.to_bits();
        let (mut checked, mut hits) = (0, 0);
        for (scale, offset, turned) in [(1.0, 0.0, true), (1e-4, 0.0, false), (1e5, 1e5, true)] {
            let rot = if turned {
                DMat4::from_rotation_z(0.5) * DMat4::from_rotation_x(1.1)
            } else {
                DMat4::IDENTITY
            };
            let m = DMat4::from_translation(DVec3::splat(offset))
                * rot
                * DMat4::from_scale(DVec3::new(0.4, 1.3, 0.7) * scale);
            let b = FlatBox::new(&cube(m).1, std::array::from_fn(|k| k as u32)).unwrap();
            let c = Vec3::splat(offset as f32);
            let s = scale as f32;
            for i in 0..3000 {
                let o = match i % 4 {
                    0 => c,
                    1 => c + Vec3::new(0.4, 0.0, 0.0) * s,
                    _ => c + r() * (3.0 * s),
                };
                let d = match i % 3 {
                    0 => r().normalize_or(Vec3::Y),
                    1 => [Vec3::X, -Vec3::Y, Vec3::Z, Vec3::ZERO][i % 4],
                    _ => Vec3::new(r().x, 0.0, -1.0).normalize(),
                };
                let lanes = slabs::<Scalar>(&b, V3::splat(o), V3::splat(d));
                let (ov, dv) = (V3::splat(o), V3::splat(d));
                for t_max in [f32::INFINITY, 2.0 * s, 0.3 * s] {
                    let (h1, hl) = (
                        closest_one(&b, o, d, t_max),
                        closest::<Scalar>(&b, ov, dv, F1(t_max)),
                    );
                    assert_eq!(h1.hit, hl.hit, "o {o} d {d} t_max {t_max}");
                    if hl.hit.0 {
                        let h =
                            |h: &BoxHit<Scalar>| (bits(h.t), h.k, h.word, bits(h.b1), bits(h.b2));
                        assert_eq!(h(&h1), h(&hl), "o {o} d {d} t_max {t_max}");
                    }
                    for skip in [u32::MAX, 3, 8] {
                        assert_eq!(
                            blocks_one(&b, o, d, t_max, skip),
                            blocks::<Scalar>(&b, ov, dv, F1(t_max), U1(skip)).0,
                            "o {o} d {d} t_max {t_max} skip {skip}"
                        );
                    }
                }
                let Some(one) = slabs_one(&b, o, d, f32::INFINITY) else {
                    let (t0, t1) = (lanes.t_near.0, lanes.t_far.0);
                    let meets = t0 <= t1 && t1 > 0.0 && t0 < f32::INFINITY;
                    assert!(!meets, "o {o} d {d} scale {scale}");
                    continue;
                };
                let f = |s: &Slabs<Scalar>| {
                    [s.o.x, s.o.y, s.o.z, s.d.x, s.d.y, s.d.z]
                        .into_iter()
                        .chain([s.t_near, s.t_far, s.dt_near, s.dt_far])
                        .map(bits)
                        .collect::<Vec<_>>()
                };
                let m = |s: &Slabs<Scalar>| {
                    [s.near0, s.near1, s.far0, s.far1, s.near_pos, s.far_pos].map(|m| m.0)
                };
                assert_eq!(f(&one), f(&lanes), "o {o} d {d} scale {scale}");
                assert_eq!(m(&one), m(&lanes), "o {o} d {d} scale {scale}");
                checked += 1;
                hits += closest_one(&b, o, d, f32::INFINITY).hit.0 as u32;
            }
        }
        // Half the rays reach the box (the rest test the early miss), and
        // nearly all of those hit it.
        assert!(checked > 3000 && hits > 3000, "{checked} {hits}");
    }

    /// At every scale and far from the origin, a ray's box hit is where its
    /// triangles' tests find theirs: the same triangle (but on a face's
    /// diagonal or edge, where either is right), the same distance and the
    /// same point, within rounding; and it misses where they all miss.
    #[test]
    fn a_box_hit_is_its_triangles_hit() {
        let mut rng = crate::render::sampler::Pcg::new(5);
        let mut hits = 0;
        for (scale, offset) in [
            (1.0, 0.0),
            (1e-4, 0.0),
            (1e5, 0.0),
            (1.0, 1e5),
            (1e-3, -3e4),
        ] {
            let rot = DMat4::from_rotation_y(0.3) * DMat4::from_rotation_x(-0.7);
            let m = DMat4::from_translation(DVec3::splat(offset))
                * rot
                * DMat4::from_scale(DVec3::new(0.3, 0.61, 0.28) * scale);
            let (tris, p) = cube(m);
            let b = FlatBox::new(&p, std::array::from_fn(|k| k as u32)).unwrap();
            for i in 0..4000 {
                let r = |rng: &mut crate::render::sampler::Pcg| {
                    Vec3::new(rng.next_f32(), rng.next_f32(), rng.next_f32()) * 2.0 - Vec3::ONE
                };
                let o = r(&mut rng) * (3.0 * scale as f32) + Vec3::splat(offset as f32);
                let target = if i % 2 == 0 {
                    r(&mut rng) * (0.6 * scale as f32) + Vec3::splat(offset as f32)
                } else {
                    r(&mut rng) * (2.0 * scale as f32) + Vec3::splat(offset as f32)
                };
                let d = (target - o).normalize_or(Vec3::X);
                let ray = Ray {
                    o,
                    d,
                    t_max: f32::INFINITY,
                };
                let tr = TriRay::new(&ray);
                let mut best: Option<(f32, usize, f32, f32)> = None;
                for (k, t) in tris.iter().enumerate() {
                    let t_max = best.map_or(f32::INFINITY, |b| b.0);
                    if let Some((th, b1, b2)) = tr.intersect(t, t_max) {
                        best = Some((th, k, b1, b2));
                    }
                }
                let h = closest::<Scalar>(&b, V3::splat(o), V3::splat(d), F1(f32::INFINITY));
                let got = h.hit.0.then_some((h.t.0, h.k.0 as usize, h.b1.0, h.b2.0));
                // Far from the origin, the vertices' rounding.
                let far = f32::EPSILON * 16.0 * o.abs().max_element();
                let slack = 1e-3 + far / scale as f32;
                let (Some(want), Some(got)) = (best, got) else {
                    // A grazing ray may hit one and not the other, by a
                    // rounding, only within rounding of an edge.
                    if let Some(w) = best.or(got) {
                        let bary = [1.0 - w.2 - w.3, w.2, w.3];
                        let edge = bary.iter().any(|x| x.abs() < slack);
                        assert!(edge, "one found {w:?}, the other nothing (scale {scale})");
                    }
                    continue;
                };
                hits += 1;
                let tol = 1e-4 * (want.0 + scale as f32) + far;
                assert!(
                    (want.0 - got.0).abs() <= tol,
                    "t {want:?} vs {got:?}: {o} {d} {scale} {offset}"
                );
                let point = |k: usize, b1: f32, b2: f32| {
                    let t = tris[k];
                    t[0] * (1.0 - b1 - b2) + t[1] * b1 + t[2] * b2
                };
                let (pw, pg) = (point(want.1, want.2, want.3), point(got.1, got.2, got.3));
                assert!(
                    (pw - pg).length() <= 1e-4 * (scale as f32 + o.abs().max_element()),
                    "point {pw} vs {pg}: {want:?} vs {got:?} (scale {scale})"
                );
                if want.1 != got.1 {
                    // Another triangle: only at a diagonal or an edge.
                    let bary = [1.0 - got.2 - got.3, got.2, got.3];
                    assert!(bary.iter().any(|x| x.abs() < slack), "{want:?} vs {got:?}");
                }
            }
        }
        assert!(hits > 5 * 1000, "{hits} hits");
    }

    /// A ray spawned from a box hit does not find the box again where it
    /// leaves the surface outward, and finds another face where it goes
    /// inward: at every scale and far from the origin (but for a box below
    /// the rounding of its position, whose triangles have no area).
    #[test]
    fn a_ray_leaving_the_box_does_not_find_it_again() {
        let mut rng = crate::render::sampler::Pcg::new(9);
        for (scale, offset) in [
            (1.0, 0.0),
            (1e-4, 0.0),
            (1e5, 0.0),
            (1.0, 1e5),
            (1e-3, -30.0),
        ] {
            let m = DMat4::from_translation(DVec3::new(offset, -offset, 0.5 * offset))
                * DMat4::from_rotation_z(0.4)
                * DMat4::from_scale(DVec3::new(0.5, 0.2, 0.9) * scale);
            let (tris, p) = cube(m);
            let b = FlatBox::new(&p, std::array::from_fn(|k| k as u32)).unwrap();
            let (mut out, mut back) = (0, 0);
            for _ in 0..4000 {
                let r = |rng: &mut crate::render::sampler::Pcg| {
                    Vec3::new(rng.next_f32(), rng.next_f32(), rng.next_f32()) * 2.0 - Vec3::ONE
                };
                let c = Vec3::new(offset as f32, -offset as f32, 0.5 * offset as f32);
                let o = r(&mut rng) * (4.0 * scale as f32) + c;
                let d = (c + r(&mut rng) * (0.3 * scale as f32) - o).normalize_or(Vec3::X);
                let h = closest::<Scalar>(&b, V3::splat(o), V3::splat(d), F1(f32::INFINITY));
                if !h.hit.0 {
                    continue;
                }
                let t = tris[h.k.0 as usize];
                let (b1, b2) = (h.b1.0, h.b2.0);
                let b0 = 1.0 - b1 - b2;
                let pos = t[0] * b0 + t[1] * b1 + t[2] * b2;
                let p_err = (t[0] * b0).abs() + (t[1] * b1).abs() + (t[2] * b2).abs();
                let p_err = p_err * gamma(7);
                let ng = (t[1] - t[0]).cross(t[2] - t[0]).normalize();
                // (The ray may have started inside and be leaving.)
                let outward = if ng.dot(pos - c) > 0.0 { ng } else { -ng };
                for inward in [false, true] {
                    // Outward (|r| ≤ √3), or well inward (a ray nearly
                    // along the face near an edge would leave through the
                    // next face at once: the triangles' tests find nothing
                    // there either).
                    let w = if inward {
                        (r(&mut rng) * 0.3 - outward).normalize()
                    } else {
                        (r(&mut rng) + outward * 1.8).normalize()
                    };
                    let so = crate::render::geometry::spawn_origin(pos, p_err, ng, w);
                    let again =
                        closest::<Scalar>(&b, V3::splat(so), V3::splat(w), F1(f32::INFINITY));
                    if inward {
                        // Far from the origin, the offset of a point within
                        // rounding of an edge can leave through the next
                        // face: then the box is behind the ray.
                        let q = so - Vec3::from(b.c);
                        let local = b.a.map(|r| Vec3::from(r).dot(q).abs());
                        if local.iter().any(|&x| x >= 1.0) {
                            continue;
                        }
                        assert!(again.hit.0, "inward ray missed the box (scale {scale})");
                        let (f, g) = (h.k.0 / 2, again.k.0 / 2);
                        assert_ne!(f, g, "found its own face again (scale {scale})");
                        back += 1;
                    } else {
                        assert!(
                            !again.hit.0,
                            "outward ray hit the box at {} (scale {scale})",
                            again.t.0
                        );
                        let blocked = blocks::<Scalar>(
                            &b,
                            V3::splat(so),
                            V3::splat(w * scale as f32),
                            F1(1.0),
                            U1(u32::MAX),
                        );
                        assert!(!blocked.0, "outward shadow ray blocked (scale {scale})");
                        out += 1;
                    }
                }
            }
            assert!(out > 500 && back > 500, "{out} {back}");
        }
    }
}
