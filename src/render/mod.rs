//! The renderer: pure and synchronous, parallel inside on the caller's rayon
//! pool. It knows nothing of HTTP, async runtimes or storage.
//!
//! [`render`] runs progressive passes of samples over the whole film and
//! reports to an [`Observer`] after each one; the CLI's progress bar and the
//! server's job runner are two such observers.

pub mod accel;
pub mod alias;
pub mod camera;
pub mod control;
pub mod envmap;
pub mod film;
pub mod geometry;
pub mod integrator;
pub mod light;
pub mod material;
mod packet;
mod progressive;
pub mod sampler;
pub mod scene;
pub mod shape;
pub mod simd;
pub mod texture;
mod tile;
pub mod warp;

pub use control::ControlVariate;
pub use film::{ErrorEstimate, Film, Image, Snapshot, CHUNK};
pub use integrator::Strategy;
pub use sampler::SamplerKind;
pub use scene::Scene;

use serde::{Deserialize, Serialize};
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
    /// `direct`: the unshadowed direct light in closed form at Lambertian
    /// vertices, only the shadowed difference estimated ([`control`]).
    pub control_variate: ControlVariate,
    pub seed: u64,
    /// `[width, height]`, overriding the camera's.
    pub resolution: Option<[u32; 2]>,
    /// Stop when the image's estimated relative RMSE (√relMSE, relMSE the
    /// mean over pixels and channels of var / (mean² + 0.01)) reaches this;
    /// `spp` and `time_limit_s` stay caps.
    pub target_error: Option<f64>,
    /// After a base count, give each chunk of pixels samples in proportion to
    /// its share of the image's error (needs `target_error`).
    pub adaptive: bool,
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
            control_variate: ControlVariate::None,
            seed: 0,
            resolution: None,
            target_error: None,
            adaptive: false,
        }
    }
}

/// The value of a setting named `s` among `all` (by `name`), or a message
/// naming the setting (`what`) and every name it takes.
pub(crate) fn parse_name<T: Copy>(
    s: &str,
    what: &str,
    all: &[T],
    name: fn(T) -> &'static str,
) -> Result<T, String> {
    all.iter().copied().find(|&k| name(k) == s).ok_or_else(|| {
        let names: Vec<&str> = all.iter().map(|&k| name(k)).collect();
        let (last, rest) = names.split_last().expect("a setting has names");
        format!(
            "unknown {what} {s:?} (expected {} or {last})",
            rest.join(", ")
        )
    })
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
    /// Whether a render splits each pixel's samples into two independent
    /// randomizations so that its error estimate is honest: with a
    /// `target_error` (the render stops on its estimate), for every sampler
    /// whose samples are not independent. The independent sampler's sample
    /// variance is already unbiased for its error.
    pub fn grouped(&self) -> bool {
        self.target_error.is_some() && self.sampler != SamplerKind::Independent
    }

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
        if let Some(e) = self.target_error {
            if !(e.is_finite() && e > 0.0 && e <= 1.0) {
                return err(
                    "target_error",
                    format!("target_error must be a relative RMSE in (0, 1], e.g. 0.01, got {e}"),
                );
            }
        }
        if self.adaptive && self.target_error.is_none() {
            return err(
                "adaptive",
                "adaptive sampling needs a target_error: it spends samples where the image's error is until the image reaches it".into(),
            );
        }
        if self.spp.is_none() && self.time_limit_s.is_none() && self.target_error.is_none() {
            return err(
                "spp",
                "spp may be null only with a time_limit_s or a target_error".into(),
            );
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
        if self.control_variate == ControlVariate::Direct && !self.strategy.samples_lights() {
            return err(
                "control_variate",
                format!(
                    "control_variate \"direct\" estimates the shadowed difference by light sampling: it needs strategy \"light\" or \"mis\", not {:?}",
                    self.strategy.name()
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
/// First, what the scene's files hold that radiant does not model (a glTF
/// extension, vertex colours, skins, ...), each named.
pub fn warnings(scene: &Scene, settings: &Settings) -> Vec<String> {
    let mut out = scene.warnings.clone();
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
    if settings.control_variate == ControlVariate::Direct
        && !scene.lights.is_empty()
        && scene.lights.closed.is_empty()
    {
        out.push("control_variate \"direct\": none of the scene's lights has a closed form (quads, triangles and meshes of up to 64 triangles, spheres): it renders as plain light sampling".to_string());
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
    /// Samples per pixel on average (differs from `spp`, the count every
    /// pixel has, under adaptive sampling).
    pub mean_spp: f64,
    /// The target relative RMSE, if the render has one.
    pub target_error: Option<f64>,
    /// The image's estimated relative RMSE (√ of the estimated relMSE) at
    /// the last check against the target (renders with a target only).
    pub error: Option<f64>,
    /// Whether the estimated error has reached the target (renders with a
    /// target only).
    pub target_met: Option<bool>,
    /// Seconds to the target, from the convergence rate measured so far
    /// (renders with a target only; null until it is measurable).
    pub eta_s: Option<f64>,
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
    /// Which path loop renders: the fastest the render qualifies for, or
    /// one chosen (tests compare them).
    pub lanes: Lanes,
}

impl Default for PassOptions {
    fn default() -> Self {
        PassOptions {
            pass_seconds: 0.25,
            lanes: Lanes::Auto,
        }
    }
}

/// The path loop a render runs (see `render::packet`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Lanes {
    /// Sixteen lanes where the CPU has AVX-512, else eight, for a render the
    /// packet loop models; else one path at a time.
    Auto,
    /// One path at a time: the scalar loop, for every render.
    Scalar,
    /// Eight lanes (AVX2) where the render qualifies.
    Eight,
    /// Sixteen lanes (AVX-512) where the render qualifies and the CPU has it.
    Sixteen,
}

impl Lanes {
    /// Whether this CPU has the AVX-512 the sixteen-lane loop needs.
    pub fn avx512() -> bool {
        #[cfg(target_arch = "x86_64")]
        {
            simd::avx512_features!(detect)
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            false
        }
    }
}

/// The result of a render.
pub struct Output {
    pub film: Film,
    pub progress: Progress,
    /// True if the observer stopped the render before it ended by itself
    /// (its sample count reached or its time limit spent).
    pub cancelled: bool,
    /// Paths the loop traced at a time: 1 (the scalar loop), 8 or 16.
    pub lanes: u32,
}

impl Output {
    /// Whether the render reached its target error (None without one).
    pub fn target_met(&self) -> Option<bool> {
        self.progress.target_met
    }
}

/// Renders `scene` with `settings` on the current rayon pool, in
/// progressive passes, reporting to `observer` after each.
pub fn render(
    scene: &Scene,
    settings: &Settings,
    options: &PassOptions,
    observer: &mut dyn Observer,
) -> Output {
    let kernel = tile::Kernel::new(scene, settings, options.lanes);
    progressive::run(&kernel, settings, options, observer)
}

/// Renders samples `first..first + count` of every pixel in one pass: a
/// batch of a job split by sample index (every sample is a function of seed,
/// pixel, index and dimension, so batches rendered anywhere add up to the
/// one-machine film). The film holds the batch's un-normalized sums.
pub fn render_samples(
    scene: &Scene,
    settings: &Settings,
    first: u32,
    count: u32,
    observer: &dyn Observer,
) -> Output {
    let kernel = tile::Kernel::new(scene, settings, Lanes::Auto);
    let mut film = Film::new(kernel.camera.width, kernel.camera.height);
    let start = Instant::now();
    let totals = kernel.pass(&mut film, first, count, observer);
    let cancelled = totals.cancelled;
    if !cancelled {
        film.spp = count;
    }
    let seconds = start.elapsed().as_secs_f64();
    let paths = count as u64 * film.pixels.len() as u64;
    Output {
        progress: Progress {
            spp: film.spp,
            spp_target: Some(count),
            passes: 1,
            seconds,
            samples_per_s: paths as f64 / seconds.max(1e-9),
            paths,
            rays: totals.rays + totals.shadow_rays,
            shadow_rays: totals.shadow_rays,
            nan_samples: totals.nan,
            mean_spp: film.spp as f64,
            ..Progress::default()
        },
        film,
        cancelled,
        lanes: kernel.lanes(),
    }
}
