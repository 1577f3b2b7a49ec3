//! Samplers: where the estimators' random numbers come from.
//!
//! Every value is a pure function of (seed, pixel, sample index, dimension),
//! so a render is the same at any thread count and any pass schedule. The
//! kind is chosen once per render ([`SamplerKind`]) and the tile loop is
//! monomorphized over the concrete [`Sampler`].
//!
//! Dimensions are laid out so that the low ones, where quasi-Monte Carlo
//! points are best distributed, go to the camera and the first bounce:
//! [`dims`] names them.

mod hash;
mod independent;
pub mod lanes;
mod qmc;
mod stratified;

pub use hash::{hash2, hash3, mix64, Pcg};
pub use independent::Independent;
pub use qmc::{Halton, Hammersley, Sobol};
pub use stratified::Stratified;

use glam::Vec2;
use serde::{Deserialize, Serialize};

/// The `sampler` setting.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum SamplerKind {
    Independent,
    Stratified,
    Halton,
    Hammersley,
    #[default]
    Sobol,
}

impl SamplerKind {
    pub const ALL: [SamplerKind; 5] = [
        SamplerKind::Independent,
        SamplerKind::Stratified,
        SamplerKind::Halton,
        SamplerKind::Hammersley,
        SamplerKind::Sobol,
    ];

    pub fn name(self) -> &'static str {
        match self {
            SamplerKind::Independent => "independent",
            SamplerKind::Stratified => "stratified",
            SamplerKind::Halton => "halton",
            SamplerKind::Hammersley => "hammersley",
            SamplerKind::Sobol => "sobol",
        }
    }

    /// The number of samples per pixel this sampler will actually take when
    /// asked for `spp`: stratified rounds to a square grid.
    pub fn actual_spp(self, spp: u32) -> u32 {
        match self {
            SamplerKind::Stratified => Stratified::grid_for(spp).pow(2),
            _ => spp,
        }
    }

    /// Whether the sampler must know the sample count in advance.
    pub fn needs_sample_count(self) -> bool {
        matches!(self, SamplerKind::Stratified | SamplerKind::Hammersley)
    }
}

impl std::str::FromStr for SamplerKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        crate::render::parse_name(s, "sampler", &SamplerKind::ALL, SamplerKind::name)
    }
}

/// A source of sample values in [0, 1).
pub trait Sampler: Send + Sync + Clone {
    /// Builds the sampler for a render with `spp` samples per pixel.
    fn new(seed: u64, spp: u32) -> Self;
    /// Selects sample `index` of pixel `pixel`.
    fn start(&mut self, pixel: u32, index: u32);
    /// One value of dimension `dim` of the current sample. (`&mut` lets a
    /// sampler cache work shared by neighbouring dimensions.)
    fn get1(&mut self, dim: u32) -> f32;
    /// Dimensions `dim` and `dim + 1` of the current sample.
    fn get2(&mut self, dim: u32) -> Vec2 {
        Vec2::new(self.get1(dim), self.get1(dim + 1))
    }
}

/// The dimension layout shared by every sampler and the integrator.
pub mod dims {
    /// Position inside the pixel (2D).
    pub const PIXEL: u32 = 0;
    /// Dimensions 2 and 3 are reserved for a lens.
    const CAMERA: u32 = 4;
    /// Dimensions used per bounce: two sets of four (each two 2D pairs of
    /// the Sobol sampler), the 2D warps in the first.
    pub const PER_BOUNCE: u32 = 8;

    /// The point on a light (2D) at bounce `b`.
    pub const fn light_point(b: u32) -> u32 {
        CAMERA + b * PER_BOUNCE
    }
    /// The BSDF (or hemisphere) direction (2D) at bounce `b`.
    pub const fn direction(b: u32) -> u32 {
        CAMERA + b * PER_BOUNCE + 2
    }
    /// Which light to sample (1D) at bounce `b`.
    pub const fn light_select(b: u32) -> u32 {
        CAMERA + b * PER_BOUNCE + 4
    }
    /// Russian roulette (1D) after bounce `b`.
    pub const fn roulette(b: u32) -> u32 {
        CAMERA + b * PER_BOUNCE + 5
    }
    /// Which BSDF lobe (1D) at bounce `b`.
    pub const fn lobe(b: u32) -> u32 {
        CAMERA + b * PER_BOUNCE + 6
    }
}

/// Independent randomizations a render with an honest QMC error estimate
/// splits each pixel's samples into ([`randomized_stream`]).
pub const RANDOMIZATIONS: u32 = 2;

/// Where sample `index` of `pixel` comes from when a render splits each
/// pixel's samples into [`RANDOMIZATIONS`] independent randomizations: the
/// samples alternate between them (group `index % 2`), and group g's j-th
/// sample is point j of a sequence scrambled for the pixel id
/// `pixel + g·2³¹` — the samplers hash the pixel id into their scramble
/// keys, so the two groups are independently scrambled, each the start of
/// its own well-distributed sequence. Returns (pixel id, index) for
/// [`Sampler::start`]. Pixel ids are below 2³¹ (the resolution limit is far
/// lower).
#[inline(always)]
pub fn randomized_stream(pixel: u32, index: u32) -> (u32, u32) {
    (pixel | ((index & 1) << 31), index >> 1)
}

/// Maps 32 random bits to [0, 1) exactly (24 bits of mantissa).
#[inline]
pub fn bits_to_unit(bits: u32) -> f32 {
    (bits >> 8) as f32 * (1.0 / (1u32 << 24) as f32)
}

#[cfg(test)]
mod tests;
