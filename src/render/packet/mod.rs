//! The packet path tracer: eight (AVX2) or sixteen (AVX-512) paths at once,
//! their state in lanes, every step between ray queries — camera rays,
//! hit points, emission and its MIS weight, light sampling, the BSDF,
//! roulette, ray spawning, and the samplers' random numbers — computed for
//! all lanes in a few vector instructions without a branch per path. Every
//! lane's ray is tested against the accel's flat list at once (`flat`: a
//! small scene's every triangle, a larger one's largest, such as a room's
//! walls); only the lanes whose rays enter the tree's box before their flat
//! hit then search the tree, one lane at a time (incoherent rays gain
//! little from packets there; Embree falls back to single rays for them
//! too).
//! A lane whose path ends takes the next sample of the tile, so the lanes
//! stay full until the tile's last samples. Shadow rays, which only some
//! lanes cast at a vertex, wait in a queue and are traced a full vector at
//! a time (`shadows`).
//!
//! It models what most scenes are and nothing more: Lambertian materials
//! without textures, triangles with flat normals, area lights made of
//! triangles and no environment (a Cornell box, a mesh under a ceiling
//! light), with the independent or Sobol sampler and any strategy but
//! `uniform`.
//! [`PacketScene::new`] says whether a render qualifies; any other renders
//! with the scalar loop (`integrator::li`), which is the reference this loop
//! follows: fed the same random numbers, a lane takes the path the scalar
//! loop takes, with the same arithmetic in the same order (tested in
//! `tests` below).

mod flat;
mod shadows;

use super::accel::LANES;
use super::film::Accum;
use super::geometry::gamma;
use super::integrator::{Counters, Strategy};
use super::light::{Emitter, Light};
use super::material::Bsdf;
use super::sampler::lanes::LaneSampler;
use super::sampler::{Independent, Sampler, Sobol};
use super::simd::{Float, Mask, Simd, Uint, V3};
use super::tile::Kernel;
use super::warp::lanes as warp;
use super::{camera::Projection, geometry::Ray, Scene, Settings, CHUNK};
use super::{ControlVariate, SamplerKind};
use glam::Vec3;
use shadows::{Queue, Radiance, Sink, QUEUE};

const COSINE: u8 = Strategy::Cosine.id();
const LIGHT: u8 = Strategy::Light.id();
const MIS: u8 = Strategy::Mis.id();

/// The scene as the packet loop reads it: flat arrays it reads lane by lane
/// (by [`Table`] where it can).
pub(super) struct PacketScene<'a> {
    /// The accel's triangle packs as words (see `Accel::pack_words`): what
    /// a hit's vertices and primitive are read from.
    words: &'a [f32],
    /// The mixed seed the lane sampler starts from: the scalar sampler's.
    sampler_seed: u64,
    /// The flat list (a small scene's every triangle, a larger one's
    /// largest), which every lane's ray tests at once (`flat`); None when
    /// it is empty.
    flat: Option<flat::FlatList<'a>>,
    /// The box around the tree past the flat list, if there is one: the
    /// lanes whose rays enter it before their flat hit search the tree one
    /// by one.
    tree: Option<Bounds>,
    /// Each primitive's shape.
    prim_shape: ShapeOf,
    /// Per shape: albedo (0 without material), whether it has a material
    /// (1) or ends the path (0), whether it is a light (1), its emitted
    /// radiance, and its light's probability and area (for the light's pdf
    /// of a direction that found it).
    albedo: [Table; 3],
    has_material: Table,
    is_light: Table,
    le: [Table; 3],
    light_pmf: Table,
    light_area: Table,
    /// Light pieces (emitting triangles): the alias table over them, and
    /// each one's vertices, unit normal, radiance, pdf factor pmf / area
    /// of its light, and primitive.
    alias_prob: Table,
    alias: Table,
    piece_v: [[Table; 3]; 3],
    piece_n: [Table; 3],
    piece_le: [Table; 3],
    piece_area: Table,
    piece_pmf: Table,
    piece_prim: Table,
}

/// A table the loop reads lane by lane (`table[idx]` per lane). A small
/// scene's (up to a vector's lanes: the Cornell box has 8 shapes and 2
/// light pieces) is read by one permute of the vector that holds it;
/// a larger one by a gather, which loads lane by lane.
struct Table {
    words: Vec<u32>,
    /// The first sixteen words, zero past the end: the vector a permute
    /// reads.
    head: [u32; 16],
}

impl Table {
    fn new(words: Vec<u32>) -> Self {
        let mut head = [0; 16];
        let n = words.len().min(16);
        head[..n].copy_from_slice(&words[..n]);
        Table { words, head }
    }

    fn from_f32(values: &[f32]) -> Self {
        Table::new(values.iter().map(|v| v.to_bits()).collect())
    }

    fn len(&self) -> usize {
        self.words.len()
    }

    fn is_empty(&self) -> bool {
        self.words.is_empty()
    }

    /// `self[idx]` per lane.
    ///
    /// # Safety
    /// Every lane of `idx` must index within the table.
    #[inline(always)]
    unsafe fn get<S: Simd>(&self, idx: S::U) -> S::U {
        if self.words.len() <= S::W {
            idx.permute(S::U::load(&self.head[..S::W]))
        } else {
            idx.gather(&self.words)
        }
    }

    /// `self[idx]` per lane, of a table of f32.
    ///
    /// # Safety
    /// Every lane of `idx` must index within the table.
    #[inline(always)]
    unsafe fn get_f32<S: Simd>(&self, idx: S::U) -> S::F {
        S::F::from_bits(self.get::<S>(idx))
    }
}

impl<'a> PacketScene<'a> {
    /// The packet form of `scene` for `settings`, or None when the render has
    /// anything the packet loop does not model (see the module doc).
    pub fn new(scene: &'a Scene, settings: &Settings) -> Option<Self> {
        if !matches!(
            settings.sampler,
            SamplerKind::Independent | SamplerKind::Sobol
        ) || settings.strategy == Strategy::Uniform
            || settings.control_variate != ControlVariate::None
            || scene.lights.environment.is_some()
            || scene.accel.has_analytic()
            || scene.tris.iter().any(|t| t.normals.is_some())
            || scene
                .materials
                .iter()
                .any(|m| !m.is_plain() || !m.is_lambert())
            || scene.shapes.iter().any(|s| s.emission_texture.is_some())
            // Lanes that hit nothing read the first triangle (masked out).
            || scene.accel.pack_words().is_empty()
        {
            return None;
        }
        let (pieces, alias) = scene.lights.pieces();
        let mut piece_v: [[Vec<f32>; 3]; 3] = Default::default();
        let mut piece_n: [Vec<f32>; 3] = Default::default();
        let mut piece_le: [Vec<f32>; 3] = Default::default();
        let (mut piece_area, mut piece_pmf, mut piece_prim) = (Vec::new(), Vec::new(), Vec::new());
        for &(light, tri) in pieces {
            let Light::Area {
                emitter:
                    Emitter::Triangles {
                        tris,
                        normals,
                        area,
                        prims,
                    },
                le,
                ..
            } = &scene.lights.list[light as usize]
            else {
                return None;
            };
            let t = tri as usize;
            for (v, coords) in piece_v.iter_mut().enumerate() {
                for (axis, c) in coords.iter_mut().enumerate() {
                    c.push(tris[t][v][axis]);
                }
            }
            for axis in 0..3 {
                piece_n[axis].push(normals[t][axis]);
                piece_le[axis].push(le[axis]);
            }
            piece_area.push(*area);
            piece_pmf.push(scene.lights.pmf(light));
            piece_prim.push(prims[t]);
        }
        let mut albedo: [Vec<f32>; 3] = Default::default();
        let mut le: [Vec<f32>; 3] = Default::default();
        let (mut has_material, mut is_light) = (Vec::new(), Vec::new());
        let (mut light_pmf, mut light_area) = (Vec::new(), Vec::new());
        for shape in &scene.shapes {
            let a = match shape.material {
                Some(m) => match scene.materials[m as usize].bsdf {
                    Bsdf::Lambert(l) => l.albedo,
                    _ => return None,
                },
                None => Vec3::ZERO,
            };
            for axis in 0..3 {
                albedo[axis].push(a[axis]);
                le[axis].push(shape.emission[axis]);
            }
            has_material.push(shape.material.is_some() as u32);
            is_light.push(shape.light.is_some() as u32);
            let (pmf, area) = match shape.light {
                Some(l) => match &scene.lights.list[l as usize] {
                    Light::Area {
                        emitter: Emitter::Triangles { area, .. },
                        ..
                    } => (scene.lights.pmf(l), *area),
                    _ => return None,
                },
                None => (0.0, 0.0),
            };
            light_pmf.push(pmf);
            light_area.push(area);
        }
        let words = scene.accel.pack_words();
        let prim_shape: Vec<u32> = (0..scene.accel.len() as u32)
            .map(|p| {
                scene
                    .accel
                    .tri_id(p)
                    .map_or(0, |t| scene.tris[t as usize].shape)
            })
            .collect();
        let (alias_prob, alias) = alias.tables();
        let f = |v: Vec<f32>| Table::from_f32(&v);
        let f3 = |v: [Vec<f32>; 3]| v.map(f);
        Some(PacketScene {
            words,
            sampler_seed: lane_seed(settings),
            flat: Some(scene.accel.flat_packs()?)
                .filter(|p| !p.is_empty())
                .map(|p| {
                    let accel = &scene.accel;
                    flat::FlatList::new(
                        p,
                        |k| accel.boxed_lanes(k),
                        accel.flat_boxes(),
                        accel.flat_planes(),
                    )
                }),
            tree: scene.accel.tree_bounds().map(|(lo, hi)| Bounds { lo, hi }),
            prim_shape: ShapeOf::new(prim_shape),
            albedo: f3(albedo),
            has_material: Table::new(has_material),
            is_light: Table::new(is_light),
            le: f3(le),
            light_pmf: f(light_pmf),
            light_area: f(light_area),
            alias_prob: Table::from_f32(alias_prob),
            alias: Table::new(alias.to_vec()),
            piece_v: piece_v.map(f3),
            piece_n: f3(piece_n),
            piece_le: f3(piece_le),
            piece_area: f(piece_area),
            piece_pmf: f(piece_pmf),
            piece_prim: Table::new(piece_prim),
        })
    }
}

/// The mixed seed the scalar sampler of this kind derives from the render's
/// seed: the lanes must start from the same.
fn lane_seed(settings: &Settings) -> u64 {
    match settings.sampler {
        SamplerKind::Independent => Independent::new(settings.seed, 0).seed_key(),
        SamplerKind::Sobol => Sobol::new(settings.seed, 0).seed_key(),
        _ => unreachable!("the packet loop models the independent and Sobol samplers"),
    }
}

/// `table[idx]` per lane for three tables of f32.
///
/// # Safety
/// Every lane of `idx` must index within all three tables.
#[inline(always)]
unsafe fn get3<S: Simd>(tables: &[Table; 3], idx: S::U) -> V3<S::F> {
    V3::new(
        tables[0].get_f32::<S>(idx),
        tables[1].get_f32::<S>(idx),
        tables[2].get_f32::<S>(idx),
    )
}

/// [`super::geometry::spawn_origin`] for lanes, with the same arithmetic.
#[inline(always)]
fn spawn_origin<S: Simd>(p: V3<S::F>, p_err: V3<S::F>, n: V3<S::F>, w: V3<S::F>) -> V3<S::F> {
    let d = n.abs().dot(p_err);
    let offset = n.scale(d);
    let offset = V3::select(w.dot(n).lt(S::F::zero()), -offset, offset);
    let po = p + offset;
    V3::new(
        round_away::<S>(po.x, offset.x),
        round_away::<S>(po.y, offset.y),
        round_away::<S>(po.z, offset.z),
    )
}

/// `q` rounded one float further in the direction of `o`'s sign.
#[inline(always)]
fn round_away<S: Simd>(q: S::F, o: S::F) -> S::F {
    let up = next_up::<S>(q);
    let down = -next_up::<S>(-q);
    S::F::select(
        o.gt(S::F::zero()),
        up,
        S::F::select(o.lt(S::F::zero()), down, q),
    )
}

/// The shape of each primitive. The builder gives a shape's triangles
/// together, so a scene of few shapes is a few runs of primitives: then a
/// lane's shape is found by comparing its primitive with the runs' starts,
/// not read from a table with an entry per primitive (a million of them
/// for a large mesh, where that read misses the cache).
enum ShapeOf {
    /// The first primitive of every run but the first, and each run's shape.
    Runs {
        starts: Vec<u32>,
        shapes: Table,
    },
    Table(Table),
}

impl ShapeOf {
    fn new(prim_shape: Vec<u32>) -> Self {
        let mut starts = Vec::new();
        let mut shapes = prim_shape.first().map_or(vec![], |&s| vec![s]);
        for (i, w) in prim_shape.windows(2).enumerate() {
            if w[1] != w[0] {
                starts.push(i as u32 + 1);
                shapes.push(w[1]);
            }
        }
        // A run's index must be a permute's (see `Table::get`).
        if shapes.len() <= 8 {
            ShapeOf::Runs {
                starts,
                shapes: Table::new(shapes),
            }
        } else {
            ShapeOf::Table(Table::new(prim_shape))
        }
    }

    /// The shape of each lane's primitive.
    ///
    /// # Safety
    /// Every lane of `prim` must be a primitive of the scene.
    #[inline(always)]
    unsafe fn get<S: Simd>(&self, prim: S::U) -> S::U {
        match self {
            ShapeOf::Runs { starts, shapes } => {
                let mut run = S::U::splat(0);
                for &s in starts {
                    run =
                        run + S::U::select(prim.lt(S::U::splat(s)), S::U::splat(0), S::U::splat(1));
                }
                shapes.get::<S>(run)
            }
            ShapeOf::Table(t) => t.get::<S>(prim),
        }
    }
}

/// Vertex `v` of each lane's triangle, gathered from the accel's packs
/// (`word`: the word of each lane's first coordinate).
///
/// # Safety
/// Every lane's `word` must be a triangle's first coordinate in `words`.
#[inline(always)]
unsafe fn vertex<S: Simd>(words: &[f32], word: S::U, v: u32) -> V3<S::F> {
    let x = word + S::U::splat(24 * v);
    V3::new(
        x.gather_f32(words),
        (x + S::U::splat(8)).gather_f32(words),
        (x + S::U::splat(16)).gather_f32(words),
    )
}

/// A box the lanes' rays are tested against: its minima and maxima.
struct Bounds {
    lo: [f32; 3],
    hi: [f32; 3],
}

impl Bounds {
    /// The lanes whose ray o + t·d meets the box for some t in [0, t_max]:
    /// a slab test, widened at both ends by 2⁻¹⁰ of the distances, so that
    /// its rounding never turns away a ray that the tree's own box tests
    /// let in (they compute the same distances another way).
    #[inline(always)]
    fn enters<S: Simd>(&self, o: V3<S::F>, d: V3<S::F>, t_max: S::F) -> S::M {
        let (tiny, slack) = (S::F::splat(1e-30), S::F::splat(1.0 / 1024.0));
        let mut near = S::F::splat(f32::NEG_INFINITY);
        let mut far = S::F::splat(f32::INFINITY);
        for (axis, (oa, da)) in [(o.x, d.x), (o.y, d.y), (o.z, d.z)].into_iter().enumerate() {
            // A zero component would give 0·∞ = NaN on a face through the
            // origin; a tiny one keeps every distance finite or ±∞.
            let da = S::F::select(da.abs().lt(tiny), tiny.copysign(da), da);
            let inv = S::F::splat(1.0) / da;
            let a = (S::F::splat(self.lo[axis]) - oa) * inv;
            let b = (S::F::splat(self.hi[axis]) - oa) * inv;
            near = near.max(a.min(b));
            far = far.min(a.max(b));
        }
        let near = near - near.abs() * slack;
        let far = far + far.abs() * slack;
        near.le(far) & far.ge(S::F::zero()) & near.le(t_max + t_max * slack)
    }
}

/// [`super::geometry::next_up`] for lanes.
#[inline(always)]
fn next_up<S: Simd>(v: S::F) -> S::F {
    let zero = S::F::zero();
    let v0 = S::F::select(v.eq(zero), zero, v);
    let bits = v0.to_bits();
    let one = S::U::splat(1);
    let stepped = S::F::from_bits(S::U::select(v0.ge(zero), bits + one, bits - one));
    S::F::select(v0.eq(S::F::splat(f32::INFINITY)), v0, stepped)
}

/// [`super::warp::power_heuristic`] for lanes.
#[inline(always)]
fn power_heuristic<S: Simd>(a: S::F, b: S::F) -> S::F {
    let (a2, b2) = (a * a, b * b);
    let sum = a2 + b2;
    let zero = S::F::zero();
    let w = a2 / S::F::select(sum.eq(zero), S::F::splat(1.0), sum);
    S::F::select(
        a2.eq(S::F::splat(f32::INFINITY)),
        S::F::splat(1.0),
        S::F::select(sum.eq(zero), zero, w),
    )
}

/// Duff et al.'s branchless orthonormal frame around `n`: its s and t axes.
#[inline(always)]
fn frame<S: Simd>(n: V3<S::F>) -> (V3<S::F>, V3<S::F>) {
    let one = S::F::splat(1.0);
    let sign = one.copysign(n.z);
    let a = -one / (sign + n.z);
    let b = n.x * n.y * a;
    let s = V3::new(one + sign * n.x * n.x * a, sign * b, -sign * n.x);
    let t = V3::new(b, sign + n.y * n.y * a, -n.y);
    (s, t)
}

/// What the lanes' paths are.
struct Paths<S: Simd> {
    active: S::M,
    o: V3<S::F>,
    d: V3<S::F>,
    beta: V3<S::F>,
    l: V3<S::F>,
    pdf_dir: S::F,
    prev_p: V3<S::F>,
    specular: S::M,
    depth: S::U,
}

/// Samples `s0..s0 + n` of every pixel of chunk `ci` (the pixels `acc`),
/// `S::W` paths at a time. Returns the samples dropped as non-finite.
// The tile function's arguments plus the scene it reads: a struct would
// only rename them.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
pub(super) fn tile<S: Simd, L: LaneSampler<S>, const ST: u8>(
    k: &Kernel,
    ps: &PacketScene,
    ci: usize,
    acc: &mut [Accum],
    diff: &mut [[f32; 3]],
    s0: u32,
    n: u32,
    c: &mut Counters,
) -> u64 {
    let w_lanes = S::W;
    let grouped = k.grouped;
    let all = if w_lanes == 32 {
        u32::MAX
    } else {
        (1u32 << w_lanes) - 1
    };
    let splat = S::F::splat;
    let usplat = S::U::splat;
    let scene = k.scene;
    let cam = &k.camera;
    let (width, height) = (cam.width as f32, cam.height as f32);
    let items = acc.len() as u32 * n;
    let base_pixel = (ci * CHUNK) as u32;
    let mut next_item = 0u32;
    let mut sampler = L::new(ps.sampler_seed);
    let mut sink = Sink {
        acc,
        diff,
        n,
        s0,
        grouped,
        bad: 0,
    };
    let (mut queue, mut radiance) = (Queue::new(), Radiance::new());
    let mut p = Paths::<S> {
        active: S::M::splat(false),
        o: V3::zero(),
        d: V3::zero(),
        beta: V3::zero(),
        l: V3::zero(),
        pdf_dir: S::F::zero(),
        prev_p: V3::zero(),
        specular: S::M::splat(false),
        depth: usplat(0),
    };
    let max_depth = k.params.max_depth;
    let rr_depth = k.params.rr_depth;
    let inv_pi = splat(std::f32::consts::FRAC_1_PI);
    // Per-lane scratch for the ray queries.
    let mut lane = [[0.0f32; 16]; 7];
    let (mut b1s, mut b2s) = ([0.0f32; 16], [0.0f32; 16]);
    let mut words = [0u32; 16];
    loop {
        // Lanes whose path ended take the next samples of the tile.
        let free = all & !p.active.bits();
        if free != 0 && next_item < items {
            let (mut pixel, mut index) = ([0u32; 16], [0u32; 16]);
            let (mut fx, mut fy) = ([0.0f32; 16], [0.0f32; 16]);
            let mut fresh = 0u32;
            let mut bits = free;
            while bits != 0 && next_item < items {
                let l = bits.trailing_zeros() as usize;
                bits &= bits - 1;
                radiance.start(l, next_item);
                let px = base_pixel + next_item / n;
                let s = s0 + next_item % n;
                (pixel[l], index[l]) = if grouped {
                    super::sampler::randomized_stream(px, s)
                } else {
                    (px, s)
                };
                fx[l] = (px % cam.width) as f32;
                fy[l] = (px / cam.width) as f32;
                next_item += 1;
                fresh |= 1 << l;
            }
            sampler.start(fresh, &pixel, &index);
            let [u0, u1] = sampler.dims2(usplat(super::sampler::dims::PIXEL));
            let film_x = S::F::load(&fx) + u0;
            let film_y = S::F::load(&fy) + u1;
            let nx = splat(2.0) * film_x / splat(width) - splat(1.0);
            let ny = splat(1.0) - splat(2.0) * film_y / splat(height);
            let (o, d) = match cam.projection {
                Projection::Perspective { tan_half } => {
                    let aspect = width / height;
                    let d = V3::splat(cam.forward)
                        + V3::splat(cam.right).scale(nx * splat(tan_half) * splat(aspect))
                        + V3::splat(cam.up).scale(ny * splat(tan_half));
                    (V3::splat(cam.origin), d.normalize())
                }
                Projection::Orthographic { extent } => {
                    let o = V3::splat(cam.origin)
                        + V3::splat(cam.right).scale(splat(0.5) * nx * splat(extent.x))
                        + V3::splat(cam.up).scale(splat(0.5) * ny * splat(extent.y));
                    (o, V3::splat(cam.forward))
                }
            };
            let f = S::M::from_bits(fresh);
            p.o = V3::select(f, o, p.o);
            p.d = V3::select(f, d, p.d);
            p.beta = V3::select(f, V3::splat(Vec3::ONE), p.beta);
            p.l = V3::select(f, V3::zero(), p.l);
            p.pdf_dir = S::F::select(f, S::F::zero(), p.pdf_dir);
            p.prev_p = V3::select(f, p.o, p.prev_p);
            p.specular = p.specular | f;
            p.depth = S::U::select(f, usplat(0), p.depth);
            p.active = p.active | f;
        }
        let active = p.active.bits();
        if active == 0 {
            break;
        }

        // Closest hits: all lanes at once in the flat list, then lane by
        // lane in the tree for the rays that enter its box before their
        // flat hit.
        c.rays += active.count_ones() as u64;
        let (mut hit, mut word, mut b1, mut b2, t) = match &ps.flat {
            Some(list) => {
                let h = flat::closest::<S>(list, p.o, p.d, p.active);
                (h.hit, h.word, h.b1, h.b2, h.t)
            }
            None => (
                S::M::splat(false),
                usplat(0),
                S::F::zero(),
                S::F::zero(),
                splat(f32::INFINITY),
            ),
        };
        let search = match &ps.tree {
            Some(b) => (p.active & b.enters::<S>(p.o, p.d, t)).bits(),
            None => 0,
        };
        if search != 0 {
            for (v, out) in [p.o.x, p.o.y, p.o.z, p.d.x, p.d.y, p.d.z, t]
                .into_iter()
                .zip(lane.iter_mut())
            {
                v.store(out);
            }
            word.store(&mut words);
            b1.store(&mut b1s);
            b2.store(&mut b2s);
            let mut hit_bits = hit.bits();
            let mut bits = search;
            while bits != 0 {
                let l = bits.trailing_zeros() as usize;
                bits &= bits - 1;
                let ray = Ray {
                    o: Vec3::new(lane[0][l], lane[1][l], lane[2][l]),
                    d: Vec3::new(lane[3][l], lane[4][l], lane[5][l]),
                    t_max: lane[6][l],
                };
                if let Some(h) = scene.accel.intersect_tree(&ray) {
                    hit_bits |= 1 << l;
                    words[l] = h.word;
                    b1s[l] = h.b1;
                    b2s[l] = h.b2;
                }
            }
            hit = S::M::from_bits(hit_bits);
            word = S::U::load(&words);
            b1 = S::F::load(&b1s);
            b2 = S::F::load(&b2s);
        }
        // Lanes that hit nothing read the first pack's first triangle
        // (masked out below).
        let word = S::U::select(hit, word, usplat(0));

        // The hit points: vertices and primitive gathered from the packs,
        // where the ray query just found them.
        // SAFETY: `word` is a triangle's first word in every lane, and a
        // pack's ten words per lane lie within `words`.
        let (p0, p1, p2) = unsafe {
            (
                vertex::<S>(ps.words, word, 0),
                vertex::<S>(ps.words, word, 1),
                vertex::<S>(ps.words, word, 2),
            )
        };
        let prim = unsafe { (word + usplat(9 * LANES as u32)).gather_f32(ps.words) }.to_bits();
        let b0 = splat(1.0) - b1 - b2;
        let pos = p0.scale(b0) + p1.scale(b1) + p2.scale(b2);
        let p_err =
            (p0.scale(b0).abs() + p1.scale(b1).abs() + p2.scale(b2).abs()).scale(splat(gamma(7)));
        let cross = (p1 - p0).cross(p2 - p0);
        let len = cross.length_squared().sqrt();
        let ng_ok = len.gt(S::F::zero()) & len.is_finite();
        let ng = V3::select(
            ng_ok,
            cross.scale(splat(1.0) / len),
            V3::new(S::F::zero(), S::F::zero(), splat(1.0)),
        );
        let wo = -p.d;
        let cos_o = wo.dot(ng);
        let front = cos_o.gt(S::F::zero());
        // SAFETY: every primitive has a shape.
        let shape = unsafe { ps.prim_shape.get::<S>(prim) };

        // Emission found by the path, weighted against light sampling.
        let emits = hit & front & unsafe { ps.is_light.get::<S>(shape) }.eq(usplat(1));
        if emits.any() {
            let le = unsafe { get3::<S>(&ps.le, shape) };
            let w = match ST {
                LIGHT => S::F::zero(),
                MIS => {
                    let dist2 = (pos - p.prev_p).length_squared();
                    let cos_l = p.d.dot(ng).abs();
                    let pmf = unsafe { ps.light_pmf.get_f32::<S>(shape) };
                    let area = unsafe { ps.light_area.get_f32::<S>(shape) };
                    let pdf_light = S::F::select(
                        cos_l.eq(S::F::zero()),
                        S::F::zero(),
                        pmf * (dist2 / (cos_l * area)),
                    );
                    power_heuristic::<S>(p.pdf_dir, pdf_light)
                }
                _ => splat(1.0),
            };
            let w = S::F::select(p.specular, splat(1.0), w);
            let add = p.beta.mul_elem(le).scale(w);
            p.l = V3::select(emits, p.l + add, p.l);
        }

        // Which paths go on: a front face with a material, below the depth.
        let below = p.depth.lt(usplat(max_depth));
        let has_mat = unsafe { ps.has_material.get::<S>(shape) }.eq(usplat(1));
        let go = hit & front & below & has_mat;
        let albedo = unsafe { get3::<S>(&ps.albedo, shape) };
        let (fs, ft) = frame::<S>(ng);
        let depth8 = p.depth * usplat(8);
        let [ua0, ua1, ua2, ua3] = sampler.dims4(usplat(4) + depth8);
        let [ub0, ub1] = sampler.dims2(usplat(8) + depth8);

        // Next-event estimation.
        if (ST == LIGHT || ST == MIS) && go.any() && !ps.piece_pmf.is_empty() {
            // The piece, by the alias table.
            let pieces = ps.alias.len() as u32;
            let x = ub0 * splat(pieces as f32);
            let trunc = x.to_u32();
            let last = usplat(pieces - 1);
            let bucket = S::U::select(trunc.lt(last), trunc, last);
            let frac = x - bucket.to_f32();
            let keep = frac.lt(unsafe { ps.alias_prob.get_f32::<S>(bucket) });
            let other = unsafe { ps.alias.get::<S>(bucket) };
            let piece = S::U::select(keep, bucket, other);
            let (v0, v1, v2) = unsafe {
                (
                    get3::<S>(&ps.piece_v[0], piece),
                    get3::<S>(&ps.piece_v[1], piece),
                    get3::<S>(&ps.piece_v[2], piece),
                )
            };
            let (c1, c2) = warp::uniform_triangle(ua0, ua1);
            let c0 = splat(1.0) - c1 - c2;
            let y = v0.scale(c0) + v1.scale(c1) + v2.scale(c2);
            let y_err = (v0.scale(c0).abs() + v1.scale(c1).abs() + v2.scale(c2).abs())
                .scale(splat(gamma(7)));
            let ny = unsafe { get3::<S>(&ps.piece_n, piece) };
            let dv = y - pos;
            let dist2 = dv.length_squared();
            let dist = dist2.sqrt();
            let wi = V3::new(dv.x / dist, dv.y / dist, dv.z / dist);
            let cos_l = -wi.dot(ny);
            let area = unsafe { ps.piece_area.get_f32::<S>(piece) };
            let pmf = unsafe { ps.piece_pmf.get_f32::<S>(piece) };
            let pdf = dist2 / (cos_l * area) * pmf;
            let cos_i = wi.dot(ng);
            let f = albedo.scale(inv_pi * cos_i);
            let f_nonzero = !(f.x.eq(S::F::zero()) & f.y.eq(S::F::zero()) & f.z.eq(S::F::zero()));
            let valid = go
                & dist2.gt(S::F::zero())
                & cos_l.gt(S::F::zero())
                & pdf.gt(S::F::zero())
                & pdf.is_finite()
                & cos_i.gt(S::F::zero())
                & f_nonzero;
            if valid.any() {
                let target = spawn_origin::<S>(y, y_err, ny, -wi);
                let o = spawn_origin::<S>(pos, p_err, ng, wi);
                let sd = target - o;
                let prim_l = unsafe { ps.piece_prim.get::<S>(piece) };
                c.shadow_rays += valid.bits().count_ones() as u64;
                let w = if ST == MIS {
                    power_heuristic::<S>(pdf, cos_i.max(S::F::zero()) * inv_pi)
                } else {
                    splat(1.0)
                };
                let le = unsafe { get3::<S>(&ps.piece_le, piece) };
                let add = p.beta.mul_elem(f).mul_elem(le).scale(w / pdf);
                // The shadow rays wait in the queue, traced a vector at a
                // time (`shadows`).
                let mut sh = [[0.0f32; 16]; 9];
                for (v, out) in [o.x, o.y, o.z, sd.x, sd.y, sd.z, add.x, add.y, add.z]
                    .into_iter()
                    .zip(sh.iter_mut())
                {
                    v.store(out);
                }
                let mut skip = [0u32; 16];
                prim_l.store(&mut skip);
                let mut bits = valid.bits();
                while bits != 0 {
                    let l = bits.trailing_zeros() as usize;
                    bits &= bits - 1;
                    let lane3 = |k: usize| Vec3::new(sh[k][l], sh[k + 1][l], sh[k + 2][l]);
                    radiance.push(&mut queue, l, lane3(0), lane3(3), skip[l], lane3(6));
                }
                if queue.len >= w_lanes {
                    trace_shadows::<S>(ps, scene, &mut queue, &mut radiance, &mut sink, w_lanes);
                }
            }
        }

        // The next direction: cosine-weighted (the Lambertian BSDF's own).
        let wl = warp::cosine_hemisphere(ua2, ua3);
        let pdf = wl.z.max(S::F::zero()) * inv_pi;
        let weight = if ST == COSINE {
            // eval / pdf, as the scalar loop divides for `cosine`.
            let f = inv_pi * wl.z;
            V3::new(albedo.x * f / pdf, albedo.y * f / pdf, albedo.z * f / pdf)
        } else {
            albedo
        };
        let wi = (fs.scale(wl.x) + ft.scale(wl.y) + ng.scale(wl.z)).normalize();
        let zero_w =
            weight.x.eq(S::F::zero()) & weight.y.eq(S::F::zero()) & weight.z.eq(S::F::zero());
        let (a, b) = (wi.dot(ng).gt(S::F::zero()), wl.z.gt(S::F::zero()));
        let same_side = (a & b) | (!a & !b);
        let mut cont = go & pdf.gt(S::F::zero()) & !zero_w & same_side;
        let beta = p.beta.mul_elem(weight);
        let mut beta = V3::select(cont, beta, p.beta);
        if let Some(rr) = rr_depth {
            let roulette = cont & !p.depth.lt(usplat(rr));
            if roulette.any() {
                let q = beta.max_element().min(splat(0.95));
                let survive = ub1.lt(q);
                cont = cont & (!roulette | survive);
                let scaled = V3::new(beta.x / q, beta.y / q, beta.z / q);
                beta = V3::select(roulette & survive, scaled, beta);
            }
        }
        p.beta = beta;
        p.pdf_dir = S::F::select(cont, pdf, p.pdf_dir);
        p.specular = p.specular & !cont;
        p.prev_p = V3::select(cont, pos, p.prev_p);
        p.depth = S::U::select(cont, p.depth + usplat(1), p.depth);
        let o = spawn_origin::<S>(pos, p_err, ng, wi);
        p.o = V3::select(cont, o, p.o);
        p.d = V3::select(cont, wi, p.d);

        // Paths that ended give their radiance to their pixel (once their
        // shadow rays are traced).
        let ended = active & !cont.bits();
        if ended != 0 {
            let (mut lx, mut ly, mut lz) = ([0.0f32; 16], [0.0f32; 16], [0.0f32; 16]);
            p.l.x.store(&mut lx);
            p.l.y.store(&mut ly);
            p.l.z.store(&mut lz);
            let mut bits = ended;
            while bits != 0 {
                let l = bits.trailing_zeros() as usize;
                bits &= bits - 1;
                radiance.end(l, Vec3::new(lx[l], ly[l], lz[l]), &mut sink);
            }
        }
        p.active = cont;
    }
    while queue.len > 0 {
        let count = queue.len.min(w_lanes);
        trace_shadows::<S>(ps, scene, &mut queue, &mut radiance, &mut sink, count);
    }
    debug_assert!(radiance.all_given(), "every path's sample reached the film");
    sink.bad
}

/// Traces the `count` (at most a vector) oldest shadow rays of the queue
/// at once, and gives their radiance to their paths.
#[inline(always)]
fn trace_shadows<S: Simd>(
    ps: &PacketScene,
    scene: &Scene,
    queue: &mut Queue,
    radiance: &mut Radiance,
    sink: &mut Sink,
    count: usize,
) {
    debug_assert!(count <= S::W && count <= QUEUE);
    let valid = S::M::from_bits(((1u64 << count) - 1) as u32);
    let (qo, qd) = (&queue.o, &queue.d);
    let o = V3::new(S::F::load(&qo[0]), S::F::load(&qo[1]), S::F::load(&qo[2]));
    let d = V3::new(S::F::load(&qd[0]), S::F::load(&qd[1]), S::F::load(&qd[2]));
    let mut lit = match &ps.flat {
        Some(list) => {
            let skip = S::U::load(&queue.skip);
            valid.and_not(flat::occluded::<S>(list, o, d, skip, valid))
        }
        None => valid,
    };
    if let Some(b) = &ps.tree {
        let mut bits = (lit & b.enters::<S>(o, d, S::F::splat(1.0))).bits();
        let mut blocked = 0u32;
        while bits != 0 {
            let i = bits.trailing_zeros() as usize;
            bits &= bits - 1;
            let ray = Ray {
                o: Vec3::new(qo[0][i], qo[1][i], qo[2][i]),
                d: Vec3::new(qd[0][i], qd[1][i], qd[2][i]),
                t_max: 1.0,
            };
            if scene.accel.occluded_tree(&ray, Some(queue.skip[i])) {
                blocked |= 1 << i;
            }
        }
        lit = lit.and_not(S::M::from_bits(blocked));
    }
    radiance.resolve(queue, count, lit.bits(), sink);
}

#[cfg(test)]
mod tests {
    use super::super::{render, Lanes, NoObserver, PassOptions, SamplerKind, Settings, Strategy};
    use crate::scene::{bundled, BuildLimits, SceneSource};

    fn build(json: &str) -> super::super::Scene {
        SceneSource::from_json(json)
            .and_then(|s| s.load(&BuildLimits::bundled()))
            .and_then(|l| l.build())
            .expect("the scene builds")
    }

    /// The Cornell box with its short box replaced by a corrugated sheet of
    /// 800 flat triangles: too many for a flat list of all, so the walls,
    /// the light and the tall box are the flat list and the sheet is the
    /// tree, searched lane by lane.
    fn mesh_box() -> super::super::Scene {
        let mut scene: serde_json::Value =
            serde_json::from_str(bundled("cornell-box").expect("bundled scene")).unwrap();
        let shapes = scene["shapes"].as_array_mut().unwrap();
        let short = shapes.iter().position(|s| s["type"] == "cube").unwrap();
        let material = shapes[short]["material"].clone();
        shapes[short] = grid(20, -0.9, 0.15, serde_json::json!({ "material": material }));
        build(&scene.to_string())
    }

    /// The sheet of [`mesh_box`] lit by a grid of 128 small emitting
    /// triangles above it, and nothing else: no triangle is large enough
    /// for the flat list, so every ray searches the tree.
    fn mesh_only() -> super::super::Scene {
        let mut scene: serde_json::Value =
            serde_json::from_str(bundled("cornell-box").expect("bundled scene")).unwrap();
        let material = scene["shapes"]
            .as_array()
            .unwrap()
            .iter()
            .find(|s| s["type"] == "cube")
            .unwrap()["material"]
            .clone();
        scene["shapes"] = serde_json::json!([
            grid(20, -0.9, 0.15, serde_json::json!({ "material": material })),
            grid(
                8,
                0.9,
                0.0,
                serde_json::json!({ "emission": [8.0, 8.0, 8.0] })
            ),
        ]);
        build(&scene.to_string())
    }

    /// A mesh of n × n squares over x, z in [0, 0.6] × [0.1, 0.7] at height
    /// y, every other vertex raised by `bump`, facing down (−y), with the
    /// surface keys of `surface`.
    fn grid(n: usize, y: f64, bump: f64, mut surface: serde_json::Value) -> serde_json::Value {
        let (mut positions, mut indices) = (Vec::new(), Vec::new());
        for i in 0..=n {
            for j in 0..=n {
                let (x, z) = (i as f64 / n as f64, j as f64 / n as f64);
                let up = bump * ((i + j) % 2) as f64;
                positions.push([0.6 * x, y + up, 0.1 + 0.6 * z]);
            }
        }
        for i in 0..n {
            for j in 0..n {
                let a = i * (n + 1) + j;
                indices.push([a, a + n + 1, a + 1]);
                indices.push([a + 1, a + n + 1, a + n + 2]);
            }
        }
        surface["type"] = "mesh".into();
        surface["positions"] = serde_json::json!(positions);
        surface["indices"] = serde_json::json!(indices);
        surface
    }

    /// The packet loop renders the image the scalar loop renders: fed the
    /// same random numbers, each lane takes the scalar path, so per pixel
    /// the sums agree but for the order the f64 sums were added in.
    #[test]
    fn the_packet_loop_renders_the_scalar_loops_image() {
        let flat = build(bundled("cornell-box").expect("bundled scene"));
        assert!(flat.accel.tree_bounds().is_none());
        renders_the_scalar_loops_image(&flat);
    }

    /// The flat list of `scene` as the packet loop walks it, with its
    /// boxes or (`boxes` false) with every triangle tested.
    fn flat_list(scene: &crate::render::Scene, boxes: bool) -> super::flat::FlatList<'_> {
        let (accel, packs) = (&scene.accel, scene.accel.flat_packs().unwrap());
        if boxes {
            super::flat::FlatList::new(
                packs,
                |k| accel.boxed_lanes(k),
                accel.flat_boxes(),
                accel.flat_planes(),
            )
        } else {
            super::flat::FlatList::new(packs, |_| 0, &[], &[])
        }
    }

    /// A quad's and a cube face's two triangles are walked as pairs (a
    /// cube's lower faces have theirs the other way round); so are a
    /// pack's spare lanes skipped. With the cubes as boxes, only the
    /// walls' triangles are walked.
    #[test]
    fn the_cornell_boxs_triangles_are_walked_as_pairs() {
        let scene = build(bundled("cornell-box").expect("bundled scene"));
        assert_eq!(flat_list(&scene, false).walk(), (36, 18, 6));
        assert_eq!(scene.accel.flat_boxes().len(), 2);
        assert_eq!(flat_list(&scene, true).walk(), (12, 6, 0));
        // One triangle ahead of them shifts the walls' and the light's
        // pairs by a lane, and puts one across packs (triangles 7 and 8).
        // The cubes' triangles start packs of their own, so theirs stay.
        let shifted = build(&with_a_triangle_first(bundled("cornell-box").unwrap()));
        assert_eq!(flat_list(&shifted, false).walk(), (37, 17, 6));
    }

    #[test]
    fn in_the_cornell_box_the_cubes_fill_packs_of_their_own() {
        // Their boxes stand in for them, so every query skips those packs
        // whole: no pack mixes a cube's triangles with a wall's.
        let scene = build(bundled("cornell-box").expect("bundled scene"));
        let accel = &scene.accel;
        let packs = accel.flat_packs().unwrap().len();
        assert_eq!(accel.flat_boxes().len(), 2);
        let boxed: Vec<u8> = (0..packs).map(|k| accel.boxed_lanes(k)).collect();
        assert!(boxed.iter().all(|&b| b == 0 || b == u8::MAX), "{boxed:?}");
        // 24 triangles of the cubes in three packs, the 12 others in two.
        assert_eq!(boxed.iter().filter(|&&b| b == u8::MAX).count(), 3);
        assert_eq!(packs, 5);
    }

    /// In the Cornell box a shadow segment from a wall to the light, spawned
    /// off the wall as the renderer spawns it, is cleared by every wall's
    /// slab, its own too: of the flat list's pairs only the light's is
    /// tested.
    #[test]
    fn in_the_cornell_box_a_shadow_segment_tests_only_the_lights_pair() {
        use crate::render::accel::planes::Segment;
        use crate::render::geometry::{barycentric_error, spawn_origin};
        use crate::render::light::{Emitter, Light};
        use crate::render::sampler::Pcg;
        use crate::render::simd::scalar::F1;
        use crate::render::simd::V3;
        let scene = build(bundled("cornell-box").expect("bundled scene"));
        let accel = &scene.accel;
        let (packs, planes) = (accel.flat_packs().unwrap(), accel.flat_planes());
        let lights: Vec<u32> = scene
            .lights
            .list
            .iter()
            .flat_map(|l| match l {
                Light::Area {
                    emitter: Emitter::Triangles { prims, .. },
                    ..
                } => prims.clone(),
                _ => Vec::new(),
            })
            .collect();
        // Every group the flat list walks (its first lane), and whether it
        // is the light's.
        let mut groups = Vec::new();
        for (k, pack) in packs.iter().enumerate() {
            let layout = pack.pairs(accel.boxed_lanes(k));
            let mut l = 0;
            while l < layout.lanes as usize {
                let size = if layout.pair(l).is_some() { 2 } else { 1 };
                if accel.boxed_lanes(k) & (1 << l) == 0 {
                    groups.push((k, l, lights.contains(&pack.ids[l])));
                }
                l += size;
            }
        }
        assert_eq!(groups.len(), 6, "five walls and the light");
        let light = groups.iter().find(|g| g.2).unwrap();
        let mut rng = Pcg::new(3);
        for &(k, l, is_light) in &groups {
            if is_light {
                continue;
            }
            for _ in 0..500 {
                let tri = packs[k].triangle(l + (rng.next_f32() < 0.5) as usize);
                let (b1, b2) = (rng.next_f32(), rng.next_f32());
                let (b1, b2) = if b1 + b2 > 1.0 {
                    (1.0 - b1, 1.0 - b2)
                } else {
                    (b1, b2)
                };
                let b0 = 1.0 - b1 - b2;
                let p = tri[0] * b0 + tri[1] * b1 + tri[2] * b2;
                let t = packs[light.0].triangle(light.1);
                let (u, v) = (rng.next_f32() * 0.5, rng.next_f32() * 0.5);
                let e = t[0] * (1.0 - u - v) + t[1] * u + t[2] * v;
                let ng = (tri[1] - tri[0]).cross(tri[2] - tri[0]).normalize();
                let o = spawn_origin(p, barycentric_error(&tri, b0, b1, b2), ng, e - p);
                let seg = Segment::new(V3::<F1>::splat(o), V3::splat(e - o));
                for &(k2, l2, is_light2) in &groups {
                    let cleared = planes[k2].clear_lanes::<F1>(l2, &seg).0;
                    assert_eq!(cleared, !is_light2, "{o} to {e}: group ({k2}, {l2})");
                }
            }
        }
    }

    /// The Cornell box with a small triangle added in front of its shapes.
    fn with_a_triangle_first(json: &str) -> String {
        let mut scene: serde_json::Value = serde_json::from_str(json).unwrap();
        let shapes = scene["shapes"].as_array_mut().unwrap();
        let material = shapes[0]["material"].clone();
        shapes.insert(
            0,
            serde_json::json!({
                "type": "mesh", "material": material,
                "positions": [[-0.5, 0.2, 0.3], [0.1, 0.3, -0.2], [0.2, 0.6, 0.4]],
                "indices": [[0, 1, 2]],
            }),
        );
        scene.to_string()
    }

    /// The Cornell box with a folded pair in front of the tall box: two
    /// triangles (a, b, c), (a, c, d) meeting at a sharp crease, which the
    /// camera's rays pass through both of (their projections overlap).
    fn with_a_folded_pair() -> String {
        let mut scene: serde_json::Value =
            serde_json::from_str(bundled("cornell-box").unwrap()).unwrap();
        let shapes = scene["shapes"].as_array_mut().unwrap();
        let material = shapes[0]["material"].clone();
        shapes.push(serde_json::json!({
            "type": "mesh", "material": material,
            "positions": [[-0.4, -0.6, 0.5], [0.0, 0.3, 0.8], [0.4, -0.6, 0.5], [0.0, 0.3, 0.2]],
            "indices": [[0, 1, 2], [0, 2, 3]],
        }));
        scene.to_string()
    }

    #[test]
    fn the_packet_loop_renders_the_scalar_loops_image_of_a_folded_pair() {
        let scene = build(&with_a_folded_pair());
        assert_eq!(
            flat_list(&scene, false).walk().1,
            19,
            "the folded triangles are a pair"
        );
        assert_eq!(
            flat_list(&scene, true).walk().1,
            7,
            "the folded triangles are a pair"
        );
        renders_the_scalar_loops_image(&scene);
    }

    /// With pairs split across lanes and packs, and single triangles.
    #[test]
    fn the_packet_loop_renders_the_scalar_loops_image_of_unpaired_triangles() {
        let flat = build(&with_a_triangle_first(bundled("cornell-box").unwrap()));
        assert!(flat.accel.tree_bounds().is_none());
        renders_the_scalar_loops_image(&flat);
    }

    /// At every scale and far from the origin, where rounding is largest
    /// relative to the scene, the flat list's pair tests find what the
    /// scalar queries find.
    #[test]
    fn the_packet_loop_renders_the_scalar_loops_image_at_every_scale() {
        for &(s, t) in SCALES {
            let scene = build(&at_scale(s, t));
            assert!(
                scene.accel.tree_bounds().is_none(),
                "scale {s:e}, offset {t:e}"
            );
            renders_the_scalar_loops_image(&scene);
        }
    }

    /// Scales and offsets of [`at_scale`]'s scenes.
    const SCALES: &[(f64, f64)] = &[
        (1e-4, 0.0),
        (1e5, 0.0),
        (1.0, 1e4),
        (1e-4, 1e-2),
        (1e3, 1e6),
    ];

    /// A cube on a floor under a light, seen from above at a slant, scaled
    /// by `s` and moved by `t` (along x and y).
    fn at_scale(s: f64, t: f64) -> String {
        let at = |x: f64, y: f64, z: f64| serde_json::json!([x * s + t, y * s + t, z * s]);
        serde_json::json!({
            "camera": {"type": "perspective", "from": at(0.0, -4.0, 1.5), "to": at(0.0, 0.0, 0.3), "up": [0, 0, 1], "fov": 35, "resolution": [48, 48]},
            "materials": {"m": {"type": "diffuse", "albedo": 0.7}},
            "shapes": [
                {"type": "quad", "material": "m", "transform": [{"scale": 5.0 * s}, {"translate": at(0.0, 0.0, 0.0)}]},
                {"type": "cube", "material": "m", "transform": [{"scale": 0.5 * s}, {"rotate": {"axis": [0, 0, 1], "angle": 30}}, {"translate": at(0.0, 0.0, 0.5)}]},
                {"type": "quad", "emission": 4, "transform": [{"scale": 0.6 * s}, {"rotate": {"axis": [1, 0, 0], "angle": 180}}, {"translate": at(0.5, -0.5, 3.0)}]}
            ]
        })
        .to_string()
    }

    /// A scene without a triangle has nothing the lanes could read their
    /// hits from: it renders with the scalar loop, black, whatever lanes
    /// are asked for.
    #[test]
    fn a_scene_without_triangles_renders_with_the_scalar_loop() {
        let mut scene: serde_json::Value =
            serde_json::from_str(bundled("cornell-box").expect("bundled scene")).unwrap();
        scene["shapes"] = serde_json::json!([]);
        let scene = build(&scene.to_string());
        let settings = Settings {
            spp: Some(2),
            resolution: Some([16, 16]),
            ..Settings::default()
        };
        assert!(super::PacketScene::new(&scene, &settings).is_none());
        for lanes in [Lanes::Auto, Lanes::Eight, Lanes::Sixteen] {
            let kernel = super::super::tile::Kernel::new(&scene, &settings, lanes);
            assert_eq!(kernel.lanes(), 1, "{lanes:?}");
            let options = PassOptions {
                lanes,
                ..PassOptions::default()
            };
            let film = render(&scene, &settings, &options, &mut NoObserver).film;
            assert_eq!(film.spp, 2);
            assert!(film.pixels.iter().all(|a| a.sum == [0.0; 3]), "{lanes:?}");
        }
    }

    #[test]
    fn the_packet_loop_renders_the_scalar_loops_image_through_a_tree() {
        let tree = mesh_box();
        assert!(tree.accel.tree_bounds().is_some());
        // The five walls and the light (12 triangles) in two packs, the
        // tall box's 12 in two of their own.
        let flat = tree.accel.flat_packs().unwrap();
        assert_eq!(flat.len(), 4, "the walls, the light and the tall box");
        renders_the_scalar_loops_image(&tree);
    }

    #[test]
    fn the_packet_loop_renders_the_scalar_loops_image_through_a_tree_alone() {
        let tree = mesh_only();
        assert!(tree.accel.tree_bounds().is_some());
        assert!(tree.accel.flat_packs().unwrap().is_empty());
        renders_the_scalar_loops_image(&tree);
    }

    /// The scenes the tests above render with eight lanes, for sixteen.
    #[test]
    #[cfg_attr(not(host_avx512), ignore = "this CPU has no AVX-512")]
    fn avx512_sixteen_lanes_render_the_scalar_loops_image() {
        assert!(Lanes::avx512(), "this CPU has no AVX-512");
        let mut scenes = vec![
            build(bundled("cornell-box").unwrap()),
            build(&with_a_folded_pair()),
            build(&with_a_triangle_first(bundled("cornell-box").unwrap())),
            mesh_box(),
            mesh_only(),
        ];
        scenes.extend(SCALES.iter().map(|&(s, t)| build(&at_scale(s, t))));
        for scene in &scenes {
            renders_the_scalar_loops_image_with(scene, &[Lanes::Sixteen]);
        }
    }

    fn renders_the_scalar_loops_image(scene: &super::super::Scene) {
        renders_the_scalar_loops_image_with(scene, &[Lanes::Eight]);
    }

    fn renders_the_scalar_loops_image_with(scene: &super::super::Scene, widths: &[Lanes]) {
        // With a target error, Sobol's samples come from two randomizations
        // and the film keeps their difference (the cap of 4 spp comes
        // first).
        for (sampler, target_error) in [
            (SamplerKind::Independent, None),
            (SamplerKind::Sobol, None),
            (SamplerKind::Sobol, Some(1e-6)),
        ] {
            for strategy in [
                Strategy::Cosine,
                Strategy::Bsdf,
                Strategy::Light,
                Strategy::Mis,
            ] {
                let settings = Settings {
                    spp: Some(4),
                    max_depth: 7,
                    rr_depth: Some(3),
                    strategy,
                    sampler,
                    seed: 7,
                    resolution: Some([48, 48]),
                    target_error,
                    ..Settings::default()
                };
                let run = |lanes| {
                    let options = PassOptions {
                        lanes,
                        ..PassOptions::default()
                    };
                    render(scene, &settings, &options, &mut NoObserver).film
                };
                for &lanes in widths {
                    let kernel = super::super::tile::Kernel::new(scene, &settings, lanes);
                    let want = if lanes == Lanes::Eight { 8 } else { 16 };
                    assert_eq!(kernel.lanes(), want, "the scene renders with packets");
                }
                let scalar = run(Lanes::Scalar);
                let total: f64 = scalar.pixels.iter().map(|a| a.sum[0]).sum();
                assert!(total > 0.0, "the scene is lit");
                assert_eq!(scalar.spp, 4);
                assert_eq!(scalar.is_grouped(), target_error.is_some());
                for &lanes in widths {
                    let packet = run(lanes);
                    assert_eq!(packet.is_grouped(), target_error.is_some());
                    let mut differ = 0;
                    for (i, (a, b)) in scalar.pixels.iter().zip(&packet.pixels).enumerate() {
                        for k in 0..3 {
                            let tol = 1e-12 * a.sum[k].abs().max(1e-30);
                            if (a.sum[k] - b.sum[k]).abs() > tol {
                                differ += 1;
                            }
                            if let (Some(da), Some(db)) = (scalar.diff.get(i), packet.diff.get(i)) {
                                // f32 sums of 4 non-negative samples in
                                // another order: each addition rounds by
                                // at most 2⁻²⁴ of a partial sum ≤ the sum.
                                let tol = 4.0 * 2f64.powi(-24) * a.sum[k] + 1e-30;
                                if (da[k] as f64 - db[k] as f64).abs() > tol {
                                    differ += 1;
                                }
                            }
                        }
                    }
                    assert_eq!(
                        differ, 0,
                        "{lanes:?} {sampler:?} {strategy:?}: {differ} pixel sums differ"
                    );
                }
            }
        }
    }
}
