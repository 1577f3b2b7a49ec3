//! Shadow rays gathered across iterations of the packet loop and traced a
//! full vector at a time.
//!
//! Only some lanes take a light sample at a vertex (not where the path
//! ended, nor where the light is behind the surface: a Cornell box's
//! ceiling, its open front), so a shadow query per iteration would run at
//! a third of the lanes while costing all of them. Instead each light
//! sample's shadow ray and the radiance it would add wait in a [`Queue`];
//! when a vector's worth is waiting, they are traced together.
//!
//! A path may end before its shadow rays are traced. Its radiance is kept
//! in a [record](Radiance) apart from its lane (which takes the next path
//! at once) until the last of them is traced. Each record holds two sums:
//! what the path found itself (emission) and what its unblocked light
//! samples add, each in path order (the queue is first in, first out); the
//! sample is their sum, as in the scalar loop (`integrator::li`), so both
//! loops still give every sample the same value.

use crate::render::film::{add_diff, Accum};
use glam::Vec3;

/// Shadow rays waiting: fewer than a vector (≤ 15) between iterations, plus
/// at most a vector from one iteration.
pub(super) const QUEUE: usize = 32;
/// Records: one per lane (16) and one per ended path still waiting for a
/// shadow ray (each has a queue entry, so fewer than [`QUEUE`]).
const RECORDS: usize = 64;

/// The shadow rays waiting, oldest first: origin, segment to the light
/// (t in (0, 1)), the light's primitive (not an occluder), the radiance an
/// unblocked ray adds, and the record it adds to.
pub(super) struct Queue {
    pub len: usize,
    pub o: [[f32; QUEUE]; 3],
    pub d: [[f32; QUEUE]; 3],
    pub skip: [u32; QUEUE],
    add: [[f32; QUEUE]; 3],
    rec: [u8; QUEUE],
}

impl Queue {
    pub fn new() -> Self {
        Queue {
            len: 0,
            o: [[0.0; QUEUE]; 3],
            d: [[0.0; QUEUE]; 3],
            skip: [0; QUEUE],
            add: [[0.0; QUEUE]; 3],
            rec: [0; QUEUE],
        }
    }

    /// Drops the `count` (at most a vector, 16) oldest entries.
    #[inline(always)]
    fn drop_front(&mut self, count: usize) {
        assert!(count <= 16 && count <= self.len);
        // What remains is under a vector: a copy of a fixed sixteen
        // entries moves it (and whatever lies past it) in a few vector
        // moves, where a copy of its own length was a call per array.
        const KEEP: usize = QUEUE - 16;
        let rest = count..count + KEEP;
        for a in self.o.iter_mut().chain(&mut self.d).chain(&mut self.add) {
            a.copy_within(rest.clone(), 0);
        }
        self.skip.copy_within(rest.clone(), 0);
        self.rec.copy_within(rest, 0);
        self.len -= count;
    }
}

/// Where finished samples go: the chunk's pixels, and their differences of
/// group sums when the render is grouped.
pub(super) struct Sink<'a> {
    pub acc: &'a mut [Accum],
    pub diff: &'a mut [[f32; 3]],
    /// Samples per pixel in this tile, and the first one's index.
    pub n: u32,
    pub s0: u32,
    pub grouped: bool,
    /// Samples dropped as non-finite.
    pub bad: u64,
}

impl Sink<'_> {
    /// Sample `item` of the tile (pixel · n + sample) is `v`.
    #[inline(always)]
    fn add(&mut self, item: u32, v: Vec3) {
        if v.is_finite() {
            let i = (item / self.n) as usize;
            self.acc[i].add(v);
            if self.grouped {
                add_diff(&mut self.diff[i], self.s0 + item % self.n, v);
            }
        } else {
            self.bad += 1;
        }
    }
}

/// The paths' radiance in records: each lane's current path has one, and
/// so has every ended path that still waits for a shadow ray.
pub(super) struct Radiance {
    /// Each lane's record.
    lane: [u8; 16],
    /// The tile item of each record's path.
    item: [u32; RECORDS],
    /// What the path's unblocked light samples added.
    light: [Vec3; RECORDS],
    /// What the path found itself, once it ended.
    path: [Vec3; RECORDS],
    /// Its shadow rays still in the queue.
    pending: [u32; RECORDS],
    /// Records of ended paths (bit r), and records free to take.
    ended: u64,
    free: u64,
}

impl Radiance {
    pub fn new() -> Self {
        Radiance {
            lane: std::array::from_fn(|l| l as u8),
            item: [0; RECORDS],
            light: [Vec3::ZERO; RECORDS],
            path: [Vec3::ZERO; RECORDS],
            pending: [0; RECORDS],
            ended: 0,
            free: !0u64 << 16,
        }
    }

    /// Whether no ended path waits for a shadow ray.
    pub fn all_given(&self) -> bool {
        self.ended == 0
    }

    /// Lane `l` starts the path of tile item `item`.
    #[inline(always)]
    pub fn start(&mut self, l: usize, item: u32) {
        self.item[self.lane[l] as usize] = item;
    }

    /// Lane `l`'s path took a light sample: a shadow ray from `o` along
    /// `d` that adds `add` unless something but `skip` blocks it.
    #[inline(always)]
    pub fn push(&mut self, q: &mut Queue, l: usize, o: Vec3, d: Vec3, skip: u32, add: Vec3) {
        let i = q.len;
        debug_assert!(i < QUEUE, "the queue is traced before it fills");
        for (axis, (a, (b, c))) in o
            .to_array()
            .into_iter()
            .zip(d.to_array().into_iter().zip(add.to_array()))
            .enumerate()
        {
            q.o[axis][i] = a;
            q.d[axis][i] = b;
            q.add[axis][i] = c;
        }
        q.skip[i] = skip;
        let r = self.lane[l];
        q.rec[i] = r;
        self.pending[r as usize] += 1;
        q.len += 1;
    }

    /// Lane `l`'s path ended having found `v` itself: the sample goes to
    /// the sink now, or when its last shadow ray is traced; the lane takes
    /// a fresh record for its next path.
    #[inline(always)]
    pub fn end(&mut self, l: usize, v: Vec3, sink: &mut Sink) {
        let r = self.lane[l] as usize;
        if self.pending[r] == 0 {
            sink.add(self.item[r], v + self.light[r]);
            self.light[r] = Vec3::ZERO;
            return;
        }
        self.path[r] = v;
        self.ended |= 1 << r;
        let fresh = self.free.trailing_zeros() as usize;
        assert!(fresh < RECORDS, "a record for every waiting path");
        self.free &= !(1 << fresh);
        self.lane[l] = fresh as u8;
    }

    /// The `count` oldest shadow rays were traced (bit i of `lit`: entry i
    /// is unblocked): their radiance is added, and paths with nothing left
    /// to wait for go to the sink.
    #[inline(always)]
    pub fn resolve(&mut self, q: &mut Queue, count: usize, lit: u32, sink: &mut Sink) {
        for i in 0..count {
            let r = q.rec[i] as usize;
            if lit & (1 << i) != 0 {
                self.light[r] += Vec3::new(q.add[0][i], q.add[1][i], q.add[2][i]);
            }
            self.pending[r] -= 1;
            if self.pending[r] == 0 && self.ended & (1 << r) != 0 {
                sink.add(self.item[r], self.path[r] + self.light[r]);
                self.light[r] = Vec3::ZERO;
                self.ended &= !(1 << r);
                self.free |= 1 << r;
            }
        }
        q.drop_front(count);
    }
}
