//! The acceleration structure, with closest-hit and shadow (any-hit)
//! queries over every primitive — triangles and the analytic spheres and
//! disks — in one eight-wide BVH (`bvh`): eight child boxes per node and
//! leaves of one or two packs of eight triangles (`pack`), each tested
//! against a ray in one AVX2 pass. A scene of a few dozen triangles (a
//! Cornell box) gets no tree, only its packs, all tested; a larger scene's
//! largest triangles (a room's walls) are such a flat list before its tree.
//!
//! Every triangle test is the watertight one of Woop, Benthin and Wald
//! (2013), lane by lane the arithmetic of [`TriRay::intersect`], so no ray
//! slips through a shared edge or vertex. A cube whose twelve triangles are
//! all in the flat list is tested as one box instead (`boxes`): the flat
//! list puts cubes' triangles last, in packs of their own, so that a query
//! skips those packs whole. A shadow segment that stays on one side of a
//! flat triangle's or pair's plane skips its test (`planes`).

pub mod boxes;
mod bvh;
mod pack;
pub mod planes;
mod sah;

use boxes::in_cube;
pub use boxes::{BoxPrims, FlatBox};
pub use bvh::WIDTH;
pub use pack::{Pairs, TriPack, LANES};
pub use planes::PlanePack;

use super::geometry::Ray;
use super::shape::{Disk, Sphere, TriRay};
use super::simd::avx2::F8;
use super::simd::V3;
use bvh::{BlockTest, BuildPrim, Bvh, Leaf, LeafTest};
use glam::{Vec3, Vec3A};
use obvhs::aabb::Aabb;
use rayon::prelude::*;
use std::sync::atomic::{AtomicU32, Ordering};

/// One primitive as the scene builder hands it over.
#[derive(Clone, Copy, Debug)]
pub enum Prim {
    /// A triangle's vertices and its global triangle id.
    Tri { p: [Vec3; 3], tri: u32 },
    /// Index into the sphere list.
    Sphere(u32),
    /// Index into the disk list.
    Disk(u32),
}

/// What a primitive is, without its vertices (which live in the tree's
/// leaves): what a hit refers to.
#[derive(Clone, Copy, Debug)]
pub enum PrimRef {
    Tri { p: [Vec3; 3], tri: u32 },
    Sphere(u32),
    Disk(u32),
}

/// What a closest-hit query found.
#[derive(Clone, Copy, Debug)]
pub struct Hit {
    pub t: f32,
    /// The primitive: its index in the list the accel was built from.
    pub prim: u32,
    /// Barycentrics of the triangle's second and third vertex.
    pub b1: f32,
    pub b2: f32,
    /// Where a triangle is in the packs: its first coordinate's word (see
    /// [`Accel::pack_words`]); u32::MAX for an analytic primitive.
    pub word: u32,
}

/// Where each primitive is: a triangle's pack lane (pack · 8 + lane) and its
/// triangle id, or an analytic primitive.
#[derive(Clone, Copy, Debug)]
enum Slot {
    Tri { lane: u32, tri: u32 },
    Sphere(u32),
    Disk(u32),
}

pub struct Accel {
    bvh: Option<Bvh>,
    slots: Vec<Slot>,
    pub spheres: Vec<Sphere>,
    pub disks: Vec<Disk>,
    /// The flat list's boxes, tested before its packs, and per flat pack
    /// the lanes that are their triangles (left out of the pack's tests).
    boxes: Vec<FlatBox>,
    boxed: Vec<u8>,
    /// Per flat pack, the slabs of its groups, which clear shadow segments
    /// that stay on one side of them (see `planes`).
    planes: Vec<PlanePack>,
}

impl Accel {
    /// Builds the BVH over `prims` (spheres and disks referenced by index).
    pub fn build(prims: Vec<Prim>, spheres: Vec<Sphere>, disks: Vec<Disk>) -> Self {
        Self::build_with_boxes(prims, spheres, disks, &[])
    }

    /// [`Accel::build`], with the cubes among the triangles: those whose
    /// twelve triangles all land in the flat list are tested as boxes.
    pub fn build_with_boxes(
        prims: Vec<Prim>,
        spheres: Vec<Sphere>,
        disks: Vec<Disk>,
        cubes: &[BoxPrims],
    ) -> Self {
        let mut slots: Vec<Slot> = prims
            .par_iter()
            .map(|p| match *p {
                Prim::Tri { tri, .. } => Slot::Tri { lane: 0, tri },
                Prim::Sphere(i) => Slot::Sphere(i),
                Prim::Disk(i) => Slot::Disk(i),
            })
            .collect();
        if prims.is_empty() {
            return Accel {
                bvh: None,
                slots,
                spheres,
                disks,
                boxes: Vec::new(),
                boxed: Vec::new(),
                planes: Vec::new(),
            };
        }
        // In parallel: a million of them are 70 MB of fresh memory.
        let build: Vec<BuildPrim> = prims
            .par_iter()
            .map(|p| BuildPrim {
                aabb: padded(prim_aabb(p, &spheres, &disks)),
                tri: match p {
                    Prim::Tri { p, .. } => Some(*p),
                    _ => None,
                },
            })
            .collect();
        drop(prims);
        // A cube's triangles in packs of their own, which its box stands
        // in for if all twelve land in the flat list.
        let bvh = Bvh::build(build, |i| cubes.iter().any(|c| in_cube(c.first, i)));
        // Each triangle's lane, on every thread: a triangle is in one pack
        // (a pack of fewer repeats its last, whose last lane is kept, as a
        // walk through the packs in order would keep it).
        let lanes: Vec<AtomicU32> = (0..slots.len())
            .into_par_iter()
            .map(|_| AtomicU32::new(0))
            .collect();
        bvh.packs.par_iter().enumerate().for_each(|(pack, p)| {
            for (l, &id) in p.ids.iter().enumerate() {
                lanes[id as usize].store((pack * LANES + l) as u32, Ordering::Relaxed);
            }
        });
        slots.par_iter_mut().zip(&lanes).for_each(|(slot, l)| {
            if let Slot::Tri { lane, .. } = slot {
                *lane = l.load(Ordering::Relaxed);
            }
        });
        let (boxes, boxed) = flat_boxes(&bvh, &slots, cubes);
        let planes = bvh.packs[..bvh.flat_len()]
            .iter()
            .enumerate()
            .map(|(k, pack)| {
                let boxed = boxed.get(k).copied().unwrap_or(0);
                PlanePack::new(pack, pack.pairs(boxed))
            })
            .collect();
        Accel {
            bvh: Some(bvh),
            slots,
            spheres,
            disks,
            boxes,
            boxed,
            planes,
        }
    }

    /// The flat list's boxes (see `boxes`), which its queries test before
    /// its packs.
    pub fn flat_boxes(&self) -> &[FlatBox] {
        &self.boxes
    }

    /// The slabs of the flat packs' groups (see `planes`), pack by pack.
    pub fn flat_planes(&self) -> &[PlanePack] {
        &self.planes
    }

    /// The lanes of flat pack `pack` that belong to a box (bit per lane):
    /// its queries leave them out.
    #[inline(always)]
    pub fn boxed_lanes(&self, pack: usize) -> u8 {
        self.boxed.get(pack).copied().unwrap_or(0)
    }

    /// What primitive `prim` (an index into the list the accel was built
    /// from) is, with a triangle's vertices.
    #[inline]
    pub fn prim(&self, prim: u32) -> PrimRef {
        match self.slots[prim as usize] {
            Slot::Tri { lane, tri } => {
                let bvh = self.bvh.as_ref().expect("a triangle means a tree");
                let l = lane as usize;
                PrimRef::Tri {
                    p: bvh.packs[l / LANES].triangle(l % LANES),
                    tri,
                }
            }
            Slot::Sphere(i) => PrimRef::Sphere(i),
            Slot::Disk(i) => PrimRef::Disk(i),
        }
    }

    /// The packs as one slice of words (f32), which lanes of paths read
    /// their hits' vertices and primitives from by gathers: from the word
    /// `w` of a triangle's first coordinate ([`Hit::word`]), coordinate
    /// `axis` of vertex `v` is `LANES` · (3·v + axis) words further, and its
    /// primitive id (u32 bits) `LANES` · 9 words further.
    pub fn pack_words(&self) -> &[f32] {
        const _: () = assert!(std::mem::size_of::<pack::TriPack>() == 4 * PACK_WORDS);
        let packs: &[pack::TriPack] = self.bvh.as_ref().map_or(&[], |b| &b.packs);
        // SAFETY: a TriPack is nine f32x8 and eight u32, 320 bytes without
        // padding (checked above), so its memory is 80 initialized words,
        // read here as f32.
        unsafe {
            std::slice::from_raw_parts(packs.as_ptr() as *const f32, packs.len() * PACK_WORDS)
        }
    }

    /// The packs of the flat list, which every ray tests first, in order
    /// (a small scene's every triangle, a larger one's largest: see `bvh`);
    /// None when that list has analytic primitives too (a small scene with
    /// spheres or disks).
    pub fn flat_packs(&self) -> Option<&[TriPack]> {
        let Some(bvh) = self.bvh.as_ref() else {
            return Some(&[]);
        };
        (bvh.has_tree() || bvh.analytic.is_empty()).then_some(&bvh.packs[..bvh.flat_len()])
    }

    /// The box (min, max) around everything past the flat list, if there is
    /// a tree: a ray that does not enter it before its end need not search
    /// the tree.
    pub fn tree_bounds(&self) -> Option<([f32; 3], [f32; 3])> {
        self.bvh.as_ref()?.tree_bounds()
    }

    /// Whether any primitive is analytic (a sphere or a disk).
    pub fn has_analytic(&self) -> bool {
        self.slots.iter().any(|s| !matches!(s, Slot::Tri { .. }))
    }

    /// The triangle id of primitive `prim`, if it is a triangle: from its
    /// slot alone, without reading its vertices (a read far away in the
    /// packs for each of a million triangles, when all of them are asked).
    #[inline]
    pub fn tri_id(&self, prim: u32) -> Option<u32> {
        match self.slots[prim as usize] {
            Slot::Tri { tri, .. } => Some(tri),
            _ => None,
        }
    }

    /// Every primitive, in the order the accel was built from.
    pub fn prims(&self) -> impl Iterator<Item = PrimRef> + '_ {
        (0..self.slots.len() as u32).map(|i| self.prim(i))
    }

    /// The number of primitives.
    pub fn len(&self) -> usize {
        self.slots.len()
    }

    pub fn is_empty(&self) -> bool {
        self.slots.is_empty()
    }

    /// The closest hit along the ray, if any.
    #[inline]
    pub fn intersect(&self, ray: &Ray) -> Option<Hit> {
        self.closest(ray, true, Unseen)
    }

    /// [`Accel::intersect`], adding to `visits` what it tested: the rays
    /// bench's measure of the tree.
    pub fn intersect_counted(&self, ray: &Ray, visits: &mut Visits) -> Option<Hit> {
        self.closest(ray, true, visits)
    }

    /// [`Accel::intersect`] in the tree alone, past the flat list (see
    /// [`Accel::flat_packs`]): for lanes of rays that tested the flat list
    /// themselves, with `ray.t_max` the hit they found there. Together the
    /// two find exactly what `intersect` finds.
    #[inline]
    pub fn intersect_tree(&self, ray: &Ray) -> Option<Hit> {
        self.closest(ray, false, Unseen)
    }

    /// The closest hit, in the flat list and the tree or (`flat` false) in
    /// the tree alone.
    #[inline(always)]
    fn closest(&self, ray: &Ray, flat: bool, visits: impl Visit) -> Option<Hit> {
        let bvh = self.bvh.as_ref()?;
        let tr = TriRay::new(ray);
        let mut best = Hit {
            t: ray.t_max,
            prim: u32::MAX,
            b1: 0.0,
            b2: 0.0,
            word: u32::MAX,
        };
        if flat {
            for b in &self.boxes {
                let h = boxes::closest_one(b, ray.o, ray.d, best.t);
                if h.hit.0 {
                    best = Hit {
                        t: h.t.0,
                        prim: b.first + h.k.0,
                        b1: h.b1.0,
                        b2: h.b2.0,
                        word: h.word.0,
                    };
                }
            }
        }
        let ray = &Ray {
            t_max: best.t,
            ..*ray
        };
        let mut leaf = Closest {
            accel: self,
            bvh,
            tr: &tr,
            ray,
            best: &mut best,
            visits,
        };
        if flat {
            bvh.closest(ray, &mut leaf);
        } else {
            bvh.closest_in_tree(ray, ray.t_max, &mut leaf);
        }
        (best.prim != u32::MAX).then_some(best)
    }

    /// Tests one leaf for hits nearer than `t_max` and `best`, recording
    /// the nearest in `best`; returns its distance if it found one.
    #[inline(always)]
    fn closest_in_leaf(
        &self,
        bvh: &Bvh,
        tr: &TriRay,
        ray: &Ray,
        leaf: Leaf,
        t_max: f32,
        best: &mut Hit,
    ) -> Option<f32> {
        match leaf {
            Leaf::Packs(first, count) => {
                let mut found = None;
                for pack in first..first + count {
                    let boxed = self.boxed_lanes(pack) as u32;
                    if boxed == (1 << LANES) - 1 {
                        continue;
                    }
                    let t_max = found.unwrap_or(t_max);
                    let mut lanes = bvh.packs[pack].test(tr, t_max);
                    (lanes.hits, lanes.on_edge) = (lanes.hits & !boxed, lanes.on_edge & !boxed);
                    let ids = &bvh.packs[pack].ids;
                    let mut hits = lanes.hits;
                    while hits != 0 {
                        let l = hits.trailing_zeros() as usize;
                        hits &= hits - 1;
                        if lanes.t[l] < best.t {
                            *best = Hit {
                                t: lanes.t[l],
                                prim: ids[l],
                                b1: lanes.b1[l],
                                b2: lanes.b2[l],
                                word: word_of(pack, l),
                            };
                            found = Some(best.t);
                        }
                    }
                    // Exactly on an edge in f32: the scalar test decides in f64.
                    let mut edge = lanes.on_edge;
                    while edge != 0 {
                        let l = edge.trailing_zeros() as usize;
                        edge &= edge - 1;
                        let p = bvh.packs[pack].triangle(l);
                        if let Some((t, b1, b2)) = tr.intersect(&p, best.t) {
                            *best = Hit {
                                t,
                                prim: ids[l],
                                b1,
                                b2,
                                word: word_of(pack, l),
                            };
                            found = Some(t);
                        }
                    }
                }
                found
            }
            Leaf::Analytic(i) => {
                let prim = bvh.analytic[i];
                let t = self.analytic(prim, ray, t_max)?;
                *best = Hit {
                    t,
                    prim,
                    b1: 0.0,
                    b2: 0.0,
                    word: u32::MAX,
                };
                Some(t)
            }
        }
    }

    /// Whether anything but primitive `skip` (an index into the list the
    /// accel was built from) blocks the ray before `ray.t_max`.
    ///
    /// A shadow ray aimed at a point on an emitter skips that emitter's
    /// primitive: the segment meets it only at its end (it is convex, and
    /// the point faces the ray), and testing it anyway lets the rounding of
    /// the hit's t near the segment's end report the light as its own
    /// occluder — most for spheres far from the point, whose t loses digits
    /// to cancellation.
    #[inline]
    pub fn occluded(&self, ray: &Ray, skip: Option<u32>) -> bool {
        self.any(ray, skip, Unseen)
    }

    /// [`Accel::occluded`], adding to `visits` what it tested (see
    /// [`Accel::intersect_counted`]).
    pub fn occluded_counted(&self, ray: &Ray, skip: Option<u32>, visits: &mut Visits) -> bool {
        self.any(ray, skip, visits)
    }

    #[inline(always)]
    fn any(&self, ray: &Ray, skip: Option<u32>, visits: impl Visit) -> bool {
        let Some(bvh) = self.bvh.as_ref() else {
            return false;
        };
        let skip_id = skip.unwrap_or(u32::MAX);
        if self
            .boxes
            .iter()
            .any(|b| boxes::blocks_one(b, ray.o, ray.d, ray.t_max, skip_id))
        {
            return true;
        }
        // A segment's ends, for the flat list's slabs (a ray without an end
        // is cleared of none), if there are any.
        let seg = (ray.t_max.is_finite() && !self.planes.is_empty())
            .then(|| planes::Segment::<F8>::new(V3::splat(ray.o), V3::splat(ray.d * ray.t_max)));
        bvh.any(ray, Blocks::new(self, bvh, ray, skip, seg.as_ref(), visits))
    }

    /// [`Accel::occluded`] by the tree alone, past the flat list (see
    /// [`Accel::intersect_tree`]).
    #[inline]
    pub fn occluded_tree(&self, ray: &Ray, skip: Option<u32>) -> bool {
        let Some(bvh) = self.bvh.as_ref() else {
            return false;
        };
        bvh.any_in_tree(ray, Blocks::new(self, bvh, ray, skip, None, Unseen))
    }

    /// Whether something in `leaf` but `skip` blocks the ray, whose ends
    /// are `seg` if it has an end.
    #[inline(always)]
    fn blocks(
        &self,
        bvh: &Bvh,
        tr: &TriRay,
        ray: &Ray,
        leaf: Leaf,
        skip: Option<u32>,
        seg: Option<&planes::Segment<F8>>,
    ) -> bool {
        match leaf {
            // A loop, not `any`: its closure would be left out of line.
            Leaf::Packs(first, count) => {
                for pack in first..first + count {
                    if self.pack_blocks(bvh, tr, ray, pack, skip, seg) {
                        return true;
                    }
                }
                false
            }
            Leaf::Analytic(i) => {
                let prim = bvh.analytic[i];
                skip != Some(prim) && self.analytic(prim, ray, ray.t_max).is_some()
            }
        }
    }

    /// [`Accel::blocks`] for one pack.
    #[inline(always)]
    fn pack_blocks(
        &self,
        bvh: &Bvh,
        tr: &TriRay,
        ray: &Ray,
        pack: usize,
        skip: Option<u32>,
        seg: Option<&planes::Segment<F8>>,
    ) -> bool {
        // Lanes left out: a box's, and those a slab clears.
        let mut out = self.boxed_lanes(pack) as u32;
        if let (Some(seg), Some(planes)) = (seg, self.planes.get(pack)) {
            out |= planes.clear8(seg);
        }
        if out == (1 << LANES) - 1 {
            return false;
        }
        let mut lanes = bvh.packs[pack].test(tr, ray.t_max);
        (lanes.hits, lanes.on_edge) = (lanes.hits & !out, lanes.on_edge & !out);
        let ids = &bvh.packs[pack].ids;
        // The skipped primitive may fill several lanes (a pack
        // repeats its last triangle); only hits are checked for it.
        let keep = |mut bits: u32| {
            let mut out = bits;
            while bits != 0 {
                let l = bits.trailing_zeros() as usize;
                bits &= bits - 1;
                if skip == Some(ids[l]) {
                    out &= !(1 << l);
                }
            }
            out
        };
        if lanes.hits != 0 && keep(lanes.hits) != 0 {
            return true;
        }
        let mut edge = keep(lanes.on_edge);
        while edge != 0 {
            let l = edge.trailing_zeros() as usize;
            edge &= edge - 1;
            if tr
                .intersect(&bvh.packs[pack].triangle(l), ray.t_max)
                .is_some()
            {
                return true;
            }
        }
        false
    }

    #[inline]
    fn analytic(&self, prim: u32, ray: &Ray, t_max: f32) -> Option<f32> {
        let r = Ray { t_max, ..*ray };
        match self.slots[prim as usize] {
            Slot::Sphere(i) => self.spheres[i as usize].intersect(&r),
            Slot::Disk(i) => self.disks[i as usize].intersect(&r),
            Slot::Tri { .. } => None,
        }
    }

    /// Bytes held by the tree and the primitive table.
    pub fn memory_bytes(&self) -> usize {
        self.bvh.as_ref().map_or(0, Bvh::memory_bytes)
            + self.slots.len() * std::mem::size_of::<Slot>()
    }

    /// What the tree looks like: node and leaf counts, and its expected cost
    /// per random ray by the surface area heuristic.
    pub fn stats(&self) -> AccelStats {
        match &self.bvh {
            None => AccelStats::default(),
            Some(b) => AccelStats {
                nodes: b.nodes().len(),
                packs: b.packs.len(),
                flat_packs: b.flat_len(),
                sah_cost: b.sah_cost(),
            },
        }
    }
}

/// A description of the tree (see [`Accel::stats`]).
#[derive(Clone, Copy, Debug, Default)]
pub struct AccelStats {
    pub nodes: usize,
    /// Triangle packs, the flat list's among them.
    pub packs: usize,
    /// The packs every ray tests first (see [`Accel::flat_packs`]).
    pub flat_packs: usize,
    /// The expected number of tests of a ray that crosses the scene's box
    /// at random: every flat pack, then Σ over the tree's nodes and leaves
    /// of their area over the box's.
    pub sah_cost: f64,
}

/// The boxes of `cubes` whose twelve triangles are all in the flat list,
/// and per flat pack the lanes holding their triangles (a pack of fewer
/// than eight repeats its last in the spare lanes: those too).
fn flat_boxes(bvh: &Bvh, slots: &[Slot], cubes: &[BoxPrims]) -> (Vec<FlatBox>, Vec<u8>) {
    let flat = bvh.flat_len();
    let boxes: Vec<FlatBox> = cubes
        .iter()
        .filter_map(|c| {
            let mut lanes = [0u32; 12];
            for (k, lane) in lanes.iter_mut().enumerate() {
                match slots.get(c.first as usize + k)? {
                    Slot::Tri { lane: l, .. } if (*l as usize) < flat * LANES => *lane = *l,
                    _ => return None,
                }
            }
            FlatBox::new(c, lanes)
        })
        .collect();
    if boxes.is_empty() {
        return (boxes, Vec::new());
    }
    let mut boxed = vec![0u8; flat];
    for (pack, mask) in boxed.iter_mut().enumerate() {
        for (l, &id) in bvh.packs[pack].ids.iter().enumerate() {
            if boxes.iter().any(|b| in_cube(b.first, id)) {
                *mask |= 1 << l;
            }
        }
    }
    (boxes, boxed)
}

/// What a query tells of its walk: nothing for a render's queries
/// ([`Unseen`], which compiles to nothing), or counts of what it tested
/// ([`Visits`]), the measure of a tree's quality that does not depend on
/// the machine's speed.
trait Visit {
    fn node(&mut self);
    fn leaf(&mut self, accel: &Accel, leaf: Leaf);
}

/// No counts.
struct Unseen;

impl Visit for Unseen {
    #[inline(always)]
    fn node(&mut self) {}
    #[inline(always)]
    fn leaf(&mut self, _: &Accel, _: Leaf) {}
}

/// Counts of what queries tested in the tree and the flat list, summed
/// over queries (see [`Accel::intersect_counted`]); the cubes' boxes,
/// which a query tests before them, are not counted.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Visits {
    /// Nodes (eight boxes each).
    pub nodes: u64,
    /// Leaves: one or two packs, or an analytic primitive; a pack of the
    /// flat list counts as a leaf of one, unless it holds only cubes'
    /// triangles (tested as boxes, not counted).
    pub leaves: u64,
    /// Packs among those leaves (eight triangles each).
    pub packs: u64,
}

impl Visit for &mut Visits {
    #[inline(always)]
    fn node(&mut self) {
        self.nodes += 1;
    }

    #[inline(always)]
    fn leaf(&mut self, accel: &Accel, leaf: Leaf) {
        let (tested, packs) = match leaf {
            Leaf::Packs(first, n) => {
                let packs = (first..first + n)
                    .filter(|&p| accel.boxed_lanes(p) as u32 != (1 << LANES) - 1)
                    .count() as u64;
                (packs > 0, packs)
            }
            Leaf::Analytic(_) => (true, 0),
        };
        self.leaves += tested as u64;
        self.packs += packs;
    }
}

/// [`Accel::closest_in_leaf`] as the closest-hit search's leaf test.
struct Closest<'a, V> {
    accel: &'a Accel,
    bvh: &'a Bvh,
    tr: &'a TriRay,
    ray: &'a Ray,
    best: &'a mut Hit,
    visits: V,
}

impl<V: Visit> LeafTest for Closest<'_, V> {
    #[inline(always)]
    fn closest(&mut self, leaf: Leaf, t_max: f32) -> Option<f32> {
        self.visits.leaf(self.accel, leaf);
        self.accel
            .closest_in_leaf(self.bvh, self.tr, self.ray, leaf, t_max, self.best)
    }

    #[inline(always)]
    fn node(&mut self) {
        self.visits.node();
    }
}

/// [`Accel::blocks`] as the any-hit search's leaf test.
struct Blocks<'a, V> {
    accel: &'a Accel,
    bvh: &'a Bvh,
    tr: TriRay,
    ray: &'a Ray,
    skip: Option<u32>,
    seg: Option<&'a planes::Segment<F8>>,
    visits: V,
}

impl<'a, V> Blocks<'a, V> {
    #[inline(always)]
    fn new(
        accel: &'a Accel,
        bvh: &'a Bvh,
        ray: &'a Ray,
        skip: Option<u32>,
        seg: Option<&'a planes::Segment<F8>>,
        visits: V,
    ) -> Self {
        Blocks {
            accel,
            bvh,
            tr: TriRay::new(ray),
            ray,
            skip,
            seg,
            visits,
        }
    }
}

impl<V: Visit> BlockTest for Blocks<'_, V> {
    #[inline(always)]
    fn blocks(&mut self, leaf: Leaf) -> bool {
        self.visits.leaf(self.accel, leaf);
        self.accel
            .blocks(self.bvh, &self.tr, self.ray, leaf, self.skip, self.seg)
    }

    #[inline(always)]
    fn node(&mut self) {
        self.visits.node();
    }
}

/// Words (f32 or u32) in a pack: nine coordinates and the id, a lane each.
pub const PACK_WORDS: usize = 10 * LANES;

/// The word of the first coordinate of lane `l` of pack `pack` (see
/// [`Accel::pack_words`]).
#[inline(always)]
pub fn word_of(pack: usize, l: usize) -> u32 {
    (pack * PACK_WORDS + l) as u32
}

/// The box grown by a few ulps of its coordinates: the slab test is not
/// conservative, and a ray through a shared edge or vertex must not be culled
/// by the rounding of a box exactly through it.
fn padded(b: Aabb) -> Aabb {
    let m = b.min.abs().max(b.max.abs()).max_element();
    let pad = Vec3A::splat(m * 1e-6 + f32::MIN_POSITIVE);
    Aabb::new(b.min - pad, b.max + pad)
}

fn prim_aabb(p: &Prim, spheres: &[Sphere], disks: &[Disk]) -> Aabb {
    match p {
        Prim::Tri { p, .. } => {
            let mut b = Aabb::from_point(p[0].into());
            b.extend(p[1].into());
            b.extend(p[2].into());
            b
        }
        Prim::Sphere(i) => {
            let s = &spheres[*i as usize];
            let r = Vec3A::splat(s.radius);
            Aabb::new(Vec3A::from(s.center) - r, Vec3A::from(s.center) + r)
        }
        Prim::Disk(i) => {
            let d = &disks[*i as usize];
            let m = d.to_world.matrix3;
            // Half-extent of an ellipse along each axis: |row of [X Y]|.
            let ext = Vec3A::new(
                Vec3::new(m.x_axis.x, m.y_axis.x, 0.0).length(),
                Vec3::new(m.x_axis.y, m.y_axis.y, 0.0).length(),
                Vec3::new(m.x_axis.z, m.y_axis.z, 0.0).length(),
            );
            let c = d.to_world.translation;
            Aabb::new(c - ext, c + ext)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::render::sampler::Pcg;

    fn v(rng: &mut Pcg, s: f32) -> Vec3 {
        Vec3::new(rng.next_f32(), rng.next_f32(), rng.next_f32()) * 2.0 * s - s
    }

    /// A soup of `n` triangles (small and large, so leaves of one and of two
    /// packs both occur) and `analytic` spheres and as many disks.
    fn soup(n: u32, analytic: u32) -> (Vec<Prim>, Vec<Sphere>, Vec<Disk>) {
        let mut rng = Pcg::new(7);
        let mut prims = Vec::new();
        for i in 0..n {
            let c = v(&mut rng, 4.0);
            let size = if i % 10 == 0 { 1.5 } else { 0.15 };
            let p = [c, c + v(&mut rng, size), c + v(&mut rng, size)];
            prims.push(Prim::Tri { p, tri: i });
        }
        let mut spheres = Vec::new();
        let mut disks = Vec::new();
        for i in 0..analytic {
            spheres.push(Sphere {
                center: v(&mut rng, 3.0),
                radius: 0.2 + 0.1 * i as f32,
                flip: false,
            });
            prims.push(Prim::Sphere(i));
            let m = glam::Affine3A::from_scale_rotation_translation(
                Vec3::splat(0.4),
                glam::Quat::from_rotation_x(i as f32),
                v(&mut rng, 3.0),
            );
            disks.push(Disk::new(m));
            prims.push(Prim::Disk(i));
        }
        (prims, spheres, disks)
    }

    /// The closest hit by testing every primitive.
    fn brute(
        prims: &[Prim],
        spheres: &[Sphere],
        disks: &[Disk],
        ray: &Ray,
        skip: Option<u32>,
    ) -> Option<(f32, u32)> {
        let tr = TriRay::new(ray);
        let mut best: Option<(f32, u32)> = None;
        for (id, p) in prims.iter().enumerate() {
            if skip == Some(id as u32) {
                continue;
            }
            let t_max = best.map_or(ray.t_max, |b| b.0);
            let t = match p {
                Prim::Tri { p, .. } => tr.intersect(p, t_max).map(|h| h.0),
                Prim::Sphere(i) => spheres[*i as usize].intersect(&Ray { t_max, ..*ray }),
                Prim::Disk(i) => disks[*i as usize].intersect(&Ray { t_max, ..*ray }),
            };
            if let Some(t) = t {
                best = Some((t, id as u32));
            }
        }
        best
    }

    #[test]
    fn counted_queries_find_what_the_others_find_and_count_the_walk() {
        let (prims, spheres, disks) = soup(3000, 6);
        let accel = Accel::build(prims, spheres, disks);
        let mut rng = Pcg::new(11);
        let (mut closest, mut shadow) = (Visits::default(), Visits::default());
        let mut hits = 0;
        for _ in 0..2000 {
            let ray = Ray::new(v(&mut rng, 5.0), v(&mut rng, 1.0));
            let before = closest;
            let got = accel.intersect_counted(&ray, &mut closest);
            let want = accel.intersect(&ray);
            assert_eq!(got.map(|h| (h.t, h.prim)), want.map(|h| (h.t, h.prim)));
            assert_eq!(
                accel.occluded_counted(&ray, None, &mut shadow),
                accel.occluded(&ray, None)
            );
            // Every query tests the root; a hit was found in a leaf.
            assert!(closest.nodes > before.nodes);
            if want.is_some() {
                hits += 1;
                assert!(closest.leaves > before.leaves);
            }
        }
        assert!(hits > 500, "{hits} hits");
        // A leaf holds at most two packs.
        for c in [closest, shadow] {
            assert!(c.packs > 0 && c.packs <= 2 * c.leaves, "{c:?}");
        }
    }

    #[test]
    fn the_tree_finds_what_testing_every_primitive_finds() {
        let (prims, spheres, disks) = soup(3000, 6);
        let accel = Accel::build(prims.clone(), spheres.clone(), disks.clone());
        let st = accel.stats();
        assert!(st.nodes > 1 && st.packs > 300, "{st:?}");
        agrees_with_brute_force(&accel, &prims, &spheres, &disks, 5000);
    }

    /// The collapse writes subtrees in parallel into ranges planned ahead:
    /// the tree must not depend on how many threads wrote it (an image is
    /// a function of its seed and settings alone).
    #[test]
    fn the_tree_is_the_same_on_any_number_of_threads() {
        let (prims, spheres, disks) = soup(30_000, 6);
        let on = |threads| {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            let accel =
                pool.install(|| Accel::build(prims.clone(), spheres.clone(), disks.clone()));
            let bvh = accel.bvh.as_ref().unwrap();
            assert!(
                bvh.nodes().len() > 500,
                "a tree deep enough to be written in parallel"
            );
            format!(
                "{:?} {:?} {:?} {:?}",
                bvh.nodes(),
                bvh.packs,
                bvh.analytic,
                accel.slots
            )
        };
        assert!(on(1) == on(3), "one thread and three built different trees");
    }

    #[test]
    fn the_flat_list_finds_what_testing_every_primitive_finds() {
        let (prims, spheres, disks) = soup(40, 2);
        let accel = Accel::build(prims.clone(), spheres.clone(), disks.clone());
        assert_eq!(accel.stats().nodes, 0, "a few dozen triangles get no tree");
        agrees_with_brute_force(&accel, &prims, &spheres, &disks, 150);
    }

    /// The soup inside a few triangles large enough for the flat list (a
    /// room's walls), given first, so the tree's primitive ids are not its
    /// own indices.
    fn walled_soup() -> (Vec<Prim>, Vec<Sphere>, Vec<Disk>) {
        let (soup, spheres, disks) = soup(3000, 6);
        let mut rng = Pcg::new(5);
        let mut prims: Vec<Prim> = (0..10)
            .map(|i| {
                let c = v(&mut rng, 4.0);
                let p = [c, c + v(&mut rng, 9.0), c + v(&mut rng, 9.0)];
                Prim::Tri { p, tri: 3000 + i }
            })
            .collect();
        prims.extend(soup);
        (prims, spheres, disks)
    }

    #[test]
    fn the_flat_list_and_the_tree_find_what_testing_every_primitive_finds() {
        let (prims, spheres, disks) = walled_soup();
        let accel = Accel::build(prims.clone(), spheres.clone(), disks.clone());
        let bvh = accel.bvh.as_ref().unwrap();
        assert!(bvh.has_tree(), "a tree");
        assert!(bvh.flat_len() >= 1, "the walls are a flat list");
        let flat: Vec<u32> = bvh.packs[..bvh.flat_len()]
            .iter()
            .flat_map(|p| p.ids)
            .collect();
        assert!(flat.iter().all(|&id| id < 10), "only walls: {flat:?}");
        agrees_with_brute_force(&accel, &prims, &spheres, &disks, 5000);
        gives_back_every_primitive(&accel, &prims);
    }

    fn agrees_with_brute_force(
        accel: &Accel,
        prims: &[Prim],
        spheres: &[Sphere],
        disks: &[Disk],
        min_hits: usize,
    ) {
        let mut rng = Pcg::new(9);
        let mut hits = 0;
        for i in 0..20_000 {
            let o = v(&mut rng, 5.0);
            let mut ray = Ray::new(o, v(&mut rng, 1.0));
            if i % 3 == 0 {
                ray.t_max = 2.0;
            }
            let want = brute(prims, spheres, disks, &ray, None);
            let got = accel.intersect(&ray).map(|h| (h.t, h.prim));
            assert_eq!(got, want, "ray {i}: {ray:?}");
            assert_eq!(accel.occluded(&ray, None), want.is_some(), "ray {i}");
            if let Some((_, prim)) = want {
                hits += 1;
                // Skipping the nearest primitive leaves whatever is behind it.
                let behind = brute(prims, spheres, disks, &ray, Some(prim));
                assert_eq!(
                    accel.occluded(&ray, Some(prim)),
                    behind.is_some(),
                    "ray {i}"
                );
            }
        }
        assert!(hits > min_hits, "the rays must hit often: {hits}");
    }

    #[test]
    fn a_hit_gives_back_its_primitive() {
        let (prims, spheres, disks) = soup(3000, 6);
        let accel = Accel::build(prims.clone(), spheres, disks);
        gives_back_every_primitive(&accel, &prims);
    }

    fn gives_back_every_primitive(accel: &Accel, prims: &[Prim]) {
        for (id, p) in prims.iter().enumerate() {
            match (p, accel.prim(id as u32)) {
                (Prim::Tri { p, tri }, PrimRef::Tri { p: q, tri: t }) => {
                    assert_eq!((*p, *tri), (q, t));
                }
                (Prim::Sphere(a), PrimRef::Sphere(b)) | (Prim::Disk(a), PrimRef::Disk(b)) => {
                    assert_eq!(*a, b);
                }
                (a, b) => panic!("primitive {id}: {a:?} came back as {b:?}"),
            }
        }
    }
}
