//! Ray queries of all lanes at once against a flat list of triangles (a
//! small scene, which every ray tests whole): each triangle is broadcast and
//! tested against every lane's ray in one pass of vector instructions, so a
//! query costs no branch, no division and no call per ray and triangle.
//!
//! The test is the accel's watertight test (`TriRay`, `TriPack::test`)
//! with the same arithmetic lane by lane: each lane's ray is sheared along
//! its own dominant axis, a vertex's coordinates picked per lane by an
//! in-lane permute. Triangles are visited in the accel's order, pack by
//! pack, with the same rule for the closest hit (strictly closer than the
//! best so far), and a lane whose edge function is exactly zero is decided
//! by the scalar test in f64 after the pack, as the scalar query does. So a
//! lane finds exactly the hit the scalar query finds.
//!
//! One step is taken out of the common case: the bound on a hit's error in
//! t, which keeps a ray from finding the surface it left. It costs a third
//! of a pair's test, and it decides only hits within rounding of the
//! origin. So each ray gets one bound over the whole list's box
//! (`Sheared::bound`), and a triangle's own is computed only for the lanes
//! whose hit is below that: the same lanes pass as with the triangle's own.
//!
//! Two triangles (a, b, c), (a, c, d) side by side in a pack (a quad, a
//! cube's face, a fan) are tested as one pair: four vertices go into the
//! sheared frame instead of six, the shared edge's function is computed
//! once for both, and the rest of the test (t, its error bound, the closest
//! hit's update) runs once, for the one triangle a lane is inside. Each
//! triangle's edge functions are the values its own test computes, so the
//! pair finds what the two tests find. A lane can be inside both only where
//! the pair is folded (its projections overlap) or seen edge-on; then the
//! two triangles are tested one after the other instead.
//!
//! The list's boxes (cubes, see `accel::boxes`) are tested first, each as
//! one box, and their triangles are left out of the packs' tests. A shadow
//! query skips a triangle or pair whose slab (`accel::planes`) clears every
//! open lane's segment, and leaves out the lanes it clears where it does
//! not, as the accel's one-ray query does.

use crate::render::accel::planes::Segment;
use crate::render::accel::{boxes, word_of, FlatBox, Pairs, PlanePack, TriPack, LANES};
use crate::render::geometry::{gamma, Ray};
use crate::render::shape::TriRay;
use crate::render::simd::{Float, Mask, Simd, Uint, V3};
use glam::Vec3;

/// A flat list of triangles as the lanes' queries walk it: the accel's
/// packs, and per pack which of its lanes to test and which neighbouring
/// lanes form pairs.
pub(super) struct FlatList<'a> {
    packs: &'a [TriPack],
    layout: Vec<Layout>,
    boxes: &'a [FlatBox],
    /// Per pack, its groups' slabs, which clear shadow segments (none:
    /// every segment is tested).
    planes: &'a [PlanePack],
    /// Each lane's vertices, (x, y, z, 0) each: pack · 8 + lane.
    verts: Vec<[[f32; 4]; 3]>,
    /// The box around every vertex, (x, y, z, 0): what bounds the error of
    /// every triangle's t for a ray (`Sheared::bound`).
    lo: [f32; 4],
    hi: [f32; 4],
}

/// How one pack is walked.
#[derive(Clone, Copy, Debug)]
struct Layout {
    /// Its lanes of their own and its pairs.
    group: Pairs,
    /// Lanes whose triangles are a box's (bit per lane): not tested.
    boxed: u8,
}

impl<'a> FlatList<'a> {
    /// The list of `packs`, whose lanes `boxed(pack)` are the triangles of
    /// `boxes`, and whose groups' slabs are `planes` (or none).
    pub fn new(
        packs: &'a [TriPack],
        boxed: impl Fn(usize) -> u8,
        boxes: &'a [FlatBox],
        planes: &'a [PlanePack],
    ) -> Self {
        let layout = packs
            .iter()
            .enumerate()
            .map(|(k, pack)| {
                let boxed = boxed(k);
                Layout {
                    group: pack.pairs(boxed),
                    boxed,
                }
            })
            .collect();
        let verts: Vec<[[f32; 4]; 3]> = packs
            .iter()
            .flat_map(|pack| (0..LANES).map(|l| pack.triangle(l).map(|p| p.extend(0.0).to_array())))
            .collect();
        let (mut lo, mut hi) = ([0.0f32; 4], [0.0f32; 4]);
        for axis in 0..3 {
            let mut c = verts.iter().flatten().map(|p| p[axis]);
            let first = c.next().unwrap_or(0.0);
            (lo[axis], hi[axis]) = c.fold((first, first), |(l, h), x| (l.min(x), h.max(x)));
        }
        FlatList {
            packs,
            layout,
            boxes,
            planes,
            verts,
            lo,
            hi,
        }
    }

    /// Triangles tested, pairs among them, and pairs stored the other way
    /// round: how the list is walked.
    #[cfg(test)]
    pub fn walk(&self) -> (u32, u32, u32) {
        self.layout.iter().fold((0, 0, 0), |(l, p, s), x| {
            let own = (1u32 << x.group.lanes) - 1;
            (
                l + (own & !x.boxed as u32).count_ones(),
                p + x.group.pairs.count_ones(),
                s + x.group.swapped.count_ones(),
            )
        })
    }
}

/// The lanes' rays in the sheared frame of the watertight test.
struct Sheared<S: Simd> {
    /// Per role (x, y, z of the sheared frame): each lane's world axis (0,
    /// 1 or 2), and the lane's origin on it.
    k: [S::U; 3],
    o: [S::F; 3],
    /// Shear (x, y) and scale (z).
    s: V3<S::F>,
    /// A bound on `delta_t_det` of every triangle of the list: a hit's t
    /// above it needs no error bound of its own (see `hit_t`).
    bound: S::F,
}

/// `v`'s coordinate on the axis a mask pair names, per lane.
#[inline(always)]
fn pick<S: Simd>(v: V3<S::F>, is0: S::M, is1: S::M) -> S::F {
    S::F::select(is0, v.x, S::F::select(is1, v.y, v.z))
}

/// The axis a mask pair names (0, 1 or 2), per lane.
#[inline(always)]
fn axis<S: Simd>(is0: S::M, is1: S::M) -> S::U {
    S::U::select(
        is0,
        S::U::splat(0),
        S::U::select(is1, S::U::splat(1), S::U::splat(2)),
    )
}

impl<S: Simd> Sheared<S> {
    /// `TriRay::new` for every lane, and the bound on `delta_t_det` for
    /// `list`'s triangles.
    #[inline(always)]
    fn new(list: &FlatList, o: V3<S::F>, d: V3<S::F>) -> Self {
        let a = d.abs();
        let x_gt_y = a.x.gt(a.y);
        let kz0 = x_gt_y & a.x.gt(a.z);
        let kz1 = !x_gt_y & a.y.gt(a.z);
        let kz2 = !(kz0 | kz1);
        let dz = pick::<S>(d, kz0, kz1);
        let neg = dz.lt(S::F::zero());
        // kz = 0: (kx, ky) = (1, 2); kz = 1: (2, 0); kz = 2: (0, 1); swapped
        // when the ray points down its axis.
        let (kx0, kx1) = (kz2, kz0);
        let (ky0, ky1) = (kz1, kz2);
        let is0 = [
            S::M::from_bits((neg & ky0).bits() | (!neg & kx0).bits()),
            S::M::from_bits((neg & kx0).bits() | (!neg & ky0).bits()),
            kz0,
        ];
        let is1 = [
            S::M::from_bits((neg & ky1).bits() | (!neg & kx1).bits()),
            S::M::from_bits((neg & kx1).bits() | (!neg & ky1).bits()),
            kz1,
        ];
        let dx = pick::<S>(d, is0[0], is1[0]);
        let dy = pick::<S>(d, is0[1], is1[1]);
        let k = [
            axis::<S>(is0[0], is1[0]),
            axis::<S>(is0[1], is1[1]),
            axis::<S>(is0[2], is1[2]),
        ];
        let o = [
            pick::<S>(o, is0[0], is1[0]),
            pick::<S>(o, is0[1], is1[1]),
            pick::<S>(o, is0[2], is1[2]),
        ];
        let s = V3::new(dx / dz, dy / dz, S::F::splat(1.0) / dz);
        let bound = bound::<S>(list, &k, &o, s);
        Sheared { k, o, s, bound }
    }

    /// A vertex (x, y, z, unused) relative to each lane's origin, sheared:
    /// (x, y, z).
    #[inline(always)]
    fn rel(&self, p: &[f32; 4]) -> (S::F, S::F, S::F) {
        let ax = S::F::pick4(p, self.k[0]) - self.o[0];
        let ay = S::F::pick4(p, self.k[1]) - self.o[1];
        let az = S::F::pick4(p, self.k[2]) - self.o[2];
        (
            ax.sub_mul(self.s.x, az),
            ay.sub_mul(self.s.y, az),
            self.s.z * az,
        )
    }
}

/// An upper bound on `delta_t_det` of every triangle within the box of
/// `list`, for each lane's ray (sheared axes `k`, origin `o`, shear `s`).
///
/// A vertex p of the box has |p − o| ≤ the larger of |lo − o| and |hi − o|
/// per axis (a rounded difference is monotone in p), so its sheared x, y
/// and z are at most those magnitudes sheared the same way, with the
/// shear's magnitude, and an edge function at most twice x·y. The bound
/// adds and multiplies nonnegative numbers only, and rounding is monotone,
/// so it is at least `delta_t_det` of any triangle's largest coordinates
/// but for a few roundings of its inputs, which the factor 2 covers many
/// times over. Far from the box's scale (an overflow to ∞, a NaN in a lane
/// that holds no ray) it bounds nothing and the test computes each
/// triangle's own.
#[inline(always)]
fn bound<S: Simd>(list: &FlatList, k: &[S::U; 3], o: &[S::F; 3], s: V3<S::F>) -> S::F {
    let mut r = [S::F::zero(); 3];
    for (i, r) in r.iter_mut().enumerate() {
        let lo = S::F::pick4(&list.lo, k[i]) - o[i];
        let hi = S::F::pick4(&list.hi, k[i]) - o[i];
        *r = lo.abs().max(hi.abs());
    }
    let rx = r[0] + s.x.abs() * r[2];
    let ry = r[1] + s.y.abs() * r[2];
    let rz = s.z.abs() * r[2];
    let re = rx * ry + ry * rx;
    S::F::splat(2.0) * delta_t_det::<S>(rx, ry, rz, re)
}

/// What one triangle's test gave every lane.
struct Tested<S: Simd> {
    /// Lanes hit with `dt < t < t_max`.
    hit: S::M,
    /// Lanes with an edge function exactly zero (and not plainly outside).
    on_edge: S::M,
    /// t times det (t itself only where a lane is hit: `t_scaled / det`).
    t_scaled: S::F,
    /// The edge functions of p1 and p2, and their sum (the barycentrics
    /// are `v / det`, `w / det`).
    v: S::F,
    w: S::F,
    det: S::F,
}

/// A vertex in each lane's sheared frame: (x, y, z).
type Vertex<S> = (<S as Simd>::F, <S as Simd>::F, <S as Simd>::F);

/// A triangle's vertices in each lane's sheared frame, and its edge
/// functions (of p1–p2, p2–p0, p0–p1).
#[inline(always)]
fn sheared<S: Simd>(r: &Sheared<S>, tri: &[[f32; 4]; 3]) -> ([Vertex<S>; 3], [S::F; 3]) {
    let (ax, ay, az) = r.rel(&tri[0]);
    let (bx, by, bz) = r.rel(&tri[1]);
    let (cx, cy, cz) = r.rel(&tri[2]);
    let u = cx * by - cy * bx;
    let v = ax * cy - ay * cx;
    let w = bx * ay - by * ax;
    ([(ax, ay, az), (bx, by, bz), (cx, cy, cz)], [u, v, w])
}

/// `TriPack::test` of one triangle against every lane.
#[inline(always)]
fn test<S: Simd>(r: &Sheared<S>, tri: &[[f32; 4]; 3], t_max: S::F) -> Tested<S> {
    let zero = S::F::zero();
    let ([(ax, ay, az), (bx, by, bz), (cx, cy, cz)], [u, v, w]) = sheared(r, tri);
    let on_edge = u.eq(zero) | v.eq(zero) | w.eq(zero);
    let neg = u.lt(zero) | v.lt(zero) | w.lt(zero);
    let pos = u.gt(zero) | v.gt(zero) | w.gt(zero);
    let outside = neg & pos;
    let inside = !outside & !on_edge;
    let mut out = Tested {
        hit: S::M::splat(false),
        on_edge: on_edge.and_not(outside),
        t_scaled: zero,
        v,
        w,
        det: zero,
    };
    if inside.none() {
        return out;
    }
    out.hit = inside;
    let (mut out, unsure) = hit_t::<S>(r, out, [u, v, w], [az, bz, cz], t_max);
    if unsure.any() {
        let max = [
            ax.abs().max(bx.abs()).max(cx.abs()),
            ay.abs().max(by.abs()).max(cy.abs()),
            az.abs().max(bz.abs()).max(cz.abs()),
        ];
        settle::<S>(&mut out, unsure, [u, v, w], max);
    }
    out
}

/// The rest of a triangle's test for the lanes `x.hit` is inside, given
/// its edge functions `e` and its vertices' sheared z: t times det, and
/// which lanes hit with `dt < t < t_max`, where dt is t's error bound.
///
/// A lane whose t·|det| is above the ray's bound on every triangle's
/// dt·|det| (`Sheared::bound`) passes without its own; the lanes returned
/// as unsure are below it and wait for `settle` with their triangle's
/// bound (a t within rounding of the ray's origin: rare).
#[inline(always)]
fn hit_t<S: Simd>(
    r: &Sheared<S>,
    mut x: Tested<S>,
    e: [S::F; 3],
    z: [S::F; 3],
    t_max: S::F,
) -> (Tested<S>, S::M) {
    let det = e[0] + e[1] + e[2];
    let t_scaled = e[0] * z[0] + e[1] * z[1] + e[2] * z[2];
    let det_abs = det.abs();
    let t_det = S::F::from_bits(t_scaled.to_bits() ^ (det.to_bits() ^ det_abs.to_bits()));
    let before = x.hit & t_det.lt(t_max * det_abs);
    let clear = t_det.gt(r.bound);
    x.hit = before & clear;
    x.t_scaled = t_scaled;
    x.det = det;
    // t·|det| ≤ 0 fails any bound (a line that crosses the triangle
    // behind the origin: most of those a ray's line crosses).
    let unsure = before.and_not(clear) & t_det.gt(S::F::zero());
    (x, unsure)
}

/// The lanes `unsure` of `hit_t`, decided by their triangle's own error
/// bound from its edge functions `e` and the largest magnitudes of its
/// sheared coordinates: `TriPack::test`'s `dt < t`.
#[inline(always)]
fn settle<S: Simd>(x: &mut Tested<S>, unsure: S::M, e: [S::F; 3], max: [S::F; 3]) {
    let dt_det = delta_t_det::<S>(
        max[0],
        max[1],
        max[2],
        e[0].abs().max(e[1].abs()).max(e[2].abs()),
    );
    let det_abs = x.det.abs();
    let t_det = S::F::from_bits(x.t_scaled.to_bits() ^ (x.det.to_bits() ^ det_abs.to_bits()));
    x.hit = x.hit | (unsure & t_det.gt(dt_det));
}

/// What a pair's test gave every lane: the test of the triangle each lane
/// is inside, and each triangle's lanes on an edge.
struct PairTested<S: Simd> {
    /// Lanes hit, by the first triangle or (`second`) the second.
    x: Tested<S>,
    second: S::M,
    on_edge: [S::M; 2],
    /// Lanes inside both triangles, for which `x` is not the test: if there
    /// are any, the caller tests the two one at a time.
    both: S::M,
}

/// `test` of triangles `first` (a, b, c) and `second` (a, c, d) against
/// every lane, with the values each triangle's own test computes.
#[inline(always)]
fn test_pair<S: Simd>(
    r: &Sheared<S>,
    first: &[[f32; 4]; 3],
    second: &[[f32; 4]; 3],
    t_max: S::F,
) -> PairTested<S> {
    let zero = S::F::zero();
    let (ax, ay, az) = r.rel(&first[0]);
    let (bx, by, bz) = r.rel(&first[1]);
    let (cx, cy, cz) = r.rel(&first[2]);
    let (dx, dy, dz) = r.rel(&second[2]);
    // (a, b, c): the edge functions of b–c, c–a, a–b.
    let u1 = cx * by - cy * bx;
    let v1 = ax * cy - ay * cx;
    let w1 = bx * ay - by * ax;
    // (a, c, d): of c–d, d–a, a–c (w2 is −v1, bar the sign of a zero).
    let u2 = dx * cy - dy * cx;
    let v2 = ax * dy - ay * dx;
    let w2 = cx * ay - cy * ax;
    let (u1z, v1z, w1z, u2z, v2z) = (
        u1.eq(zero),
        v1.eq(zero),
        w1.eq(zero),
        u2.eq(zero),
        v2.eq(zero),
    );
    let (u1n, v1n, w1n, u2n, v2n) = (
        u1.lt(zero),
        v1.lt(zero),
        w1.lt(zero),
        u2.lt(zero),
        v2.lt(zero),
    );
    let (u1p, v1p, w1p, u2p, v2p) = (
        u1.gt(zero),
        v1.gt(zero),
        w1.gt(zero),
        u2.gt(zero),
        v2.gt(zero),
    );
    let on_edge1 = u1z | v1z | w1z;
    let on_edge2 = u2z | v2z | v1z;
    let outside1 = (u1n | v1n | w1n) & (u1p | v1p | w1p);
    let outside2 = (u2n | v2n | v1p) & (u2p | v2p | v1n);
    let inside1 = !outside1 & !on_edge1;
    let inside2 = !outside2 & !on_edge2;
    let mut out = PairTested {
        x: Tested {
            hit: S::M::splat(false),
            on_edge: S::M::splat(false),
            t_scaled: zero,
            v: v1,
            w: w1,
            det: zero,
        },
        second: inside2,
        on_edge: [on_edge1.and_not(outside1), on_edge2.and_not(outside2)],
        both: inside1 & inside2,
    };
    if (inside1 | inside2).none() {
        return out;
    }
    // The triangle each lane is inside: (a, b, c) or (a, c, d).
    let sel = inside2;
    let e0 = S::F::select(sel, u2, u1);
    let e1 = S::F::select(sel, v2, v1);
    let e2 = S::F::select(sel, w2, w1);
    let z1 = S::F::select(sel, cz, bz);
    let z2 = S::F::select(sel, dz, cz);
    let x = Tested {
        hit: inside1 | inside2,
        on_edge: S::M::splat(false),
        t_scaled: zero,
        v: e1,
        w: e2,
        det: zero,
    };
    let (x, unsure) = hit_t::<S>(r, x, [e0, e1, e2], [az, z1, z2], t_max);
    out.x = x;
    if unsure.any() {
        let max = [
            max_of::<S>(sel, ax, bx, cx, dx),
            max_of::<S>(sel, ay, by, cy, dy),
            max_of::<S>(sel, az, bz, cz, dz),
        ];
        settle::<S>(&mut out.x, unsure, [e0, e1, e2], max);
    }
    out
}

/// The pair starting at lane `l` of a pack, if one does, tested: its lanes
/// and what the test found, unless a lane is inside both triangles (then
/// they are tested one at a time, in lane order, as single triangles).
#[inline(always)]
fn pair_at<S: Simd>(
    r: &Sheared<S>,
    layout: Layout,
    verts: &[[[f32; 4]; 3]],
    l: usize,
    t_max: S::F,
) -> Option<(usize, usize, PairTested<S>)> {
    let (i, j) = layout.group.pair(l)?;
    let y = test_pair::<S>(r, &verts[i], &verts[j], t_max);
    y.both.none().then_some((i, j, y))
}

/// max(|a|, |b|, |c|), or where `sel` holds max(|a|, |c|, |d|): a coordinate's
/// largest magnitude over the triangle a lane is inside.
#[inline(always)]
fn max_of<S: Simd>(sel: S::M, a: S::F, b: S::F, c: S::F, d: S::F) -> S::F {
    a.abs().max(c.abs()).max(S::F::select(sel, d, b).abs())
}

/// `shape::delta_t_det` for lanes, with the same arithmetic.
#[inline(always)]
fn delta_t_det<S: Simd>(max_x: S::F, max_y: S::F, max_z: S::F, max_e: S::F) -> S::F {
    let (g2, g3, g5) = (
        S::F::splat(gamma(2)),
        S::F::splat(gamma(3)),
        S::F::splat(gamma(5)),
    );
    let delta_z = g3 * max_z;
    let delta_x = g5 * (max_x + max_z);
    let delta_y = g5 * (max_y + max_z);
    let delta_e = S::F::splat(2.0) * (g2 * max_x * max_y + delta_y * max_x + delta_x * max_y);
    S::F::splat(3.0) * (g3 * max_e * max_z + delta_e * max_z + delta_z * max_e)
}

/// Lane `l` of a pack's triangles.
#[inline(always)]
fn triangle(pack: &TriPack, l: usize) -> [Vec3; 3] {
    // (No closures in the lane code: they would not inherit the caller's
    // target features.)
    let v = &pack.v;
    [
        Vec3::new(
            v[0][0].as_array()[l],
            v[0][1].as_array()[l],
            v[0][2].as_array()[l],
        ),
        Vec3::new(
            v[1][0].as_array()[l],
            v[1][1].as_array()[l],
            v[1][2].as_array()[l],
        ),
        Vec3::new(
            v[2][0].as_array()[l],
            v[2][1].as_array()[l],
            v[2][2].as_array()[l],
        ),
    ]
}

/// The lanes' scalar rays (for the rare test decided in f64).
#[inline(always)]
fn lane_ray<S: Simd>(o: V3<S::F>, d: V3<S::F>, l: usize, t_max: f32) -> Ray {
    Ray {
        o: Vec3::new(o.x.lane(l), o.y.lane(l), o.z.lane(l)),
        d: Vec3::new(d.x.lane(l), d.y.lane(l), d.z.lane(l)),
        t_max,
    }
}

/// What the closest-hit query found per lane.
pub(super) struct Hits<S: Simd> {
    pub hit: S::M,
    /// The hit's distance (∞ where there is none).
    pub t: S::F,
    /// The hit triangle's first word in the packs (see
    /// `Accel::pack_words`).
    pub word: S::U,
    pub b1: S::F,
    pub b2: S::F,
}

/// The closest hit of each lane in `active` along its ray (o, d, no end),
/// `Accel::intersect` of a flat list, lanes at once.
#[inline(always)]
pub(super) fn closest<S: Simd>(list: &FlatList, o: V3<S::F>, d: V3<S::F>, active: S::M) -> Hits<S> {
    let r = Sheared::<S>::new(list, o, d);
    let mut best_t = S::F::splat(f32::INFINITY);
    // The best hit's word in the packs (see `Accel::pack_words`).
    let mut word = S::U::splat(u32::MAX);
    // The best hit's edge functions: its barycentrics are v / det, w / det
    // (an edge hit's are stored with det = 1, exactly themselves).
    let (mut bv, mut bw, mut bdet) = (S::F::zero(), S::F::zero(), S::F::splat(1.0));
    for b in list.boxes {
        let h = boxes::closest::<S>(b, o, d, best_t);
        let hit = h.hit & active;
        best_t = S::F::select(hit, h.t, best_t);
        word = S::U::select(hit, h.word, word);
        // Barycentrics themselves: det 1.
        bv = S::F::select(hit, h.b1, bv);
        bw = S::F::select(hit, h.b2, bw);
        bdet = S::F::select(hit, S::F::splat(1.0), bdet);
    }
    for (k, ((pack, layout), verts)) in list
        .packs
        .iter()
        .zip(&list.layout)
        .zip(list.verts.chunks_exact(LANES))
        .enumerate()
    {
        let mut edges = [0u32; LANES];
        let mut any_edge = 0u32;
        let lanes = layout.group.lanes as usize;
        let mut l = 0;
        while l < lanes {
            if layout.boxed & (1 << l) != 0 {
                l += 1;
                continue;
            }
            let (x, at) = if let Some((i, j, y)) = pair_at(&r, *layout, verts, l, best_t) {
                edges[i] = (y.on_edge[0] & active).bits();
                edges[j] = (y.on_edge[1] & active).bits();
                let at = S::U::select(
                    y.second,
                    S::U::splat(word_of(k, j)),
                    S::U::splat(word_of(k, i)),
                );
                l += 2;
                (y.x, at)
            } else {
                let x = test::<S>(&r, &verts[l], best_t);
                edges[l] = (x.on_edge & active).bits();
                let at = S::U::splat(word_of(k, l));
                l += 1;
                (x, at)
            };
            let hit = x.hit & active;
            // Unconditional: a branch on `hit` would be mispredicted for a
            // third of the triangles (measured: 5-8% slower).
            best_t = S::F::select(hit, x.t_scaled / x.det, best_t);
            word = S::U::select(hit, at, word);
            bv = S::F::select(hit, x.v, bv);
            bw = S::F::select(hit, x.w, bw);
            bdet = S::F::select(hit, x.det, bdet);
        }
        for &e in &edges[..lanes] {
            any_edge |= e;
        }
        // Exactly on an edge in f32: the scalar test decides in f64, after
        // the pack's other hits, as `Accel::intersect` does.
        if any_edge != 0 {
            let mut lanes = [[0.0f32; 16]; 4];
            let mut at = [0u32; 16];
            for (v, out) in [best_t, bv, bw, bdet].into_iter().zip(lanes.iter_mut()) {
                v.store(out);
            }
            word.store(&mut at);
            let [t, v, w, det] = &mut lanes;
            let mut bits = any_edge;
            while bits != 0 {
                let lane = bits.trailing_zeros() as usize;
                bits &= bits - 1;
                let tr = TriRay::new(&lane_ray::<S>(o, d, lane, f32::INFINITY));
                for (l, &e) in edges.iter().enumerate() {
                    if e & (1 << lane) == 0 {
                        continue;
                    }
                    if let Some((th, b1, b2)) = tr.intersect(&triangle(pack, l), t[lane]) {
                        (t[lane], at[lane]) = (th, word_of(k, l));
                        (v[lane], w[lane], det[lane]) = (b1, b2, 1.0);
                    }
                }
            }
            best_t = S::F::load(t);
            bv = S::F::load(v);
            bw = S::F::load(w);
            bdet = S::F::load(det);
            word = S::U::load(&at);
        }
    }
    let hit = !word.eq(S::U::splat(u32::MAX));
    let (b1, b2) = (bv / bdet, bw / bdet);
    Hits {
        hit,
        t: best_t,
        word,
        b1,
        b2,
    }
}

/// Whether anything but each lane's primitive `skip` blocks its segment
/// from `o` to `o + d` (t in (0, 1)): `Accel::occluded` of a flat list,
/// lanes at once. Lanes outside `active` are reported unoccluded.
#[inline(always)]
pub(super) fn occluded<S: Simd>(
    list: &FlatList,
    o: V3<S::F>,
    d: V3<S::F>,
    skip: S::U,
    active: S::M,
) -> S::M {
    let r = Sheared::<S>::new(list, o, d);
    let seg = Segment::new(o, d);
    let one = S::F::splat(1.0);
    let mut blocked = S::M::splat(false);
    for b in list.boxes {
        blocked = blocked | (boxes::blocks::<S>(b, o, d, one, skip) & active);
    }
    for (k, ((pack, layout), verts)) in list
        .packs
        .iter()
        .zip(&list.layout)
        .zip(list.verts.chunks_exact(LANES))
        .enumerate()
    {
        let unblocked = active.and_not(blocked);
        if unblocked.none() {
            break;
        }
        let mut edges = [0u32; LANES];
        let mut any_edge = 0u32;
        let lanes = layout.group.lanes as usize;
        let mut l = 0;
        while l < lanes {
            if layout.boxed & (1 << l) != 0 {
                l += 1;
                continue;
            }
            // The lanes whose segment the group's slab does not clear (a
            // pair's two lanes share it).
            let open = match list.planes.get(k) {
                Some(p) => unblocked.and_not(p.clear_lanes::<S::F>(l, &seg)),
                None => unblocked,
            };
            if open.none() {
                l += if layout.group.pair(l).is_some() { 2 } else { 1 };
                continue;
            }
            if let Some((i, j, y)) = pair_at(&r, *layout, verts, l, one) {
                let other1 = !skip.eq(S::U::splat(pack.ids[i]));
                let other2 = !skip.eq(S::U::splat(pack.ids[j]));
                let keep = (y.second & other2) | (!y.second & other1);
                blocked = blocked | (y.x.hit & open & keep);
                edges[i] = (y.on_edge[0] & open & other1).bits();
                edges[j] = (y.on_edge[1] & open & other2).bits();
                l += 2;
            } else {
                let other = !skip.eq(S::U::splat(pack.ids[l]));
                let x = test::<S>(&r, &verts[l], one);
                blocked = blocked | (x.hit & open & other);
                edges[l] = (x.on_edge & open & other).bits();
                l += 1;
            }
        }
        for &e in &edges[..lanes] {
            any_edge |= e;
        }
        let mut bits = any_edge & !blocked.bits();
        let mut extra = 0u32;
        while bits != 0 {
            let lane = bits.trailing_zeros() as usize;
            bits &= bits - 1;
            let tr = TriRay::new(&lane_ray::<S>(o, d, lane, 1.0));
            let hit = edges.iter().enumerate().any(|(l, &e)| {
                e & (1 << lane) != 0 && tr.intersect(&triangle(pack, l), 1.0).is_some()
            });
            if hit {
                extra |= 1 << lane;
            }
        }
        blocked = blocked | S::M::from_bits(extra);
    }
    blocked
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::render::sampler::Pcg;
    use crate::render::simd::scalar::{Scalar, F1};

    /// The ray's bound is at least every triangle's own error bound, at
    /// every scale and far from the origin, for rays from inside the box
    /// and from far outside it: a hit it lets through without its
    /// triangle's bound is one that bound lets through too.
    #[test]
    fn the_rays_bound_is_above_every_triangles_own() {
        let mut rng = Pcg::new(11);
        let mut checked = 0;
        for (scale, offset) in [
            (1.0f32, 0.0f32),
            (1e-4, 0.0),
            (1e5, 0.0),
            (1.0, 1e5),
            (1e-3, -3e4),
        ] {
            let point = |rng: &mut Pcg, spread: f32| {
                Vec3::new(rng.next_f32(), rng.next_f32(), rng.next_f32()) * 2.0 * spread
                    - Vec3::splat(spread)
            };
            let tris: Vec<[Vec3; 3]> = (0..24)
                .map(|_| [0; 3].map(|_| point(&mut rng, scale) + Vec3::splat(offset)))
                .collect();
            let ids: Vec<u32> = (0..24).collect();
            let packs: Vec<TriPack> = tris
                .chunks(LANES)
                .zip(ids.chunks(LANES))
                .map(|(t, i)| TriPack::new(t, i))
                .collect();
            let list = FlatList::new(&packs, |_| 0, &[], &[]);
            for i in 0..2000 {
                // From inside the box, from a vertex, and from far away.
                let o = match i % 3 {
                    0 => point(&mut rng, scale) + Vec3::splat(offset),
                    1 => tris[i % tris.len()][i % 3],
                    _ => point(&mut rng, 50.0 * scale) + Vec3::splat(offset),
                };
                let d = point(&mut rng, 1.0).normalize_or(Vec3::X);
                let v = |a: Vec3| V3::new(F1(a.x), F1(a.y), F1(a.z));
                let r = Sheared::<Scalar>::new(&list, v(o), v(d));
                for tri in list.verts.iter() {
                    let ([(ax, ay, az), (bx, by, bz), (cx, cy, cz)], [u, v, w]) = sheared(&r, tri);
                    let m = |a: F1, b: F1, c: F1| a.abs().max(b.abs()).max(c.abs());
                    let own = delta_t_det::<Scalar>(
                        m(ax, bx, cx),
                        m(ay, by, cy),
                        m(az, bz, cz),
                        m(u, v, w),
                    );
                    assert!(
                        r.bound.0 >= own.0,
                        "bound {} below {} (scale {scale}, offset {offset})",
                        r.bound.0,
                        own.0
                    );
                    checked += 1;
                }
            }
        }
        assert_eq!(checked, 5 * 2000 * 24);
    }
}
