//! An eight-wide BVH: every node holds the boxes of up to eight children in
//! structure-of-arrays form, so one ray tests all eight with a few AVX2
//! instructions, and every leaf is one or two packs of up to eight
//! triangles tested the same way (or one analytic primitive). It is
//! collapsed from a binary tree in obvhs's form ([`Bvh2`]) built by the
//! binned SAH ([`super::sah`]), and replaces obvhs's traversal, which tests
//! children four at a time and primitives one at a time.
//!
//! The closest-hit search enters a node's children nearest first, ordered
//! without branches (`Stack::push_ordered`); the any-hit search does not
//! order them, since any blocker ends it.
//!
//! Triangles so large that many rays hit them (the walls of a room around
//! a detailed mesh) are kept out of the tree, in a flat list of packs that
//! every ray tests first (see [`flat_share`]): in the tree they would make
//! boxes around small geometry large, and a ray that hits one usually ends
//! there, so the tree is entered only by rays that reach its box before it.
//!
//! Collapse: every wide node's children are the cheapest cut of its binary
//! subtree into at most eight slots by the SAH cost the tree is measured
//! by ([`Bvh::sah_cost`]), found exactly by a bottom-up dynamic programme
//! over the binary tree (see [`Collapse::choose`]); a binary subtree of at
//! most two packs' worth of primitives may be a leaf, one slot for its
//! packs plus one per analytic primitive.

use super::pack::{TriPack, LANES};
use super::sah::Counts;
use crate::render::geometry::Ray;
use glam::Vec3;
use obvhs::aabb::Aabb;
use obvhs::bvh2::Bvh2;
use rayon::prelude::*;
use std::mem::MaybeUninit;
use wide::f32x8;

/// Children of a node.
pub const WIDTH: usize = 8;

/// An unused child slot.
const EMPTY: u32 = u32::MAX;
/// A leaf child: the rest is the index of its first pack (with [`TWO`], of
/// two consecutive packs), or with [`ANALYTIC`] an index into
/// [`Bvh::analytic`].
const LEAF: u32 = 1 << 31;
const ANALYTIC: u32 = 1 << 30;
const TWO: u32 = 1 << 29;
const INDEX: u32 = TWO - 1;

/// An inner child is named by where its node starts in [`Bvh::nodes`], in
/// units of `1 << NODE_SHIFT` bytes, rather than by its index: a shift
/// finds it, where an index took a multiply by the node's size (a node is
/// not a power of two bytes) and an add, three cycles more on the chain
/// from one node's arrival to the next's address that a ray waits on.
const NODE_SHIFT: u32 = 5;
const NODE_STEP: usize = std::mem::size_of::<Node>() >> NODE_SHIFT;
const _: () = assert!(std::mem::size_of::<Node>().is_multiple_of(1 << NODE_SHIFT));

/// The child slot value of the node at `index`.
fn node_ref(index: usize) -> u32 {
    index
        .checked_mul(NODE_STEP)
        .and_then(|r| u32::try_from(r).ok())
        .filter(|r| r & LEAF == 0)
        .expect("the tree's nodes fit its child references")
}

/// Whether child slot value `child` is a leaf of two packs.
#[inline(always)]
fn two_packs(child: u32) -> bool {
    child & (LEAF | ANALYTIC | TWO) == LEAF | TWO
}

/// Triangles a leaf may hold: two packs. A subtree of nine to sixteen is
/// cheaper as two packs tested one after the other than as a node of two
/// packs (a node test, then a pack test for each child box entered, which
/// together are nearly always more than half the parent's), and it takes a
/// level of memory latency off the path.
const LEAF_MAX: usize = 2 * LANES;

/// A leaf the traversal reached.
#[derive(Clone, Copy, Debug)]
pub enum Leaf {
    /// One or two consecutive packs of triangles: the first's index into
    /// [`Bvh::packs`], and how many.
    Packs(usize, usize),
    /// An analytic primitive, by index into [`Bvh::analytic`].
    Analytic(usize),
}

/// What a search asks of each leaf it reaches: a test for hits nearer
/// than `t_max`, which records the nearest itself and returns its distance
/// if it found one. A trait rather than a closure: an implementation whose
/// method is `#[inline(always)]` is compiled into the search loop, where a
/// closure called from both the flat list's loop and the tree's was left
/// out of line (a call, and the spills around it, for every leaf).
pub trait LeafTest {
    fn closest(&mut self, leaf: Leaf, t_max: f32) -> Option<f32>;
    /// Called for every node the search tests (for counts of a walk).
    #[inline(always)]
    fn node(&mut self) {}
}

/// What an any-hit search asks of each leaf it reaches: whether something
/// in it blocks the ray (within its extent). A trait for the same reason
/// as [`LeafTest`].
pub trait BlockTest {
    fn blocks(&mut self, leaf: Leaf) -> bool;
    /// Called for every node the search tests (for counts of a walk).
    #[inline(always)]
    fn node(&mut self) {}
}

impl Leaf {
    #[inline(always)]
    fn of(child: u32) -> Self {
        let i = (child & INDEX) as usize;
        if child & ANALYTIC == 0 {
            Leaf::Packs(i, 1 + (child & TWO != 0) as usize)
        } else {
            Leaf::Analytic(i)
        }
    }
}

/// Eight child boxes, `b[axis][0]` the minima and `b[axis][1]` the maxima,
/// one lane per child; an empty slot's box is inverted (min +∞, max −∞) so
/// no ray enters it.
#[derive(Clone, Copy, Debug)]
#[repr(C, align(32))]
pub struct Node {
    b: [[[f32; WIDTH]; 2]; 3],
    child: [u32; WIDTH],
}

impl Node {
    fn empty() -> Self {
        Node {
            b: [[[f32::INFINITY; WIDTH], [f32::NEG_INFINITY; WIDTH]]; 3],
            child: [EMPTY; WIDTH],
        }
    }

    fn set(&mut self, slot: usize, aabb: &Aabb, child: u32) {
        for (axis, planes) in self.b.iter_mut().enumerate() {
            planes[0][slot] = aabb.min[axis];
            planes[1][slot] = aabb.max[axis];
        }
        self.child[slot] = child;
    }

    /// The box of child `slot`: (min, max).
    fn bounds(&self, slot: usize) -> ([f32; 3], [f32; 3]) {
        (self.b.map(|p| p[0][slot]), self.b.map(|p| p[1][slot]))
    }
}

/// Half the surface area of a box.
fn half_area(lo: [f32; 3], hi: [f32; 3]) -> f64 {
    let e = [0, 1, 2].map(|a| (hi[a] - lo[a]).max(0.0) as f64);
    e[0] * e[1] + e[1] * e[2] + e[2] * e[0]
}

/// A ray's constants for the box tests.
#[derive(Clone, Copy)]
pub struct BoxRay {
    inv: [f32x8; 3],
    /// o·(1/d), so that a plane's t is one fused multiply-add.
    o_inv: [f32x8; 3],
    /// 1 where the direction is negative: the maxima are the near planes.
    near: [usize; 3],
}

impl BoxRay {
    #[inline(always)]
    pub fn new(ray: &Ray) -> Self {
        // A zero component would give 0·∞ = NaN at a box face through the
        // origin; a tiny one keeps every t finite or ±∞.
        let inv = ray.d.to_array().map(|d| {
            let d = if d.abs() < 1e-30 {
                1e-30f32.copysign(d)
            } else {
                d
            };
            1.0 / d
        });
        let o = ray.o.to_array();
        BoxRay {
            inv: inv.map(f32x8::splat),
            o_inv: [0, 1, 2].map(|k| f32x8::splat(o[k] * inv[k])),
            near: inv.map(|i| (i < 0.0) as usize),
        }
    }

    /// Entry distances of the eight children, and the lanes (all bits set)
    /// of those the ray enters within (0, t_max).
    #[inline(always)]
    fn test(&self, n: &Node, t_max: f32) -> (f32x8, f32x8) {
        let plane = |axis: usize, side: usize| {
            f32x8::from(n.b[axis][side]).mul_sub(self.inv[axis], self.o_inv[axis])
        };
        let [nx, ny, nz] = self.near;
        // No NaN can arise (the inverse direction is finite, the planes are
        // finite or ±∞), so max and min need not order NaNs: one
        // instruction each. The entry distance is never −0 (the last max
        // takes +0 over −0), so its bits order as its values do.
        let t0 = plane(0, nx)
            .fast_max(plane(1, ny))
            .fast_max(plane(2, nz).fast_max(f32x8::ZERO));
        let t1 = plane(0, 1 - nx)
            .fast_min(plane(1, 1 - ny))
            .fast_min(plane(2, 1 - nz).fast_min(f32x8::splat(t_max)));
        (t0, t0.simd_le(t1))
    }
}

/// Scenes with at most this many triangles and analytic primitives have no
/// tree: every pack and primitive is tested, in order. A few dozen triangles
/// (a Cornell box) fill a handful of packs whose boxes nearly every ray
/// enters anyway, so box tests and ordering would cost more than they cull.
/// A larger scene's flat list holds at most as many of its largest
/// triangles.
pub const FLAT_MAX_TRIANGLES: usize = 64;
pub const FLAT_MAX_ANALYTIC: usize = 4;

/// A triangle of a larger scene goes to the flat list when a ray crossing
/// the scene at random hits it with probability at least 1 / this: by the
/// surface area heuristic, its two sides' area over the surface area of the
/// scene's box. The walls of a room are hit by a tenth of the rays each, a
/// ceiling light of a fifth of the room's width by about one in a hundred.
const FLAT_SHARE: f64 = 256.0;

/// The tree.
pub struct Bvh {
    /// The first `flat` packs are the flat list, which every ray tests
    /// first, in order; then the tree (see the module doc). Without nodes
    /// (a small scene) the analytic primitives are tested after the packs,
    /// in order too.
    flat: usize,
    /// Private, so that only the build writes them: the traversal reads a
    /// node by the offset its parent holds (see [`NODE_SHIFT`]) unchecked.
    nodes: Vec<Node>,
    pub packs: Vec<TriPack>,
    /// The primitive id of each analytic leaf.
    pub analytic: Vec<u32>,
}

/// What the build needs to know of each primitive.
#[derive(Clone, Copy)]
pub struct BuildPrim {
    pub aabb: Aabb,
    /// The triangle's vertices, or None for an analytic primitive.
    pub tri: Option<[Vec3; 3]>,
}

impl obvhs::Boundable for BuildPrim {
    fn aabb(&self) -> Aabb {
        self.aabb
    }
}

impl Bvh {
    /// Builds the tree over `prims` (at least one), after the flat list of
    /// its largest triangles; or only the flat list when they are few. The
    /// list is taken to be reused: the tree's primitives are compacted in
    /// place rather than copied (a million of them are 70 MB). The flat
    /// list's triangles for which `apart` holds (a cube's, which its queries
    /// test as a box) fill packs of their own after the others, so that a
    /// query skips those packs whole.
    pub fn build(mut prims: Vec<BuildPrim>, apart: impl Fn(u32) -> bool) -> Self {
        // One pass over the list (on every thread: a million primitives are
        // 80 MB): the triangles, and the box around everything.
        let (tris, scene) = prims
            .par_iter()
            .fold(
                || (0, Aabb::empty()),
                |(n, b), p| (n + p.tri.is_some() as usize, b.union(&p.aabb)),
            )
            .reduce(|| (0, Aabb::empty()), |a, b| (a.0 + b.0, a.1.union(&b.1)));
        if tris <= FLAT_MAX_TRIANGLES && prims.len() - tris <= FLAT_MAX_ANALYTIC {
            let all: Vec<u32> = (0..prims.len() as u32).collect();
            return Self::flat(&prims, &all, apart);
        }
        let large = flat_share(&prims, &scene);
        let mut out = Self::flat(&prims, &large, apart);
        if large.is_empty() {
            out.tree(&prims, None);
            return out;
        }
        // The rest, in order (`large` is sorted): the runs between the
        // flat list's primitives, each moved down whole.
        let mut rest = Vec::with_capacity(prims.len() - large.len());
        let mut start = 0;
        for end in large.iter().map(|&i| i as usize).chain([prims.len()]) {
            prims.copy_within(start..end, rest.len());
            rest.extend(start as u32..end as u32);
            start = end + 1;
        }
        prims.truncate(rest.len());
        out.tree(&prims, Some(&rest));
        out
    }

    /// Adds the tree over `prims` to the flat list: their packs after the
    /// flat list's. `ids` maps an index into `prims` to the primitive's id
    /// (None: the same).
    fn tree(&mut self, prims: &[BuildPrim], ids: Option<&[u32]>) {
        // One primitive per binary leaf: the collapse below decides which
        // subtrees become packs.
        let (bvh2, counts) = super::sah::build(prims);
        let mut c = Collapse {
            b2: &bvh2,
            prims,
            ids,
            counts: &counts,
            first_node: self.nodes.len(),
            plans: Vec::new(),
            sizes: Vec::new(),
            cut_ids: Vec::new(),
            choice: Vec::new(),
            inner: Vec::new(),
        };
        c.choose();
        let total = c.plan(0);
        // Room for the tree, on huge pages before it is written.
        reserve_on_huge_pages(&mut self.nodes, total.nodes);
        reserve_on_huge_pages(&mut self.packs, total.packs);
        self.analytic.reserve(total.analytic);
        let base = Size {
            nodes: self.nodes.len(),
            packs: self.packs.len(),
            analytic: self.analytic.len(),
        };
        let out = Out {
            nodes: &mut self.nodes.spare_capacity_mut()[..total.nodes],
            packs: &mut self.packs.spare_capacity_mut()[..total.packs],
            analytic: &mut self.analytic.spare_capacity_mut()[..total.analytic],
            base,
        };
        c.write(out);
        // SAFETY: `write` wrote every item of the three ranges (it takes
        // each subtree's exact share and asserts that nothing is left), so
        // the items past the old lengths are initialized.
        unsafe {
            self.nodes.set_len(base.nodes + total.nodes);
            self.packs.set_len(base.packs + total.packs);
            self.analytic.set_len(base.analytic + total.analytic);
        }
    }

    /// The number of packs in the flat list: the first of [`Bvh::packs`].
    pub fn flat_len(&self) -> usize {
        self.flat
    }

    /// Whether there is a tree after the flat list.
    pub fn has_tree(&self) -> bool {
        !self.nodes.is_empty()
    }

    /// The box around the tree's primitives (min, max), if there is a
    /// tree.
    pub fn tree_bounds(&self) -> Option<([f32; 3], [f32; 3])> {
        let root = self.nodes.first()?;
        let (mut lo, mut hi) = ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]);
        for slot in (0..WIDTH).filter(|&s| root.child[s] != EMPTY) {
            let (a, b) = root.bounds(slot);
            for k in 0..3 {
                lo[k] = lo[k].min(a[k]);
                hi[k] = hi[k].max(b[k]);
            }
        }
        Some((lo, hi))
    }

    /// The flat list of primitives `ids` (indices into `prims`, in order):
    /// its triangles in packs in the order given (the builder gives a
    /// shape's triangles together, so a quad's two share a pack), those for
    /// which `apart` holds after the others in packs of their own; and its
    /// analytic primitives.
    fn flat(prims: &[BuildPrim], ids: &[u32], apart: impl Fn(u32) -> bool) -> Self {
        let (mut tris, mut analytic) = (Vec::new(), Vec::new());
        for &i in ids {
            match prims[i as usize].tri {
                Some(t) => tris.push((i, t)),
                None => analytic.push(i),
            }
        }
        // Stable: each kind keeps the order given.
        let (set_apart, rest): (Vec<_>, Vec<_>) = tris.into_iter().partition(|&(i, _)| apart(i));
        let pack = |run: &[(u32, [Vec3; 3])]| {
            let (i, t): (Vec<u32>, Vec<[Vec3; 3]>) = run.iter().copied().unzip();
            TriPack::new(&t, &i)
        };
        let packs: Vec<TriPack> = rest
            .chunks(LANES)
            .chain(set_apart.chunks(LANES))
            .map(pack)
            .collect();
        Bvh {
            flat: packs.len(),
            nodes: Vec::new(),
            packs,
            analytic,
        }
    }
}

/// The triangles of `prims` for the flat list of a scene with a tree: those
/// a random ray hits with probability at least 1 / [`FLAT_SHARE`], at most
/// [`FLAT_MAX_TRIANGLES`] of them (the largest), in the order given.
fn flat_share(prims: &[BuildPrim], scene: &Aabb) -> Vec<u32> {
    // Both sides' area is |cross|; the box's surface twice its half area.
    let least = 2.0 * scene.half_area() as f64 / FLAT_SHARE;
    let mut large: Vec<(f64, u32)> = prims
        .par_iter()
        .enumerate()
        .filter_map(|(i, p)| {
            let [a, b, c] = p.tri?;
            let area = (b - a).cross(c - a).length() as f64;
            (area >= least).then_some((area, i as u32))
        })
        .collect();
    large.sort_by(|x, y| y.0.total_cmp(&x.0).then(x.1.cmp(&y.1)));
    large.truncate(FLAT_MAX_TRIANGLES);
    let mut ids: Vec<u32> = large.into_iter().map(|(_, i)| i).collect();
    ids.sort_unstable();
    ids
}

/// The binary tree being collapsed, with the primitive counts of every
/// subtree (all, and analytic), and the wide tree planned from it.
///
/// The collapse runs in two passes. The first, [`Collapse::plan`], decides
/// every wide node's children in depth-first order, on one thread (it reads
/// only the binary nodes), and counts the nodes, packs and analytic
/// primitives under each. The second, [`Collapse::write`], then knows where
/// every subtree goes and writes disjoint ranges in parallel (the leaves'
/// random reads of the primitives are most of the work), giving the very
/// tree a serial depth-first collapse gives.
struct Collapse<'a> {
    b2: &'a Bvh2,
    prims: &'a [BuildPrim],
    /// The primitive id of each index into `prims` (None: the same).
    ids: Option<&'a [u32]>,
    /// What is under each binary node ([`super::sah::build`]'s).
    counts: &'a [Counts],
    /// The index of the tree's first node, which `plans` and `sizes` start
    /// at.
    first_node: usize,
    /// Per wide node, by index: its children, and what its subtree holds
    /// (a leaf's own node: no children, itself).
    plans: Vec<Plan>,
    sizes: Vec<Size>,
    /// The binary nodes with a choice to make ([`Collapse::fixed`]: not
    /// the many inside a pack's worth), ascending; `choice` and `inner` are
    /// theirs, by position here.
    cut_ids: Vec<u32>,
    /// Per slot budget i + 1: how the subtree is best held in at most
    /// i + 1 slots of a wide node ([`Collapse::choose`]).
    choice: Vec<[Choice; WIDTH]>,
    /// What the subtree's own wide node holds, if it has one (a leaf, or a
    /// split of its children).
    inner: Vec<Choice>,
}

/// How a binary subtree is held in a budget of slots.
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
enum Choice {
    /// As a leaf (its slots: [`Collapse::leaf_slots`]).
    Leaf,
    /// As a wide node of its own, one slot.
    Node,
    /// Its two children, the first in this many slots and the second in
    /// the rest.
    Split(u8),
}

/// A wide node's children: binary nodes, each a subtree of its own, a leaf
/// in the node's slots, or a leaf given a node of its own.
#[derive(Clone, Copy)]
struct Plan {
    kids: [(u32, Kid); WIDTH],
    len: usize,
}

#[derive(Clone, Copy, PartialEq, Eq)]
enum Kid {
    Node,
    Leaf,
    Boxed,
}

/// Items of the wide tree: a subtree's count of each, or where its first
/// ones go.
#[derive(Clone, Copy, Default, Debug)]
struct Size {
    nodes: usize,
    packs: usize,
    analytic: usize,
}

impl std::ops::AddAssign for Size {
    fn add_assign(&mut self, o: Size) {
        self.nodes += o.nodes;
        self.packs += o.packs;
        self.analytic += o.analytic;
    }
}

/// The ranges a subtree writes, and the global index of their first items.
struct Out<'a> {
    nodes: &'a mut [MaybeUninit<Node>],
    packs: &'a mut [MaybeUninit<TriPack>],
    analytic: &'a mut [MaybeUninit<u32>],
    base: Size,
}

impl<'a> Out<'a> {
    /// Takes the first `size` items off the ranges.
    fn take(&mut self, size: Size) -> Out<'a> {
        let nodes = std::mem::take(&mut self.nodes).split_at_mut(size.nodes);
        let packs = std::mem::take(&mut self.packs).split_at_mut(size.packs);
        let analytic = std::mem::take(&mut self.analytic).split_at_mut(size.analytic);
        (self.nodes, self.packs, self.analytic) = (nodes.1, packs.1, analytic.1);
        let base = self.base;
        self.base += size;
        Out {
            nodes: nodes.0,
            packs: packs.0,
            analytic: analytic.0,
            base,
        }
    }

    fn is_empty(&self) -> bool {
        self.nodes.is_empty() && self.packs.is_empty() && self.analytic.is_empty()
    }
}

/// Subtrees with fewer nodes are written on the thread that reaches them.
const PARALLEL_NODES: usize = 64;

impl Collapse<'_> {
    fn area(&self, k: usize) -> f32 {
        self.b2.nodes[k].aabb().half_area()
    }

    fn children(&self, k: usize) -> [usize; 2] {
        let c = self.b2.nodes[k].first_index as usize;
        [c, c + 1]
    }

    /// Whether binary node `k` is a leaf of the wide tree: few enough
    /// primitives for two packs and its analytic slots.
    fn is_leaf(&self, k: usize) -> bool {
        self.counts[k][0] as usize <= LEAF_MAX && self.leaf_slots(k) <= WIDTH
    }

    /// The primitives under binary node `k`.
    fn prims_under(&self, k: usize, out: &mut Vec<u32>) {
        let n = &self.b2.nodes[k];
        if n.is_leaf() {
            let first = n.first_index as usize;
            // A binary leaf holds one primitive: pushed, not copied by a call.
            match &self.b2.primitive_indices[first..first + n.prim_count as usize] {
                [one] => out.push(*one),
                ids => out.extend_from_slice(ids),
            }
        } else {
            for c in self.children(k) {
                self.prims_under(c, out);
            }
        }
    }

    /// The slots leaf `k` takes: one for its triangles, one per analytic
    /// primitive.
    fn leaf_slots(&self, k: usize) -> usize {
        let [all, analytic] = self.counts[k].map(|c| c as usize);
        analytic + (analytic < all) as usize
    }

    /// What leaf `k` holds: its packs (none, one, or two past a pack's
    /// worth of triangles) and analytic primitives.
    fn leaf_size(&self, k: usize) -> Size {
        let [all, analytic] = self.counts[k].map(|c| c as usize);
        let tris = all - analytic;
        Size {
            nodes: 0,
            packs: (tris > 0) as usize + (tris > LANES) as usize,
            analytic,
        }
    }

    /// The cheapest way to hold every binary subtree in each budget of one
    /// to eight slots of a wide node, by what [`Bvh::sah_cost`] sums: a
    /// slot costs its box's area times the tests a ray makes on entering
    /// it (a node's one box test, plus what the node holds; a leaf's one
    /// per pack and analytic primitive).
    ///
    /// Bottom up (children follow their parents in the binary tree), a
    /// subtree in `i` slots is the cheapest of: a leaf, if it may be one
    /// and fits; a node of its own in one slot, holding the best of being
    /// a leaf or its children split over eight slots; or its children
    /// split over the `i` slots, `a` to the first and `i − a` to the
    /// second. That is Wald et al.'s greedy collapse made exact: it opens
    /// a child where that is cheaper rather than where the box is largest,
    /// and gives free slots to the halves of two-pack leaves only where
    /// their boxes are smaller.
    ///
    /// Only the binary nodes with a choice are kept (219 339 of the 2.6M of
    /// the 1.31M-triangle icosphere): the rest are leaves in any budget
    /// they fit ([`Collapse::fixed`]), their costs known without a table.
    fn choose(&mut self) {
        let n = self.b2.nodes.len();
        let ids: Vec<u32> = (0..n as u32).filter(|&k| !self.fixed(k as usize)).collect();
        let mut cost = vec![[f32::INFINITY; WIDTH]; ids.len()];
        let mut choice = vec![[Choice::Node; WIDTH]; ids.len()];
        let mut inner = vec![Choice::Leaf; ids.len()];
        let cost_of = |k: usize, cost: &[[f32; WIDTH]]| match ids.binary_search(&(k as u32)) {
            Ok(i) => cost[i],
            Err(_) => self.fixed_cost(k),
        };
        for (i, &k) in ids.iter().enumerate().rev() {
            let k = k as usize;
            let area = self.area(k);
            let mut c = [f32::INFINITY; WIDTH];
            let mut h = [Choice::Node; WIDTH];
            // As a leaf: each pack and analytic primitive tested.
            let leaf = self.is_leaf(k).then(|| self.leaf_cost(k));
            if let Some(leaf) = leaf {
                for b in self.leaf_slots(k) - 1..WIDTH {
                    c[b] = leaf;
                    h[b] = Choice::Leaf;
                }
            }
            // dist[j]: both children in j + 1 slots, the first in best[j]
            // (every node kept may be split).
            let mut dist = [f32::INFINITY; WIDTH];
            let mut best = [0u8; WIDTH];
            let [l, r] = self.children(k);
            debug_assert!(l > k && r > k, "children follow their parent");
            let (cl, cr) = (cost_of(l, &cost), cost_of(r, &cost));
            for j in 1..WIDTH {
                for a in 0..j {
                    let d = cl[a] + cr[j - 1 - a];
                    if d < dist[j] {
                        dist[j] = d;
                        best[j] = a as u8 + 1;
                    }
                }
            }
            // A node of its own: one slot, whose box a ray tests to enter
            // what the node holds best.
            let (held, own) = match leaf {
                Some(leaf) if leaf <= dist[WIDTH - 1] => (leaf, Choice::Leaf),
                _ => (dist[WIDTH - 1], Choice::Split(best[WIDTH - 1])),
            };
            inner[i] = own;
            let node = area + held;
            for b in 0..WIDTH {
                if node < c[b] {
                    c[b] = node;
                    h[b] = Choice::Node;
                }
                if dist[b] < c[b] {
                    c[b] = dist[b];
                    h[b] = Choice::Split(best[b]);
                }
            }
            cost[i] = c;
            choice[i] = h;
        }
        self.cut_ids = ids;
        self.choice = choice;
        self.inner = inner;
    }

    /// A leaf's cost: its box's area for each pack and analytic primitive.
    fn leaf_cost(&self, k: usize) -> f32 {
        let size = self.leaf_size(k);
        self.area(k) * (size.packs + size.analytic) as f32
    }

    /// Whether binary node `k` is a leaf in every budget it fits (a node of
    /// its own below that): one that may not be split.
    fn fixed(&self, k: usize) -> bool {
        self.is_leaf(k) && !self.may_split(k)
    }

    /// A [`Collapse::fixed`] node's cost in each budget.
    fn fixed_cost(&self, k: usize) -> [f32; WIDTH] {
        let (leaf, slots) = (self.leaf_cost(k), self.leaf_slots(k));
        std::array::from_fn(|b| {
            if b + 1 >= slots {
                leaf
            } else {
                self.area(k) + leaf
            }
        })
    }

    /// How binary node `k` is best held in `slots` slots, and what its own
    /// node holds ([`Collapse::choose`]'s, or a fixed node's).
    fn choice(&self, k: usize, slots: usize) -> (Choice, Choice) {
        match self.cut_ids.binary_search(&(k as u32)) {
            Ok(i) => (self.choice[i][slots - 1], self.inner[i]),
            Err(_) if slots >= self.leaf_slots(k) => (Choice::Leaf, Choice::Leaf),
            Err(_) => (Choice::Node, Choice::Leaf),
        }
    }

    /// Whether binary node `k` may be held as its two children: an inner
    /// node, and if it may be a leaf, one whose children need no more packs
    /// than it does (the halves of a two-pack leaf, a pack and analytic
    /// primitives). Its cost cannot tell a pack of eight triangles from two
    /// of four, but the memory a ray waits for can.
    fn may_split(&self, k: usize) -> bool {
        let node = &self.b2.nodes[k];
        if node.is_leaf() {
            return false;
        }
        if !self.is_leaf(k) {
            return true;
        }
        let packs = |k| self.leaf_size(k).packs;
        let [l, r] = self.children(k);
        packs(l) + packs(r) <= packs(k)
    }

    /// The children binary node `k` gives a wide node in `slots` slots.
    fn gather(&self, k: usize, slots: usize, kids: &mut Vec<(usize, Kid)>) {
        match self.choice(k, slots) {
            (Choice::Leaf, _) => kids.push((k, Kid::Leaf)),
            (Choice::Node, Choice::Leaf) => kids.push((k, Kid::Boxed)),
            (Choice::Node, _) => kids.push((k, Kid::Node)),
            (Choice::Split(a), _) => {
                let [l, r] = self.children(k);
                self.gather(l, a as usize, kids);
                self.gather(r, slots - a as usize, kids);
            }
        }
    }

    /// Plans the wide node made from binary node `n2` and, depth first, its
    /// subtree, which it numbers from `self.plans.len()` as the nodes will
    /// be; returns what the subtree holds.
    ///
    /// Its children are [`Collapse::choose`]'s split of `n2`'s, each
    /// opened as far as the slots it was given. Leaves are never split into
    /// more packs than their triangles need: a pack costs one test whether
    /// it holds one triangle or eight, and fuller packs are less memory for
    /// a ray to wait for.
    fn plan(&mut self, n2: usize) -> Size {
        let index = self.plans.len();
        let mut kids = Vec::with_capacity(WIDTH);
        match self.choice(n2, WIDTH).1 {
            Choice::Split(a) => {
                let [l, r] = self.children(n2);
                self.gather(l, a as usize, &mut kids);
                self.gather(r, WIDTH - a as usize, &mut kids);
            }
            _ => kids.push((n2, Kid::Leaf)),
        }
        let mut plan = Plan {
            kids: [(0, Kid::Leaf); WIDTH],
            len: kids.len(),
        };
        for (i, &(k, kind)) in kids.iter().enumerate() {
            plan.kids[i] = (k as u32, kind);
        }
        self.plans.push(plan);
        self.sizes.push(Size::default());
        let mut size = Size {
            nodes: 1,
            ..Size::default()
        };
        for &(k, kind) in &plan.kids[..plan.len] {
            let k = k as usize;
            match kind {
                Kid::Node => size += self.plan(k),
                Kid::Leaf => size += self.leaf_size(k),
                Kid::Boxed => {
                    // Its node takes the next index: a plan of no children
                    // keeps the numbering the nodes'.
                    let leaf = Size {
                        nodes: 1,
                        ..self.leaf_size(k)
                    };
                    self.plans.push(Plan {
                        kids: [(0, Kid::Leaf); WIDTH],
                        len: 0,
                    });
                    self.sizes.push(leaf);
                    size += leaf;
                }
            }
        }
        self.sizes[index] = size;
        size
    }

    /// Writes a planned node and its subtree into `out`, exactly their
    /// share of the tree (the node first, at `out.base.nodes`), its larger
    /// subtrees in parallel.
    fn write(&self, mut out: Out) {
        let index = out.base.nodes - self.first_node;
        let plan = &self.plans[index];
        let me = out.take(Size {
            nodes: 1,
            ..Size::default()
        });
        let mut node = Node::empty();
        let mut subtrees = Vec::new();
        let mut slot = 0;
        for &(k, kind) in &plan.kids[..plan.len] {
            let k = k as usize;
            let aabb = self.b2.nodes[k].aabb();
            match kind {
                Kid::Node => {
                    let child = out.base.nodes;
                    node.set(slot, aabb, node_ref(child));
                    slot += 1;
                    subtrees.push(out.take(self.sizes[child - self.first_node]));
                }
                Kid::Boxed => {
                    let child = out.base.nodes;
                    let mut leaf = out.take(Size {
                        nodes: 1,
                        ..self.leaf_size(k)
                    });
                    let mut own = Node::empty();
                    for (s, (aabb, c)) in self.leaf(k, &mut leaf).enumerate() {
                        own.set(s, &aabb, c);
                    }
                    leaf.nodes[0].write(own);
                    node.set(slot, aabb, node_ref(child));
                    slot += 1;
                }
                Kid::Leaf => {
                    let mut leaf = out.take(self.leaf_size(k));
                    for (aabb, c) in self.leaf(k, &mut leaf) {
                        node.set(slot, &aabb, c);
                        slot += 1;
                    }
                }
            }
        }
        assert!(
            out.is_empty(),
            "a wide subtree's plan and its writing disagree"
        );
        me.nodes[0].write(node);
        if subtrees.iter().any(|o| o.nodes.len() >= PARALLEL_NODES) {
            subtrees.into_par_iter().for_each(|o| self.write(o));
        } else {
            for o in subtrees {
                self.write(o);
            }
        }
    }

    /// Writes leaf `k`'s pack or two and its analytic primitives into
    /// `out` (exactly its share) and returns its slots: each analytic
    /// primitive alone, then a pack slot for its triangles.
    fn leaf(&self, k: usize, out: &mut Out) -> impl Iterator<Item = (Aabb, u32)> {
        let base = out.base;
        let id = |p: u32| self.ids.map_or(p, |ids| ids[p as usize]);
        let mut under = Vec::with_capacity(2 * LANES);
        self.prims_under(k, &mut under);
        // The leaf's primitives lie anywhere in the build's list: their
        // misses overlap when all are asked for at once.
        for &p in &under {
            prefetch(&self.prims[p as usize]);
        }
        let mut slots = Vec::with_capacity(under.len());
        let mut tris = Vec::with_capacity(under.len());
        let mut tri_ids = Vec::with_capacity(under.len());
        let mut tri_box = Aabb::empty();
        let mut next_analytic = base.analytic;
        for &p in &under {
            let bp = &self.prims[p as usize];
            match bp.tri {
                Some(t) => {
                    tris.push(t);
                    tri_ids.push(id(p));
                    tri_box = tri_box.union(&bp.aabb);
                }
                None => {
                    out.analytic[next_analytic - base.analytic].write(id(p));
                    slots.push((bp.aabb, LEAF | ANALYTIC | next_analytic as u32));
                    next_analytic += 1;
                }
            }
        }
        // The tree's lengths are set over what the leaves write (see
        // `Bvh::tree`): a leaf fills exactly its planned share, the packs'
        // count checked below.
        assert!(
            next_analytic - base.analytic == out.analytic.len()
                && (!tris.is_empty() || out.packs.is_empty()),
            "a leaf's plan and its primitives disagree"
        );
        if !tris.is_empty() {
            // More than a pack: two halves of the subtree's order, which
            // keeps neighbours together.
            let two = tris.len() > LANES;
            let half = tris.len().div_ceil(2);
            slots.push((
                tri_box,
                LEAF | if two { TWO } else { 0 } | base.packs as u32,
            ));
            let n = if two { half } else { LANES };
            assert_eq!(
                out.packs.len(),
                tris.len().div_ceil(n),
                "a leaf's plan and its packs disagree"
            );
            for (pack, (t, ids)) in out
                .packs
                .iter_mut()
                .zip(tris.chunks(n).zip(tri_ids.chunks(n)))
            {
                pack.write(TriPack::new(t, ids));
            }
        }
        slots.into_iter()
    }
}

impl Bvh {
    /// The closest hit: `leaf` tests the leaves the ray reaches.
    #[inline(always)]
    pub fn closest(&self, ray: &Ray, leaf: &mut impl LeafTest) {
        let mut t_best = ray.t_max;
        for p in 0..self.flat {
            if let Some(t) = leaf.closest(Leaf::Packs(p, 1), t_best) {
                t_best = t;
            }
        }
        if self.nodes.is_empty() {
            for a in 0..self.analytic.len() {
                if let Some(t) = leaf.closest(Leaf::Analytic(a), t_best) {
                    t_best = t;
                }
            }
            return;
        }
        self.closest_in_tree(ray, t_best, leaf);
    }

    /// [`Bvh::closest`] in the tree alone (none without one), for hits
    /// nearer than `t_best`.
    #[inline(always)]
    pub fn closest_in_tree(&self, ray: &Ray, mut t_best: f32, leaf: &mut impl LeafTest) {
        if self.nodes.is_empty() {
            return;
        }
        let br = BoxRay::new(ray);
        let mut stack = Stack::new();
        let mut current = 0u32;
        loop {
            if current & LEAF == 0 {
                let node = self.node(current);
                leaf.node();
                let (t0, enters) = br.test(node, t_best);
                let mask = enters.to_bitmask();
                if mask != 0 {
                    let rest = mask & (mask - 1);
                    current = if rest == 0 {
                        // One child entered (most often, low in the tree):
                        // nothing to order. Kept apart from two, although
                        // whether one or two were entered is close to a
                        // coin toss: the chain from a node's arrival to the
                        // next node's address is what a ray waits on, and a
                        // shared path (ordering one child as if two)
                        // lengthened it, 8% slower for camera rays.
                        node.child[mask.trailing_zeros() as usize]
                    } else if rest & (rest - 1) == 0 {
                        // Two: one comparison.
                        let (i, j) = (
                            mask.trailing_zeros() as usize,
                            rest.trailing_zeros() as usize,
                        );
                        let t = t0.as_array();
                        let (ki, kj) = (order_key(t[i].to_bits(), i), order_key(t[j].to_bits(), j));
                        let (near, far) = if ki < kj { (i, kj) } else { (j, ki) };
                        let c = node.child[(far & 7) as usize];
                        self.prefetch(c);
                        stack.push(far & !15, c);
                        node.child[near]
                    } else {
                        // Nearest first: the rest are pushed far to near,
                        // and prefetched so that they arrive while the
                        // nearest is searched.
                        let (pushed, nearest) = stack.push_ordered(t0, enters, &node.child);
                        for &c in pushed {
                            self.prefetch(c);
                        }
                        nearest
                    };
                    // The leaf's packs are asked for now, all their lines
                    // at once, rather than line by line as the test reaches
                    // them (see `prefetch`).
                    if current & LEAF != 0 {
                        self.prefetch(current);
                    }
                    continue;
                }
            } else {
                if let Some(t) = leaf.closest(Leaf::of(current), t_best) {
                    t_best = t;
                }
            }
            // Next: the nearest pushed child still in front of the hit.
            loop {
                match stack.pop() {
                    None => return,
                    Some((t, c)) if t < t_best => {
                        current = c;
                        break;
                    }
                    Some(_) => {}
                }
            }
        }
    }

    /// Whether any leaf `leaf` tests reports a hit: the flat list first
    /// (where a room's walls are), then the tree.
    #[inline(always)]
    pub fn any(&self, ray: &Ray, mut leaf: impl BlockTest) -> bool {
        for p in 0..self.flat {
            if leaf.blocks(Leaf::Packs(p, 1)) {
                return true;
            }
        }
        if self.nodes.is_empty() {
            return (0..self.analytic.len()).any(|a| leaf.blocks(Leaf::Analytic(a)));
        }
        self.any_in_tree(ray, leaf)
    }

    /// [`Bvh::any`] in the tree alone (false without one). Unlike the
    /// closest hit, children are not ordered: any blocker ends the search,
    /// wherever it is, so it goes on with the first child entered and
    /// pushes the rest as they come.
    #[inline(always)]
    pub fn any_in_tree(&self, ray: &Ray, mut leaf: impl BlockTest) -> bool {
        if self.nodes.is_empty() {
            return false;
        }
        let br = BoxRay::new(ray);
        let mut stack = Stack::new();
        let mut current = 0u32;
        loop {
            if current & LEAF == 0 {
                let node = self.node(current);
                leaf.node();
                let mut mask = br.test(node, ray.t_max).1.to_bitmask();
                if mask != 0 {
                    current = node.child[mask.trailing_zeros() as usize];
                    mask &= mask - 1;
                    while mask != 0 {
                        let c = node.child[mask.trailing_zeros() as usize];
                        mask &= mask - 1;
                        self.prefetch(c);
                        // Every entry is in front of the segment's end.
                        stack.push(0, c);
                    }
                    if current & LEAF != 0 {
                        self.prefetch(current);
                    }
                    continue;
                }
            } else if leaf.blocks(Leaf::of(current)) {
                return true;
            }
            match stack.pop() {
                None => return false,
                Some((_, c)) => current = c,
            }
        }
    }

    /// Starts fetching a child's memory: the children a ray enters after the
    /// nearest arrive while that one is being searched. A leaf of two packs
    /// has both asked for: its second would otherwise be fetched only once
    /// the first's test is done, a second wait for memory in a row (on a
    /// machine whose memory answers in 150–200 ns, that was 6% of a random
    /// closest-hit ray's time through a million triangles).
    #[inline(always)]
    fn prefetch(&self, child: u32) {
        if child & LEAF == 0 {
            prefetch(self.node_ptr(child));
        } else if child & ANALYTIC == 0 {
            let first = self.packs.as_ptr().wrapping_add((child & INDEX) as usize);
            prefetch(first);
            if child & TWO != 0 {
                prefetch(first.wrapping_add(1));
            }
        }
    }

    /// Where inner child `child`'s node is (any value: the pointer may lie
    /// outside the nodes, for a prefetch).
    #[inline(always)]
    fn node_ptr(&self, child: u32) -> *const Node {
        let offset = (child as usize) << NODE_SHIFT;
        self.nodes.as_ptr().cast::<u8>().wrapping_add(offset).cast()
    }

    /// Inner child `child`'s node.
    #[inline(always)]
    fn node(&self, child: u32) -> &Node {
        debug_assert!(
            child & LEAF == 0
                && (child as usize).is_multiple_of(NODE_STEP)
                && (child as usize / NODE_STEP) < self.nodes.len()
        );
        // SAFETY: an inner child's value is only ever written by
        // `Collapse::write`, as `node_ref` of the index of a node it writes
        // into `nodes` (the root, 0, is always one), and the nodes are not
        // changed after the build: the offset is a node's start within the
        // array.
        unsafe { &*self.node_ptr(child) }
    }

    /// The tree's nodes, the root first (none without a tree).
    pub fn nodes(&self) -> &[Node] {
        &self.nodes
    }

    /// Bytes held by nodes and packs.
    pub fn memory_bytes(&self) -> usize {
        self.nodes.len() * std::mem::size_of::<Node>()
            + self.packs.len() * std::mem::size_of::<TriPack>()
            + self.analytic.len() * 4
    }

    /// The expected cost of a random ray crossing the scene's box by the
    /// surface area heuristic, in tests (a node, a pack or an analytic
    /// primitive counts 1): every flat pack, then Σ over the tree's nodes
    /// and leaves of their tests times their area over the scene's. What
    /// the build minimizes, and a measure of the structure that does not
    /// depend on the machine.
    pub fn sah_cost(&self) -> f64 {
        let flat = (self.flat
            + if self.nodes.is_empty() {
                self.analytic.len()
            } else {
                0
            }) as f64;
        let Some((mut lo, mut hi)) = self.tree_bounds() else {
            return flat;
        };
        let root_area = half_area(lo, hi);
        for v in self.packs[..self.flat].iter().flat_map(|p| p.v.iter()) {
            for k in 0..3 {
                let c = v[k].as_array();
                lo[k] = c.iter().fold(lo[k], |m, &x| m.min(x));
                hi[k] = c.iter().fold(hi[k], |m, &x| m.max(x));
            }
        }
        let scene_area = half_area(lo, hi);
        if scene_area <= 0.0 {
            return flat;
        }
        let children: f64 = self
            .nodes
            .iter()
            .flat_map(|n| {
                (0..WIDTH)
                    .filter(|&s| n.child[s] != EMPTY)
                    .map(|s| (n.bounds(s), n.child[s]))
            })
            .map(|((a, b), c)| {
                let tests = if two_packs(c) { 2.0 } else { 1.0 };
                tests * half_area(a, b)
            })
            .sum();
        flat + (root_area + children) / scene_area
    }
}

/// Entries the traversal stack holds on the machine stack: deep enough for
/// any tree obvhs builds (each level pushes at most seven).
const STACK: usize = 128;

/// The traversal stack: entry distances and children, apart so that a
/// node's ordered children are stored as two vectors. Past [`STACK`]
/// entries it moves them to the heap rather than failing.
struct Stack {
    /// Entry distances as bits (rounded down, see [`order_key`]).
    t: [MaybeUninit<u32>; STACK],
    child: [MaybeUninit<u32>; STACK],
    len: usize,
    /// Entries from below the arrays', moved out when they filled up.
    spill: Vec<(f32, u32)>,
}

/// The key a child entered at distance `t0` (≥ 0: its bits order as its
/// values do) in slot `slot` is ordered by: the distance's bits with the
/// last four cleared (so rounded down: at most 16 units in the last place,
/// which orders as well, and a child is never passed over for being behind
/// the nearest hit when it is not), bit 3 set (so no child's key is 0), and
/// the slot (distinct keys, ties broken by slot).
#[inline(always)]
fn order_key(t0: u32, slot: usize) -> u32 {
    (t0 & !15) | 8 | slot as u32
}

impl Stack {
    #[inline(always)]
    fn new() -> Self {
        Stack {
            t: [MaybeUninit::uninit(); STACK],
            child: [MaybeUninit::uninit(); STACK],
            len: 0,
            spill: Vec::new(),
        }
    }

    /// Makes room for a node's children: moves every entry to the heap when
    /// fewer than [`WIDTH`] slots are left.
    #[inline(always)]
    fn reserve(&mut self) {
        if self.len + WIDTH > STACK {
            self.spill_all();
        }
    }

    #[cold]
    fn spill_all(&mut self) {
        for k in 0..self.len {
            // SAFETY: entries below `len` were written by a push.
            let (t, c) = unsafe { (self.t[k].assume_init(), self.child[k].assume_init()) };
            self.spill.push((f32::from_bits(t), c));
        }
        self.len = 0;
    }

    /// Pushes one entry: a child and its entry distance's bits.
    #[inline(always)]
    fn push(&mut self, t: u32, child: u32) {
        self.reserve();
        self.t[self.len] = MaybeUninit::new(t);
        self.child[self.len] = MaybeUninit::new(child);
        self.len += 1;
    }

    /// Pushes the children that `enters` marks (at least two), far to near
    /// by their entry distances `t0`, all but the nearest, which it returns
    /// with the pushed children.
    #[inline(always)]
    fn push_ordered(&mut self, t0: f32x8, enters: f32x8, child: &[u32; WIDTH]) -> (&[u32], u32) {
        self.reserve();
        let n = enters.to_bitmask().count_ones() as usize;
        debug_assert!(n >= 2);
        #[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
        // SAFETY: AVX2 is enabled for the whole build (cfg); the two stores
        // write WIDTH entries from `len`, within the arrays (`reserve`).
        unsafe {
            use std::arch::x86_64::*;
            // f32x8 is one 256-bit register on AVX2.
            let t0: __m256i = std::mem::transmute::<f32x8, __m256i>(t0);
            let enters: __m256i = std::mem::transmute::<f32x8, __m256i>(enters);
            let low = _mm256_set1_epi32(15);
            let slot_bits = _mm256_setr_epi32(8, 9, 10, 11, 12, 13, 14, 15);
            // order_key where entered, 0 (last) where not.
            let key = _mm256_and_si256(
                _mm256_or_si256(_mm256_andnot_si256(low, t0), slot_bits),
                enters,
            );
            // The nearest first, by a horizontal minimum (the lanes not
            // entered made largest): the search goes on with it while the
            // sort below finishes off its path.
            let m = _mm256_or_si256(key, _mm256_xor_si256(enters, _mm256_set1_epi32(-1)));
            let m = _mm256_min_epu32(m, _mm256_shuffle_epi32::<0b10_11_00_01>(m));
            let m = _mm256_min_epu32(m, _mm256_shuffle_epi32::<0b01_00_11_10>(m));
            let m = _mm256_min_epu32(m, _mm256_permute2x128_si256::<0x01>(m, m));
            let nearest = child[(_mm256_cvtsi256_si32(m) & 7) as usize];
            let sorted = sort_descending(key);
            let slots = _mm256_and_si256(sorted, _mm256_set1_epi32(7));
            let children =
                _mm256_permutevar8x32_epi32(_mm256_loadu_si256(child.as_ptr().cast()), slots);
            let t = _mm256_andnot_si256(low, sorted);
            _mm256_storeu_si256(self.t.as_mut_ptr().add(self.len).cast(), t);
            _mm256_storeu_si256(self.child.as_mut_ptr().add(self.len).cast(), children);
            let first = self.len;
            self.len += n - 1;
            let pushed = std::slice::from_raw_parts(self.child.as_ptr().add(first).cast(), n - 1);
            (pushed, nearest)
        }
        #[cfg(not(all(target_arch = "x86_64", target_feature = "avx2")))]
        {
            let keys = ordered_keys(t0, enters);
            for (k, key) in keys.into_iter().enumerate() {
                self.t[self.len + k] = MaybeUninit::new(key & !15);
                self.child[self.len + k] = MaybeUninit::new(child[(key & 7) as usize]);
            }
            let first = self.len;
            self.len += n - 1;
            // SAFETY: the n entries from `first` were just written.
            unsafe {
                let pushed =
                    std::slice::from_raw_parts(self.child.as_ptr().add(first).cast(), n - 1);
                (pushed, self.child[first + n - 1].assume_init())
            }
        }
    }

    #[inline(always)]
    fn pop(&mut self) -> Option<(f32, u32)> {
        if self.len == 0 {
            return self.spill.pop();
        }
        self.len -= 1;
        // SAFETY: entries below `len` were written by a push.
        let (t, c) = unsafe {
            (
                self.t[self.len].assume_init(),
                self.child[self.len].assume_init(),
            )
        };
        Some((f32::from_bits(t), c))
    }
}

/// The [`order_key`]s of the children `enters` marks, largest (farthest)
/// first, then zeros: what the AVX2 sort in [`Stack::push_ordered`]
/// computes, and what it is tested against.
#[cfg_attr(all(target_arch = "x86_64", target_feature = "avx2"), allow(dead_code))]
fn ordered_keys(t0: f32x8, enters: f32x8) -> [u32; WIDTH] {
    let (t0, enters) = (t0.to_array(), enters.to_bitmask());
    let mut keys = [0u32; WIDTH];
    for (slot, t) in t0.iter().enumerate() {
        if enters & (1 << slot) != 0 {
            keys[slot] = order_key(t.to_bits(), slot);
        }
    }
    keys.sort_unstable_by(|a, b| b.cmp(a));
    keys
}

/// Sorts eight keys, largest first: Batcher's odd-even merge sort, its 19
/// compare-exchanges in six layers, each a permute, a min, a max and a
/// blend (no branch).
#[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
#[inline(always)]
unsafe fn sort_descending(k: std::arch::x86_64::__m256i) -> std::arch::x86_64::__m256i {
    use std::arch::x86_64::*;
    /// One layer: every lane meets the lane `partner` names; the lanes in
    /// `MAX` (the lower of each pair) keep the larger key.
    #[inline(always)]
    unsafe fn layer<const MAX: i32>(k: __m256i, partner: [i32; 8]) -> __m256i {
        let [a, b, c, d, e, f, g, h] = partner;
        let q = _mm256_permutevar8x32_epi32(k, _mm256_setr_epi32(a, b, c, d, e, f, g, h));
        _mm256_blend_epi32::<MAX>(_mm256_min_epu32(k, q), _mm256_max_epu32(k, q))
    }
    let k = layer::<0x55>(k, [1, 0, 3, 2, 5, 4, 7, 6]);
    let k = layer::<0x33>(k, [2, 3, 0, 1, 6, 7, 4, 5]);
    let k = layer::<0x22>(k, [0, 2, 1, 3, 4, 6, 5, 7]);
    let k = layer::<0x0f>(k, [4, 5, 6, 7, 0, 1, 2, 3]);
    let k = layer::<0x0c>(k, [0, 1, 4, 5, 2, 3, 6, 7]);
    layer::<0x2a>(k, [0, 2, 1, 4, 3, 6, 5, 7])
}

/// Starts fetching the cache lines of the `T` at `item` (any address: a
/// prefetch never faults).
#[inline(always)]
fn prefetch<T>(item: *const T) {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::x86_64::{_mm_prefetch, _MM_HINT_T0};
        let ptr = item as *const i8;
        let mut off = 0;
        while off < std::mem::size_of::<T>() {
            // SAFETY: a prefetch never faults, whatever the address.
            unsafe { _mm_prefetch::<_MM_HINT_T0>(ptr.wrapping_add(off)) };
            off += 64;
        }
    }
}

/// Reserves room for `extra` more items in `v`, asking the kernel to back
/// the new room with 2 MiB pages (transparent huge pages, where they are on
/// `madvise`) before anything is written there: a ray through a tree of a
/// million triangles touches a dozen places far apart, and on 4 KiB pages
/// each of them is also a TLB miss. Only the tree is advised: for a load's
/// short-lived buffers, faulting in and zeroing whole 2 MiB pages cost more
/// system time than the small pages did.
fn reserve_on_huge_pages<T>(v: &mut Vec<T>, extra: usize) {
    const HUGE: usize = 2 << 20;
    v.reserve(extra);
    #[cfg(target_os = "linux")]
    {
        let size = std::mem::size_of::<T>();
        let start = (v.as_ptr() as usize + v.len() * size).next_multiple_of(HUGE);
        let end = (v.as_ptr() as usize + v.capacity() * size) / HUGE * HUGE;
        if end > start {
            // SAFETY: the range lies inside `v`'s allocation, past its
            // items; madvise only changes how the kernel backs it.
            unsafe {
                libc::madvise(start as *mut libc::c_void, end - start, libc::MADV_HUGEPAGE);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Distances with many ties and near-ties (equal in all but the bits
    /// the key drops), zeros and infinities, entered in every pattern.
    fn cases() -> impl Iterator<Item = (f32x8, f32x8)> {
        let mut state = 0x9e37_79b9_7f4a_7c15u64;
        let mut next = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state
        };
        (0..4096).map(move |_| {
            let t: [f32; WIDTH] = std::array::from_fn(|_| match next() % 6 {
                0 => 0.0,
                1 => f32::INFINITY,
                2 => 1.0,
                3 => f32::from_bits(1.0f32.to_bits() + (next() % 32) as u32),
                _ => (next() % 1000) as f32 * 0.37,
            });
            let bits = (next() % 256) as u32;
            let enters: [f32; WIDTH] =
                std::array::from_fn(|s| f32::from_bits(if bits & (1 << s) != 0 { !0 } else { 0 }));
            (f32x8::from(t), f32x8::from(enters))
        })
    }

    /// Twelve clusters of eight small triangles, far apart: more than a
    /// node's slots as single packs. The halves of a two-pack leaf have
    /// smaller boxes than the leaf, so a node with a slot free never keeps
    /// one whole.
    #[test]
    fn free_slots_split_two_pack_leaves_into_their_packs() {
        let mut prims = Vec::new();
        for c in 0..12 {
            let o = Vec3::new((c % 4) as f32, (c / 4) as f32, 0.0) * 10.0;
            for t in 0..8 {
                let a = o + Vec3::new(t as f32 * 0.1, 0.0, 0.0);
                let tri = [a, a + Vec3::X * 0.05, a + Vec3::Y * 0.05];
                let aabb = Aabb::from_points(&tri.map(Into::into));
                prims.push(BuildPrim {
                    aabb,
                    tri: Some(tri),
                });
            }
        }
        let bvh = Bvh::build(prims, |_| false);
        assert_eq!((bvh.flat_len(), bvh.packs.len()), (0, 12));
        for n in &bvh.nodes {
            let used = n.child.iter().filter(|&&c| c != EMPTY).count();
            assert!(
                used == WIDTH || !n.child.iter().any(|&c| two_packs(c)),
                "a node with {used} slots used keeps a two-pack leaf"
            );
        }
    }

    #[test]
    fn children_are_pushed_far_to_near_and_the_nearest_is_returned() {
        let child: [u32; WIDTH] = std::array::from_fn(|s| 100 + s as u32);
        for (t0, enters) in cases().filter(|(_, e)| e.to_bitmask().count_ones() >= 2) {
            let keys = ordered_keys(t0, enters);
            let n = enters.to_bitmask().count_ones() as usize;
            let mut stack = Stack::new();
            let (pushed, nearest) = stack.push_ordered(t0, enters, &child);
            let want: Vec<u32> = keys[..n].iter().map(|k| child[(k & 7) as usize]).collect();
            assert_eq!(pushed, &want[..n - 1]);
            assert_eq!(nearest, want[n - 1]);
            for k in keys[..n - 1].iter().rev() {
                let (t, c) = stack.pop().unwrap();
                assert_eq!((t.to_bits(), c), (k & !15, child[(k & 7) as usize]));
                // Never past the child's own distance.
                assert!(t <= t0.to_array()[(k & 7) as usize]);
            }
            assert!(stack.pop().is_none());
        }
    }

    #[test]
    fn a_full_stack_moves_to_the_heap_and_pops_in_order() {
        let child: [u32; WIDTH] = std::array::from_fn(|s| s as u32);
        let t0 = f32x8::from([1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0]);
        let all = f32x8::from([f32::from_bits(!0); WIDTH]);
        let mut stack = Stack::new();
        let mut want = Vec::new();
        for round in 0..40u32 {
            let c = child.map(|s| s + 8 * round);
            let (pushed, nearest) = stack.push_ordered(t0, all, &c);
            assert_eq!(nearest, 8 * round);
            want.extend_from_slice(pushed);
        }
        assert!(!stack.spill.is_empty());
        while let Some((_, c)) = stack.pop() {
            assert_eq!(Some(c), want.pop());
        }
        assert!(want.is_empty());
    }
}
