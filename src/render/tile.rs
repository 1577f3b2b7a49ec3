//! The tile kernel: samples `s0..s0 + n` of every pixel of a chunk of the
//! film, and a pass of it over every chunk on the rayon pool. The kernel is
//! chosen once per render, monomorphized over what the render is — sampler,
//! strategy, and whether every material is Lambertian — so nothing is
//! decided per sample.

use super::camera::Camera;
use super::film::{add_diff, Accum};
use super::geometry::Ray;
use super::integrator::{li, Counters, PathParams};
use super::packet::{self, PacketScene};
use super::sampler::lanes::{IndependentLanes, LaneSampler, SobolLanes};
use super::sampler::{
    dims, randomized_stream, Halton, Hammersley, Independent, Sampler, Sobol, Stratified,
};
use super::simd::avx2::Avx2;
#[cfg(target_arch = "x86_64")]
use super::simd::avx512::Avx512;
use super::simd::Simd;
use super::{
    material, ControlVariate, Film, Lanes, Observer, SamplerKind, Scene, Settings, Strategy, CHUNK,
};
use glam::Vec2;
use rayon::prelude::*;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

/// Paths a chunk renders between two looks for a cancel (a few
/// milliseconds of one thread's work).
const SAMPLES_PER_CHECK: usize = 8192;

/// What a pass did.
#[derive(Clone, Copy, Debug, Default)]
pub(super) struct PassTotals {
    pub rays: u64,
    pub shadow_rays: u64,
    /// Samples dropped for a NaN or infinite radiance.
    pub nan: u64,
    /// The observer asked to stop before every chunk was done.
    pub cancelled: bool,
}

/// Renders samples `s0..s0 + n` of every pixel of chunk `ci` (the pixels
/// `acc`, and their differences of group sums `diff` when the kernel is
/// [grouped](Kernel::grouped), else an empty slice) and returns the number
/// of samples dropped as non-finite.
type TileFn = fn(&Kernel, usize, &mut [Accum], &mut [[f32; 3]], u32, u32, &mut Counters) -> u64;

pub(super) struct Kernel<'a> {
    pub scene: &'a Scene,
    pub camera: Camera,
    pub settings: &'a Settings,
    pub params: PathParams,
    /// The sample count the sampler is built for (stratified and Hammersley
    /// need it), u32::MAX for a time-limited render.
    pub spp_for_sampler: u32,
    /// The scene as the packet loop reads it, when the render qualifies.
    packet: Option<PacketScene<'a>>,
    /// Paths at a time: 1, 8 or 16.
    lanes: u32,
    /// Each pixel's samples come from two independent randomizations
    /// ([`randomized_stream`](super::sampler::randomized_stream)) and the
    /// film keeps their difference: a target-error render with a sampler
    /// whose samples are not independent, so that its error estimate is
    /// honest.
    pub grouped: bool,
    tile: TileFn,
}

impl<'a> Kernel<'a> {
    pub fn new(scene: &'a Scene, settings: &'a Settings, lanes: Lanes) -> Self {
        let camera = match settings.resolution {
            Some([w, h]) => scene.camera.with_resolution(w, h),
            None => scene.camera.clone(),
        };
        let packet = match lanes {
            Lanes::Scalar => None,
            _ => PacketScene::new(scene, settings),
        };
        // (Without a packet scene there are no lanes to be wide: the scalar
        // loop runs whatever was asked for.)
        let wide = packet.is_some()
            && match lanes {
                Lanes::Auto => Lanes::avx512(),
                Lanes::Sixteen => {
                    assert!(Lanes::avx512(), "sixteen lanes need a CPU with AVX-512");
                    true
                }
                _ => false,
            };
        let tile = match &packet {
            Some(_) => choose_packet(settings, wide),
            None => choose(scene, settings),
        };
        let grouped = settings.grouped();
        // A sampler built for a count gets each group's.
        let spp_for_sampler = match settings.target_spp() {
            Some(n) if grouped => n.div_ceil(super::sampler::RANDOMIZATIONS),
            Some(n) => n,
            None => u32::MAX,
        };
        Kernel {
            scene,
            camera,
            settings,
            params: PathParams {
                max_depth: settings.max_depth,
                rr_depth: settings.rr_depth,
                control_variate: settings.control_variate == ControlVariate::Direct,
            },
            spp_for_sampler,
            grouped,
            lanes: match (&packet, wide) {
                (None, _) => 1,
                (Some(_), false) => 8,
                (Some(_), true) => 16,
            },
            packet,
            tile,
        }
    }

    /// An empty film for this kernel (grouped when the kernel is).
    pub fn film(&self) -> Film {
        if self.grouped {
            Film::grouped(self.camera.width, self.camera.height)
        } else {
            Film::new(self.camera.width, self.camera.height)
        }
    }

    /// Paths the kernel traces at a time: 1 (the scalar loop), 8 or 16.
    pub fn lanes(&self) -> u32 {
        self.lanes
    }

    /// Samples `s0..s0 + n` of every pixel of `film`, chunks in parallel.
    /// Each chunk's sample count grows by the samples it took (`n`, unless
    /// the pass was cancelled); the film's count is the caller's to update.
    pub fn pass(&self, film: &mut Film, s0: u32, n: u32, observer: &dyn Observer) -> PassTotals {
        self.pass_by_chunk(film, |_, _| (s0, n), observer)
    }

    /// `alloc[c]` more samples of every pixel of chunk `c`, continuing each
    /// chunk's own sample indices (`chunk_spp[c]..chunk_spp[c] + alloc[c]`),
    /// so a pixel's samples are always the first of its sequence, however
    /// they were spread over passes.
    pub fn pass_alloc(
        &self,
        film: &mut Film,
        alloc: &[u32],
        observer: &dyn Observer,
    ) -> PassTotals {
        assert_eq!(alloc.len(), film.chunk_spp.len());
        self.pass_by_chunk(film, |ci, have| (have, alloc[ci]), observer)
    }

    /// Chunk `ci`, holding `have` samples, renders the samples
    /// `s0..s0 + n` that `span(ci, have)` gives.
    fn pass_by_chunk(
        &self,
        film: &mut Film,
        span: impl Fn(usize, u32) -> (u32, u32) + Sync,
        observer: &dyn Observer,
    ) -> PassTotals {
        let cancel = AtomicBool::new(false);
        let (rays, shadow, nan) = (AtomicU64::new(0), AtomicU64::new(0), AtomicU64::new(0));
        if self.grouped && !film.is_grouped() {
            film.diff = vec![[0.0; 3]; film.pixels.len()];
        }
        let counts = &mut film.chunk_spp;
        let work = |ci: usize, chunk: &mut [Accum], diff: &mut [[f32; 3]], count: &mut u32| {
            let (s0, n) = span(ci, *count);
            // A chunk's samples go in runs of about SAMPLES_PER_CHECK
            // paths, a cancel looked for before each: a farm batch of
            // thousands of samples per pixel still stops within
            // milliseconds. A pixel's samples are still taken in order.
            let run = (SAMPLES_PER_CHECK / chunk.len().max(1)).max(1) as u32;
            let mut done = 0;
            let mut c = Counters::default();
            while done < n {
                if cancel.load(Ordering::Relaxed) || observer.cancelled() {
                    cancel.store(true, Ordering::Relaxed);
                    break;
                }
                let m = run.min(n - done);
                let bad = (self.tile)(self, ci, chunk, diff, s0 + done, m, &mut c);
                *count += m;
                done += m;
                nan.fetch_add(bad, Ordering::Relaxed);
            }
            rays.fetch_add(c.rays, Ordering::Relaxed);
            shadow.fetch_add(c.shadow_rays, Ordering::Relaxed);
        };
        // One chunk a task: rayon otherwise hands each thread a run of
        // chunks to walk in order, and an adaptive pass, whose work sits in
        // the noisy regions, left one thread idle while another walked the
        // run that held them (2 threads: 5-15% fewer samples/s).
        if self.grouped {
            film.pixels
                .par_chunks_mut(CHUNK)
                .zip(film.diff.par_chunks_mut(CHUNK))
                .zip(counts.par_iter_mut())
                .enumerate()
                .with_max_len(1)
                .for_each(|(ci, ((chunk, diff), count))| work(ci, chunk, diff, count));
        } else {
            film.pixels
                .par_chunks_mut(CHUNK)
                .zip(counts.par_iter_mut())
                .enumerate()
                .with_max_len(1)
                .for_each(|(ci, (chunk, count))| work(ci, chunk, &mut [], count));
        }
        PassTotals {
            rays: rays.into_inner(),
            shadow_rays: shadow.into_inner(),
            nan: nan.into_inner(),
            cancelled: cancel.into_inner(),
        }
    }
}

/// The tile kernel for this render.
fn choose(scene: &Scene, settings: &Settings) -> TileFn {
    // A scene of only Lambertian surfaces gets a loop compiled for them
    // alone: model only what a scene needs.
    let diffuse_only = scene.materials.iter().all(material::Material::is_lambert);
    macro_rules! by_strategy {
        ($s:ty, $general:expr) => {
            match settings.strategy {
                Strategy::Uniform => scalar_tile::<$s, { Strategy::Uniform.id() }, $general>,
                Strategy::Cosine => scalar_tile::<$s, { Strategy::Cosine.id() }, $general>,
                Strategy::Bsdf => scalar_tile::<$s, { Strategy::Bsdf.id() }, $general>,
                Strategy::Light => scalar_tile::<$s, { Strategy::Light.id() }, $general>,
                Strategy::Mis => scalar_tile::<$s, { Strategy::Mis.id() }, $general>,
            }
        };
    }
    macro_rules! by_materials {
        ($s:ty) => {
            if diffuse_only {
                by_strategy!($s, false)
            } else {
                by_strategy!($s, true)
            }
        };
    }
    match settings.sampler {
        SamplerKind::Independent => by_materials!(Independent),
        SamplerKind::Stratified => by_materials!(Stratified),
        SamplerKind::Halton => by_materials!(Halton),
        SamplerKind::Hammersley => by_materials!(Hammersley),
        SamplerKind::Sobol => by_materials!(Sobol),
    }
}

/// The packet kernel for this render (which qualifies for it), sixteen
/// lanes or eight.
fn choose_packet(settings: &Settings, wide: bool) -> TileFn {
    macro_rules! by_strategy {
        ($lanes:ident, $s:ident) => {
            match settings.strategy {
                Strategy::Cosine => $lanes::<$s, { Strategy::Cosine.id() }>,
                Strategy::Bsdf => $lanes::<$s, { Strategy::Bsdf.id() }>,
                Strategy::Light => $lanes::<$s, { Strategy::Light.id() }>,
                Strategy::Mis => $lanes::<$s, { Strategy::Mis.id() }>,
                Strategy::Uniform => {
                    unreachable!("the packet loop does not model uniform sampling")
                }
            }
        };
    }
    macro_rules! by_sampler {
        ($lanes:ident) => {
            match settings.sampler {
                SamplerKind::Independent => by_strategy!($lanes, IndependentLanesKind),
                SamplerKind::Sobol => by_strategy!($lanes, SobolLanesKind),
                _ => unreachable!("the packet loop models the independent and Sobol samplers"),
            }
        };
    }
    if wide {
        by_sampler!(sixteen)
    } else {
        by_sampler!(eight)
    }
}

/// Eight paths at a time (AVX2).
fn eight<L: LaneSamplerKind, const ST: u8>(
    k: &Kernel,
    ci: usize,
    acc: &mut [Accum],
    diff: &mut [[f32; 3]],
    s0: u32,
    n: u32,
    c: &mut Counters,
) -> u64 {
    let ps = k.packet.as_ref().expect("a packet kernel has its scene");
    packet::tile::<Avx2, L::Lanes<Avx2>, ST>(k, ps, ci, acc, diff, s0, n, c)
}

/// Sixteen paths at a time (AVX-512, chosen only where the CPU has it).
fn sixteen<L: LaneSamplerKind, const ST: u8>(
    k: &Kernel,
    ci: usize,
    acc: &mut [Accum],
    diff: &mut [[f32; 3]],
    s0: u32,
    n: u32,
    c: &mut Counters,
) -> u64 {
    #[cfg(target_arch = "x86_64")]
    {
        super::simd::avx512_features! {
            fn run<L: LaneSamplerKind, const ST: u8>(
                k: &Kernel,
                ci: usize,
                acc: &mut [Accum],
                diff: &mut [[f32; 3]],
                s0: u32,
                n: u32,
                c: &mut Counters,
            ) -> u64 {
                let ps = k.packet.as_ref().expect("a packet kernel has its scene");
                packet::tile::<Avx512, L::Lanes<Avx512>, ST>(k, ps, ci, acc, diff, s0, n, c)
            }
        }
        debug_assert!(Lanes::avx512());
        // SAFETY: the kernel chooses sixteen lanes only after
        // `Lanes::avx512()` found the features `run` is compiled for.
        unsafe { run::<L, ST>(k, ci, acc, diff, s0, n, c) }
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        eight::<L, ST>(k, ci, acc, diff, s0, n, c)
    }
}

/// A lane sampler for any lane width.
trait LaneSamplerKind {
    type Lanes<S: Simd>: LaneSampler<S>;
}

struct IndependentLanesKind;
impl LaneSamplerKind for IndependentLanesKind {
    type Lanes<S: Simd> = IndependentLanes<S>;
}

struct SobolLanesKind;
impl LaneSamplerKind for SobolLanesKind {
    type Lanes<S: Simd> = SobolLanes<S>;
}

/// One path at a time.
fn scalar_tile<S: Sampler, const ST: u8, const GENERAL: bool>(
    k: &Kernel,
    ci: usize,
    chunk: &mut [Accum],
    diff: &mut [[f32; 3]],
    s0: u32,
    n: u32,
    c: &mut Counters,
) -> u64 {
    let mut sampler = S::new(k.settings.seed, k.spp_for_sampler);
    let width = k.camera.width;
    let grouped = k.grouped;
    let mut bad = 0u64;
    for (i, acc) in chunk.iter_mut().enumerate() {
        let pixel = (ci * CHUNK + i) as u32;
        let (px, py) = (pixel % width, pixel / width);
        for s in s0..s0 + n {
            let (sp, si) = if grouped {
                randomized_stream(pixel, s)
            } else {
                (pixel, s)
            };
            sampler.start(sp, si);
            let u = sampler.get2(dims::PIXEL);
            let ray: Ray = k.camera.ray(Vec2::new(px as f32 + u.x, py as f32 + u.y));
            let l = li::<S, ST, GENERAL>(k.scene, ray, &mut sampler, k.params, c);
            if l.is_finite() {
                acc.add(l);
                if grouped {
                    add_diff(&mut diff[i], s, l);
                }
            } else {
                bad += 1;
            }
        }
    }
    bad
}
