//! The renderer: pure and synchronous, parallel inside on the caller's rayon
//! pool. It knows nothing of HTTP, async runtimes or storage.
//!
//! [`render`] runs progressive passes of samples over the whole film and
//! reports to an [`Observer`] after each one; the CLI's progress bar and the
//! server's job runner are two such observers.

pub mod accel;
pub mod camera;
pub mod envmap;
pub mod film;
pub mod geometry;
pub mod integrator;
pub mod light;
pub mod material;
pub mod sampler;
pub mod scene;
pub mod shape;
pub mod texture;
pub mod warp;

pub use film::{ErrorEstimate, Film, Image, Snapshot, CHUNK};
pub use integrator::Strategy;
pub use sampler::SamplerKind;
pub use scene::Scene;

use geometry::Ray;
use glam::Vec2;
use integrator::{Counters, PathParams};
use rayon::prelude::*;
use sampler::{dims, Halton, Hammersley, Independent, Sampler, Sobol, Stratified};
use serde::{Deserialize, Serialize};
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;

/// Render settings: the same object for the CLI and for a job.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Settings {
    /// Samples per pixel; null renders until `time_limit_s`.
    pub spp: Option<u32>,
    /// Stop after this many seconds with what has been rendered.
    pub time_limit_s: Option<f64>,
    /// Bounces: 0 = emitted light only, 1 = direct lighting.
    pub max_depth: u32,
    /// Russian roulette from this bounce on; null for none.
    pub rr_depth: Option<u32>,
    pub strategy: Strategy,
    pub sampler: SamplerKind,
    pub seed: u64,
    /// `[width, height]`, overriding the camera's.
    pub resolution: Option<[u32; 2]>,
}

impl Default for Settings {
    fn default() -> Self {
        Settings {
            spp: Some(64),
            time_limit_s: None,
            max_depth: 8,
            rr_depth: Some(5),
            strategy: Strategy::Mis,
            sampler: SamplerKind::Sobol,
            seed: 0,
            resolution: None,
        }
    }
}

/// A setting that cannot be rendered, with the key it concerns.
#[derive(Debug, Clone, thiserror::Error)]
#[error("{message}")]
pub struct SettingsError {
    /// The settings key, e.g. `spp`.
    pub key: &'static str,
    pub message: String,
}

/// Largest bounce count accepted: far past where any path survives.
pub const MAX_DEPTH_LIMIT: u32 = 1024;

impl Settings {
    /// Checks the settings on their own (limits that depend on the server's
    /// configuration are checked there).
    pub fn validate(&self) -> Result<(), SettingsError> {
        let err = |key, message: String| Err(SettingsError { key, message });
        if self.spp == Some(0) {
            return err("spp", "spp must be at least 1".into());
        }
        if let Some(t) = self.time_limit_s {
            if !(t.is_finite() && t > 0.0) {
                return err(
                    "time_limit_s",
                    format!("time_limit_s must be a positive number of seconds, got {t}"),
                );
            }
        }
        if self.spp.is_none() && self.time_limit_s.is_none() {
            return err("spp", "spp may be null only with a time_limit_s".into());
        }
        if self.spp.is_none() && self.sampler.needs_sample_count() {
            return err(
                "sampler",
                format!(
                    "the {} sampler needs the sample count in advance: give spp (a time limit alone is not enough)",
                    self.sampler.name()
                ),
            );
        }
        if self.max_depth > MAX_DEPTH_LIMIT {
            return err(
                "max_depth",
                format!("max_depth must be at most {MAX_DEPTH_LIMIT}"),
            );
        }
        if let Some([w, h]) = self.resolution {
            if w == 0 || h == 0 {
                return err(
                    "resolution",
                    format!("resolution must be positive, got [{w}, {h}]"),
                );
            }
        }
        Ok(())
    }

    /// The samples per pixel the render will take (stratified rounds to a
    /// square), or None when only the time limit ends it.
    pub fn target_spp(&self) -> Option<u32> {
        self.spp.map(|n| self.sampler.actual_spp(n))
    }
}

/// What a user should know before trusting the image of `scene` rendered
/// with `settings`: light the strategy cannot reach, a scene with no light.
pub fn warnings(scene: &Scene, settings: &Settings) -> Vec<String> {
    let mut out = Vec::new();
    if scene.lights.is_empty() {
        out.push("the scene has no light sources or emitters: the image is black".to_string());
    }
    let points = scene.lights.list.iter().filter(|l| l.is_delta()).count();
    if points > 0 && !settings.strategy.samples_lights() {
        out.push(format!(
            "the scene has {points} point light(s), which only light sampling can reach: strategy {:?} ignores them (use \"light\" or \"mis\")",
            settings.strategy.name()
        ));
    }
    if settings.sampler == SamplerKind::Stratified {
        if let (Some(asked), Some(actual)) = (settings.spp, settings.target_spp()) {
            if asked != actual {
                out.push(format!("the stratified sampler takes a square number of samples: {actual} spp instead of {asked}"));
            }
        }
    }
    out
}

/// Where a render is, reported after each pass.
#[derive(Clone, Debug, Default, Serialize)]
pub struct Progress {
    pub spp: u32,
    pub spp_target: Option<u32>,
    pub passes: u32,
    pub seconds: f64,
    /// Camera samples (paths) per second over the whole render.
    pub samples_per_s: f64,
    pub paths: u64,
    pub rays: u64,
    pub shadow_rays: u64,
    /// Samples whose radiance was NaN or infinite, dropped (counted as zero).
    pub nan_samples: u64,
}

/// What watches a render. Called between passes, never concurrently.
pub trait Observer: Sync {
    /// After each pass, with the film as it stands.
    fn on_pass(&mut self, _progress: &Progress, _film: &Film) {}
    /// Polled while rendering; true stops the render at the next tile.
    fn cancelled(&self) -> bool {
        false
    }
}

/// An observer that watches nothing.
pub struct NoObserver;
impl Observer for NoObserver {}

/// Knobs of the progressive loop (not part of the image's definition).
#[derive(Clone, Debug)]
pub struct PassOptions {
    /// Aim for passes of about this many seconds (frames this often).
    pub pass_seconds: f64,
}

impl Default for PassOptions {
    fn default() -> Self {
        PassOptions { pass_seconds: 0.25 }
    }
}

/// The result of a render.
pub struct Output {
    pub film: Film,
    pub progress: Progress,
    /// True if the observer stopped the render before it ended by itself
    /// (its sample count reached or its time limit spent).
    pub cancelled: bool,
}

/// Renders `scene` with `settings` on the current rayon pool.
pub fn render(
    scene: &Scene,
    settings: &Settings,
    options: &PassOptions,
    observer: &mut dyn Observer,
) -> Output {
    let params = PathParams {
        max_depth: settings.max_depth,
        rr_depth: settings.rr_depth,
    };
    let target = settings.target_spp();
    let spp_for_sampler = target.unwrap_or(u32::MAX);
    let seed = settings.seed;
    macro_rules! go {
        ($s:ty) => {
            run::<$s>(
                scene,
                settings,
                options,
                observer,
                params,
                <$s>::new(seed, spp_for_sampler),
                target,
            )
        };
    }
    match settings.sampler {
        SamplerKind::Independent => go!(Independent),
        SamplerKind::Stratified => go!(Stratified),
        SamplerKind::Halton => go!(Halton),
        SamplerKind::Hammersley => go!(Hammersley),
        SamplerKind::Sobol => go!(Sobol),
    }
}

fn run<S: Sampler>(
    scene: &Scene,
    settings: &Settings,
    options: &PassOptions,
    observer: &mut dyn Observer,
    params: PathParams,
    sampler: S,
    target: Option<u32>,
) -> Output {
    let camera = match settings.resolution {
        Some([w, h]) => scene.camera.with_resolution(w, h),
        None => scene.camera.clone(),
    };
    let mut film = Film::new(camera.width, camera.height);
    let start = Instant::now();
    let mut progress = Progress {
        spp_target: target,
        ..Progress::default()
    };
    let diffuse_only = scene
        .materials
        .iter()
        .all(|m| matches!(m, material::Material::Diffuse { .. }));
    let nan = AtomicU64::new(0);
    let rays = AtomicU64::new(0);
    let shadow = AtomicU64::new(0);
    let mut pass_spp = 1u32;
    let mut cancelled = false;
    let width = camera.width;
    loop {
        let remaining = target.map(|t| t - film.spp);
        if remaining == Some(0) {
            break;
        }
        let n = remaining.map_or(pass_spp, |r| pass_spp.min(r));
        let s0 = film.spp;
        let pass_start = Instant::now();
        let cancel_flag = std::sync::atomic::AtomicBool::new(false);
        let obs: &dyn Observer = observer;
        let counts = &mut film.chunk_spp;
        film.pixels
            .par_chunks_mut(CHUNK)
            .zip(counts.par_iter_mut())
            .enumerate()
            .for_each(|(ci, (chunk, count))| {
                if cancel_flag.load(Ordering::Relaxed) || obs.cancelled() {
                    cancel_flag.store(true, Ordering::Relaxed);
                    return;
                }
                let mut sampler = sampler.clone();
                let mut c = Counters::default();
                let mut bad = 0u64;
                for (k, acc) in chunk.iter_mut().enumerate() {
                    let pixel = (ci * CHUNK + k) as u32;
                    let (px, py) = (pixel % width, pixel / width);
                    for s in s0..s0 + n {
                        sampler.start(pixel, s);
                        let u = sampler.get2(dims::PIXEL);
                        let ray: Ray = camera.ray(Vec2::new(px as f32 + u.x, py as f32 + u.y));
                        let l = integrate::<S>(
                            settings.strategy,
                            diffuse_only,
                            scene,
                            ray,
                            &mut sampler,
                            params,
                            &mut c,
                        );
                        if l.is_finite() {
                            acc.add(l);
                        } else {
                            bad += 1;
                        }
                    }
                }
                *count += n;
                nan.fetch_add(bad, Ordering::Relaxed);
                rays.fetch_add(c.rays, Ordering::Relaxed);
                shadow.fetch_add(c.shadow_rays, Ordering::Relaxed);
            });
        if cancel_flag.load(Ordering::Relaxed) {
            // Chunks finished before the cancel keep their extra samples;
            // the per-chunk counts say so.
            cancelled = true;
            break;
        }
        film.spp += n;
        let elapsed = start.elapsed().as_secs_f64();
        progress.spp = film.spp;
        progress.passes += 1;
        progress.seconds = elapsed;
        progress.paths = film.spp as u64 * film.pixels.len() as u64;
        progress.samples_per_s = progress.paths as f64 / elapsed.max(1e-9);
        progress.rays = rays.load(Ordering::Relaxed) + shadow.load(Ordering::Relaxed);
        progress.shadow_rays = shadow.load(Ordering::Relaxed);
        progress.nan_samples = nan.load(Ordering::Relaxed);
        observer.on_pass(&progress, &film);
        if observer.cancelled() {
            // A stop is told from an end by what ended the render: the
            // sample count reached (or the time limit spent) is an end,
            // whenever the observer asks to stop.
            let spp_done = target.is_some_and(|t| film.spp >= t);
            let time_done = settings
                .time_limit_s
                .is_some_and(|limit| start.elapsed().as_secs_f64() >= limit);
            cancelled = !(spp_done || time_done);
            break;
        }
        // Size the next pass to take about pass_seconds, growing at most 2×,
        // and never past the time limit.
        let pass_time = pass_start.elapsed().as_secs_f64().max(1e-6);
        let per_spp = pass_time / n as f64;
        let mut next = (options.pass_seconds / per_spp)
            .floor()
            .clamp(1.0, 2.0 * n as f64);
        if let Some(limit) = settings.time_limit_s {
            let left = limit - elapsed;
            if left <= 0.0 || left < 0.5 * per_spp {
                break;
            }
            next = next.min((left / per_spp).floor().max(1.0));
        }
        pass_spp = next as u32;
    }
    Output {
        film,
        progress,
        cancelled,
    }
}

#[inline]
fn integrate<S: Sampler>(
    strategy: Strategy,
    diffuse_only: bool,
    scene: &Scene,
    ray: Ray,
    sampler: &mut S,
    params: PathParams,
    c: &mut Counters,
) -> glam::Vec3 {
    use integrator::li;
    // A scene of only Lambertian surfaces gets a loop compiled for them
    // alone: model only what a scene needs.
    macro_rules! go {
        ($st:expr) => {
            if diffuse_only {
                li::<S, { $st.id() }, false>(scene, ray, sampler, params, c)
            } else {
                li::<S, { $st.id() }, true>(scene, ray, sampler, params, c)
            }
        };
    }
    match strategy {
        Strategy::Uniform => go!(Strategy::Uniform),
        Strategy::Cosine => go!(Strategy::Cosine),
        Strategy::Bsdf => go!(Strategy::Bsdf),
        Strategy::Light => go!(Strategy::Light),
        Strategy::Mis => go!(Strategy::Mis),
    }
}
