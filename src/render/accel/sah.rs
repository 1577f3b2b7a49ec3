//! The binary tree the eight-wide BVH is collapsed from, built top down by
//! the surface area heuristic (SAH) over binned centroids, one primitive a
//! leaf (the collapse decides which subtrees become packs).
//!
//! Each range of primitives is split where the SAH cost, Σ over the two
//! sides of (surface area × primitives), is least, among the planes
//! between [`BINS`] equal bins of the range's centroid box along each of
//! the three axes. The tree is written in obvhs's binary form ([`Bvh2`]),
//! which the collapse reads. obvhs's own builder (PLOC, which merges
//! clusters bottom up along a Morton curve, at any of its presets) gave
//! the 1.31M-triangle icosphere's wide tree an SAH cost
//! ([`super::bvh::Bvh::sah_cost`], under the greedy collapse of the
//! time) of 17.1 against 15.5 for this one;
//! closest-hit camera rays visit 8.75 nodes and 2.43 packs in it against
//! 8.01 and 1.75 here, and are 10% faster.
//!
//! What the collapse makes of the lowest levels shapes two of them:
//! - a range of at most a pack's worth becomes one pack however it is split,
//!   so it is halved as it lies, without bins;
//! - a range of up to two packs' worth may be a leaf of two packs, whose
//!   halves the collapse gives a node slot each when a slot is free: it is
//!   split only where each side fills at most a pack.
//!
//! Both sides of a split are built on separate threads while they are large,
//! and the bins of a large range are filled on every thread; a subtree of
//! n primitives takes exactly 2n − 1 nodes, so each side writes its own part
//! of the node array and the result does not depend on the threads' timing.
//!
//! Below [`SAH_DEPTH`] levels the split is the median along the centroid
//! box's longest axis instead, so that no input (boxes nested in each other,
//! say, which the SAH takes apart a few at a time) makes the tree deeper
//! than about [`SAH_DEPTH`] + log₂ n levels.

use super::bvh::BuildPrim;
use super::pack::LANES;
use glam::{BVec4A, IVec4, Vec3A, Vec4};
use obvhs::aabb::Aabb;
use obvhs::bvh2::node::Bvh2Node;
use obvhs::bvh2::Bvh2;
use rayon::prelude::*;
use std::mem::MaybeUninit;

/// Bins per axis (fewer for a range of fewer than `BINS / 2` primitives).
const BINS: usize = 32;
/// Ranges of more primitives fill their bins on every thread.
const PAR_BIN: usize = 1 << 16;
/// Ranges of more primitives build their two sides on two threads.
const PAR_SPLIT: usize = 1 << 12;
/// Levels split by the SAH; deeper ranges are split at the median.
const SAH_DEPTH: u32 = 64;

/// A primitive's box, with its index in the bits of `lo.w` ([`Ref::new`]);
/// `hi.w` is 1 for an analytic primitive, 0 for a triangle.
#[derive(Clone, Copy)]
struct Ref {
    lo: Vec4,
    hi: Vec4,
}

/// Set in the bits of `lo.w` beside the index, so that they are a normal
/// float (not a subnormal, which arithmetic on all four lanes would be
/// slow on) for any index below 2²⁹.
const ID_TAG: u32 = 1 << 30;

impl Ref {
    fn new(aabb: &Aabb, id: u32, analytic: bool) -> Self {
        Ref {
            lo: aabb.min.extend(f32::from_bits(ID_TAG | id)),
            hi: aabb.max.extend(analytic as u32 as f32),
        }
    }

    fn analytic(&self) -> bool {
        self.hi.w != 0.0
    }

    fn id(&self) -> u32 {
        self.lo.w.to_bits() & !ID_TAG
    }

    /// Twice the box's centre (the bins are laid over doubled centres).
    #[inline(always)]
    fn centre2(&self) -> Vec4 {
        self.lo + self.hi
    }
}

/// A box as two corners, `w` unused; empty when `lo > hi`.
#[derive(Clone, Copy)]
struct Bounds {
    lo: Vec4,
    hi: Vec4,
}

impl Bounds {
    const EMPTY: Bounds = Bounds {
        lo: Vec4::INFINITY,
        hi: Vec4::NEG_INFINITY,
    };

    #[inline(always)]
    fn grow(&mut self, lo: Vec4, hi: Vec4) {
        self.lo = self.lo.min(lo);
        self.hi = self.hi.max(hi);
    }

    fn union(self, o: Bounds) -> Bounds {
        Bounds {
            lo: self.lo.min(o.lo),
            hi: self.hi.max(o.hi),
        }
    }

    fn half_area(&self) -> f32 {
        let e = (self.hi - self.lo).max(Vec4::ZERO);
        e.x * e.y + e.y * e.z + e.z * e.x
    }

    fn aabb(&self) -> Aabb {
        Aabb {
            min: Vec3A::from_vec4(self.lo),
            max: Vec3A::from_vec4(self.hi),
        }
    }
}

#[derive(Clone, Copy)]
struct Bin {
    b: Bounds,
    n: u32,
}

/// The bins of one range: `BINS` along each axis.
#[derive(Clone, Copy)]
struct Bins([[Bin; BINS]; 3]);

impl Bins {
    fn new() -> Self {
        Bins(
            [[Bin {
                b: Bounds::EMPTY,
                n: 0,
            }; BINS]; 3],
        )
    }

    fn merge(mut self, o: &Bins) -> Self {
        for (a, b) in self.0.iter_mut().flatten().zip(o.0.iter().flatten()) {
            a.b = a.b.union(b.b);
            a.n += b.n;
        }
        self
    }
}

/// How a range's doubled centres map to bins: bin = ⌊(c − lo)·scale⌋,
/// clamped to the `k` bins in use; 0 on an axis the centres do not spread
/// along.
#[derive(Clone, Copy)]
struct Binning {
    lo: Vec4,
    scale: Vec4,
    /// The last bin, k − 1, in every lane.
    last: Vec4,
    k: usize,
}

impl Binning {
    fn new(cent: &Bounds, n: usize) -> Self {
        let k = (2 * n).clamp(2, BINS);
        let ext = cent.hi - cent.lo;
        let scale = Vec4::from_array(std::array::from_fn(|a| {
            let s = k as f32 / ext[a];
            // A degenerate axis (or one so thin that k/extent overflows).
            if a < 3 && ext[a] > 0.0 && s.is_finite() {
                s
            } else {
                0.0
            }
        }));
        Binning {
            lo: cent.lo,
            scale,
            last: Vec4::splat(k as f32 - 1.0),
            k,
        }
    }

    /// The ref's bin on each axis. Clamped as floats, so that the four
    /// lanes are truncated in one instruction: an integer conversion of
    /// each lane on its own, saturating, was the larger part of the bins'
    /// filling. (A NaN lane, which finite boxes do not make, would clamp
    /// to bin 0 as well.)
    #[inline(always)]
    fn bins(&self, r: &Ref) -> IVec4 {
        let b = ((r.centre2() - self.lo) * self.scale).clamp(Vec4::ZERO, self.last);
        IVec4::from_array(wide::f32x4::from(b.to_array()).fast_trunc_int().to_array())
    }

    fn fill(&self, refs: &[Ref]) -> Bins {
        let mut bins = Bins::new();
        for r in refs {
            let b = self.bins(r);
            for (axis, bins) in bins.0.iter_mut().enumerate() {
                let bin = &mut bins[b[axis] as usize];
                bin.b.grow(r.lo, r.hi);
                bin.n += 1;
            }
        }
        bins
    }
}

/// Where a range splits: the first `m` refs go left.
struct Split {
    m: usize,
    left: (Bounds, Bounds),
    right: (Bounds, Bounds),
}

/// The primitives under a node of the binary tree: all of them, and the
/// analytic ones among them.
pub type Counts = [u32; 2];

/// Builds the binary tree over `prims` (at least one), with the [`Counts`]
/// under each of its nodes (by node index), which the collapse decides
/// leaves by.
pub fn build(prims: &[BuildPrim]) -> (Bvh2, Vec<Counts>) {
    build_to(prims, SAH_DEPTH)
}

/// [`build`], splitting by the SAH down to `sah_depth` levels.
fn build_to(prims: &[BuildPrim], sah_depth: u32) -> (Bvh2, Vec<Counts>) {
    let n = prims.len();
    assert!(n > 0 && n < 1 << 29, "{n} primitives");
    let mut refs: Vec<Ref> = prims
        .par_iter()
        .enumerate()
        .map(|(i, p)| Ref::new(&p.aabb, i as u32, p.tri.is_none()))
        .collect();
    let (bounds, cent) = refs.par_chunks(PAR_BIN).map(bounds_of).reduce(
        || (Bounds::EMPTY, Bounds::EMPTY),
        |a, b| (a.0.union(b.0), a.1.union(b.1)),
    );
    // Not filled first: the subtrees write each node once, on the threads
    // that build them (a million primitives' nodes are 80 MB, which one
    // thread filling them would first have to fault in alone).
    let mut nodes = Vec::with_capacity(2 * n - 1);
    let mut counts = Vec::with_capacity(2 * n - 1);
    let (root, rest) = nodes.spare_capacity_mut()[..2 * n - 1].split_at_mut(1);
    let (root_counts, rest_counts) = counts.spare_capacity_mut()[..2 * n - 1].split_at_mut(1);
    let out = Out {
        nodes: rest,
        counts: rest_counts,
        base: 1,
    };
    let top = subtree(&mut refs, 0, bounds, cent, out, 0, sah_depth);
    root[0].write(top.node);
    root_counts[0].write(top.counts);
    // SAFETY: the root's node and counts are written above, and `subtree`
    // writes all of `out`: each call writes its two children's and gives
    // them disjoint ranges of exactly 2m − 2 for their m primitives (a
    // single primitive, m = 1, takes none).
    unsafe {
        nodes.set_len(2 * n - 1);
        counts.set_len(2 * n - 1);
    }
    let primitive_indices = refs.par_iter().map(Ref::id).collect();
    let mut bvh = Bvh2 {
        nodes,
        primitive_indices,
        ..Default::default()
    };
    bvh.max_depth = bvh.max_depth.max(top.height as usize);
    (bvh, counts)
}

/// Where a subtree writes its root's descendants: their nodes and counts,
/// the first of them at node index `base`.
struct Out<'a> {
    nodes: &'a mut [MaybeUninit<Bvh2Node>],
    counts: &'a mut [MaybeUninit<Counts>],
    base: u32,
}

/// A subtree's root, its counts, and its height.
struct Sub {
    node: Bvh2Node,
    counts: Counts,
    height: u32,
}

/// The boxes around a range's primitives and around their doubled centres.
fn bounds_of(refs: &[Ref]) -> (Bounds, Bounds) {
    let (mut b, mut c) = (Bounds::EMPTY, Bounds::EMPTY);
    for r in refs {
        b.grow(r.lo, r.hi);
        let m = r.centre2();
        c.grow(m, m);
    }
    (b, c)
}

/// The subtree over `refs` (the first is primitive `first` of the whole
/// order), whose boxes are `bounds` and doubled centres `cent`, at `depth`
/// (split by the SAH above `sah_depth`): its root, returned, whose
/// descendants are written to `out` (2n − 2 of them).
fn subtree(
    refs: &mut [Ref],
    first: u32,
    bounds: Bounds,
    cent: Bounds,
    out: Out,
    depth: u32,
    sah_depth: u32,
) -> Sub {
    let n = refs.len();
    debug_assert!(out.nodes.len() == 2 * n - 2 && out.counts.len() == 2 * n - 2);
    if n == 1 {
        return Sub {
            node: Bvh2Node::new(bounds.aabb(), 1, first),
            counts: [1, refs[0].analytic() as u32],
            height: 1,
        };
    }
    let s = if n <= LANES {
        // One pack whatever the split: any will do.
        halves(refs)
    } else if depth < sah_depth {
        // A range of two packs' worth splits into packs, so that each half
        // can take a slot of its own.
        let most = if n <= 2 * LANES { LANES } else { n };
        sah_split(refs, &cent, most).unwrap_or_else(|| median_split(refs, &cent))
    } else {
        median_split(refs, &cent)
    };
    let m = s.m;
    let (pair, rest) = out.nodes.split_at_mut(2);
    let (lo_nodes, hi_nodes) = rest.split_at_mut(2 * m - 2);
    let (pair_counts, rest) = out.counts.split_at_mut(2);
    let (lo_counts, hi_counts) = rest.split_at_mut(2 * m - 2);
    let lo_out = Out {
        nodes: lo_nodes,
        counts: lo_counts,
        base: out.base + 2,
    };
    let hi_out = Out {
        nodes: hi_nodes,
        counts: hi_counts,
        base: out.base + 2 * m as u32,
    };
    let (refs_l, refs_r) = refs.split_at_mut(m);
    let first_r = first + m as u32;
    let d = depth + 1;
    let left = move || subtree(refs_l, first, s.left.0, s.left.1, lo_out, d, sah_depth);
    let right = move || subtree(refs_r, first_r, s.right.0, s.right.1, hi_out, d, sah_depth);
    let (l, r) = if n > PAR_SPLIT {
        rayon::join(left, right)
    } else {
        (left(), right())
    };
    let counts = [l.counts[0] + r.counts[0], l.counts[1] + r.counts[1]];
    pair[0].write(l.node);
    pair[1].write(r.node);
    pair_counts[0].write(l.counts);
    pair_counts[1].write(r.counts);
    Sub {
        node: Bvh2Node::new(bounds.aabb(), 0, out.base),
        counts,
        height: 1 + l.height.max(r.height),
    }
}

/// The least-cost split between bins with at most `most` refs on either
/// side, with the refs partitioned; None when there is none (every centre
/// in one bin on every axis, say).
fn sah_split(refs: &mut [Ref], cent: &Bounds, most: usize) -> Option<Split> {
    let n = refs.len();
    let binning = Binning::new(cent, n);
    let bins = if n > PAR_BIN {
        refs.par_chunks(PAR_BIN / 4)
            .map(|c| binning.fill(c))
            .reduce(Bins::new, |a, b| a.merge(&b))
    } else {
        binning.fill(refs)
    };
    let k = binning.k;
    // (cost, axis, first bin on the right)
    let mut best = (f32::INFINITY, 0, 0);
    for (axis, bins) in bins.0.iter().enumerate() {
        if binning.scale[axis] == 0.0 {
            continue;
        }
        // Cost of the right side from each bin on.
        let mut right = [0f32; BINS];
        let (mut b, mut c) = (Bounds::EMPTY, 0u32);
        for j in (1..k).rev() {
            b = b.union(bins[j].b);
            c += bins[j].n;
            right[j] = b.half_area() * c as f32;
        }
        let (mut b, mut c) = (Bounds::EMPTY, 0u32);
        for j in 1..k {
            b = b.union(bins[j - 1].b);
            c += bins[j - 1].n;
            if c == 0 || c as usize == n || c as usize > most || n - c as usize > most {
                continue;
            }
            let cost = b.half_area() * c as f32 + right[j];
            if cost < best.0 {
                best = (cost, axis, j);
            }
        }
    }
    // The cost is finite for any split of finite boxes; an infinite one
    // (no split found) leaves the median to split.
    if !best.0.is_finite() {
        return None;
    }
    let (axis, j) = (best.1, best.2);
    let (m, cl, cr) = partition(refs, |r| (binning.bins(r)[axis] as usize) < j);
    let side = |range: std::ops::Range<usize>| {
        bins.0[axis][range]
            .iter()
            .fold(Bounds::EMPTY, |b, bin| b.union(bin.b))
    };
    Some(Split {
        m,
        left: (side(0..j), cl),
        right: (side(j..k), cr),
    })
}

/// Splits in the middle, in the refs' order.
fn halves(refs: &mut [Ref]) -> Split {
    let m = refs.len() / 2;
    let (l, r) = refs.split_at(m);
    Split {
        m,
        left: bounds_of(l),
        right: bounds_of(r),
    }
}

/// Splits at the median along the longest axis of the centres' box (in
/// index order when the centres coincide).
fn median_split(refs: &mut [Ref], cent: &Bounds) -> Split {
    let ext = cent.hi - cent.lo;
    let axis = if ext.x >= ext.y && ext.x >= ext.z {
        0
    } else if ext.y >= ext.z {
        1
    } else {
        2
    };
    let m = refs.len() / 2;
    refs.select_nth_unstable_by(m, |a, b| {
        a.centre2()[axis]
            .total_cmp(&b.centre2()[axis])
            .then(a.id().cmp(&b.id()))
    });
    let (l, r) = refs.split_at(m);
    Split {
        m,
        left: bounds_of(l),
        right: bounds_of(r),
    }
}

/// Moves the refs `left` holds for before the others: how many it holds
/// for, and the boxes of the two sides' doubled centres.
///
/// The side the SAH puts a ref on is close to a coin toss for a branch
/// predictor, so nothing here branches on it: each ref in turn is swapped
/// with the first ref past the left side (refs before that point are left
/// ones, refs from it up to the one in hand right ones), and the point
/// moves past it when it is a left one. The icosphere's glTF load spent
/// half as long partitioning this way as with a branch on each side.
fn partition(refs: &mut [Ref], left: impl Fn(&Ref) -> bool) -> (usize, Bounds, Bounds) {
    let (mut cl, mut cr) = (Bounds::EMPTY, Bounds::EMPTY);
    let mut end = 0;
    for i in 0..refs.len() {
        let r = refs[i];
        let l = left(&r);
        let c = r.centre2();
        let to_left = BVec4A::splat(l);
        cl.lo = Vec4::select(to_left, cl.lo.min(c), cl.lo);
        cl.hi = Vec4::select(to_left, cl.hi.max(c), cl.hi);
        cr.lo = Vec4::select(to_left, cr.lo, cr.lo.min(c));
        cr.hi = Vec4::select(to_left, cr.hi, cr.hi.max(c));
        refs[i] = refs[end];
        refs[end] = r;
        end += l as usize;
    }
    (end, cl, cr)
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::Vec3;

    fn prim(lo: Vec3, hi: Vec3) -> BuildPrim {
        BuildPrim {
            aabb: Aabb {
                min: lo.into(),
                max: hi.into(),
            },
            tri: None,
        }
    }

    /// Every node's box holds its children's and its counts are the
    /// primitives under it, every primitive is in one leaf, and the tree
    /// takes 2n − 1 nodes; returns the depth. (The test primitives are
    /// analytic: they have no triangle.)
    fn check((b, counts): &(Bvh2, Vec<Counts>), prims: &[BuildPrim]) -> usize {
        assert_eq!(b.nodes.len(), 2 * prims.len() - 1);
        assert_eq!(counts.len(), b.nodes.len());
        let mut seen = vec![false; prims.len()];
        // (node, depth, whether its subtree is done)
        let mut stack = vec![(0usize, 1usize, false)];
        let mut under = vec![0u32; b.nodes.len()];
        let mut depth = 0;
        while let Some((k, d, done)) = stack.pop() {
            depth = depth.max(d);
            let n = &b.nodes[k];
            if n.prim_count > 0 {
                assert_eq!(n.prim_count, 1);
                let id = b.primitive_indices[n.first_index as usize] as usize;
                assert!(!seen[id], "primitive {id} twice");
                seen[id] = true;
                assert_eq!(n.aabb.min, prims[id].aabb.min);
                assert_eq!(n.aabb.max, prims[id].aabb.max);
                under[k] = 1;
                assert_eq!(counts[k], [1, 1]);
                continue;
            }
            let kids = [n.first_index as usize, n.first_index as usize + 1];
            if done {
                under[k] = under[kids[0]] + under[kids[1]];
                assert_eq!(counts[k], [under[k], under[k]], "node {k}");
                continue;
            }
            stack.push((k, d, true));
            for c in kids {
                let cb = &b.nodes[c].aabb;
                assert!(n.aabb.min.cmple(cb.min).all() && cb.max.cmple(n.aabb.max).all());
                stack.push((c, d + 1, false));
            }
        }
        assert!(seen.iter().all(|&s| s), "a primitive in no leaf");
        depth
    }

    #[test]
    fn a_grid_makes_a_balanced_tree_of_every_primitive() {
        let prims: Vec<BuildPrim> = (0..20_000)
            .map(|i| {
                let p = Vec3::new((i % 100) as f32, (i / 100 % 20) as f32, (i / 2000) as f32);
                prim(p, p + 0.5)
            })
            .collect();
        let depth = check(&build(&prims), &prims);
        // log₂ 20 000 ≈ 14.3: a split between bins is near the middle here.
        assert!(depth <= 20, "depth {depth}");
    }

    #[test]
    fn coincident_centres_and_nested_boxes_stay_shallow() {
        let same: Vec<BuildPrim> = (0..5000).map(|_| prim(Vec3::ZERO, Vec3::ONE)).collect();
        let depth = check(&build(&same), &same);
        assert!(depth <= 14, "coincident: depth {depth}");
        // Boxes along a line, each 2^(1/4) times as long as the last (and
        // as wide as the first), 16 of each: every split by the SAH peels
        // the longest few off, as the rest's box is then far smaller. The
        // tree is unbalanced (17 levels where a balanced one has 14), and
        // splitting by the SAH only down to 2 levels bounds it.
        let nested: Vec<BuildPrim> = (0..16 * 448)
            .map(|i| {
                let g = (i / 16) as f32;
                let s = 2f32.powf(g / 4.0);
                prim(Vec3::new(g - s, -1.0, -1.0), Vec3::new(g + s, 1.0, 1.0))
            })
            .collect();
        let depth = check(&build(&nested), &nested);
        assert!(depth > 15, "nested: depth {depth}, balanced");
        let depth = check(&build_to(&nested, 2), &nested);
        // 2 levels, then the median's at most ⌈log₂ 7168⌉ = 13, then the
        // leaves'.
        assert!(depth <= 2 + 13 + 1, "nested, median below 2: depth {depth}");
    }

    #[test]
    fn partition_moves_each_ref_to_its_side_and_bounds_both_sides() {
        for n in [0usize, 1, 2, 7, 64, 1000] {
            let mut refs: Vec<Ref> = (0..n as u32)
                .map(|i| {
                    let p = Vec3::new((i * 37 % 101) as f32, (i % 13) as f32, -(i as f32));
                    Ref::new(&prim(p, p + 1.0).aabb, i, false)
                })
                .collect();
            // A side for each ref that follows no pattern of the order.
            let left = |r: &Ref| r.id().wrapping_mul(0x9e37_79b9) >> 31 == 0;
            let (m, cl, cr) = partition(&mut refs, left);
            assert!(refs[..m].iter().all(left) && !refs[m..].iter().any(left));
            let mut ids: Vec<u32> = refs.iter().map(Ref::id).collect();
            ids.sort_unstable();
            assert!(ids.iter().copied().eq(0..n as u32), "n = {n}: refs lost");
            for (side, b) in [(&refs[..m], cl), (&refs[m..], cr)] {
                let (_, want) = bounds_of(side);
                assert_eq!((b.lo, b.hi), (want.lo, want.hi));
            }
        }
    }

    #[test]
    fn one_and_two_primitives() {
        let one = vec![prim(Vec3::ZERO, Vec3::ONE)];
        assert_eq!(check(&build(&one), &one), 1);
        let two = vec![
            prim(Vec3::ZERO, Vec3::ONE),
            prim(Vec3::ONE, Vec3::splat(2.0)),
        ];
        assert_eq!(check(&build(&two), &two), 2);
    }
}
