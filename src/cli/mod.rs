//! The command line's renderers: `radiant render` ([`render`]) and `radiant
//! compare` ([`compare`]), and what they share: the path flags
//! ([`PathArgs`]), the strategy and sampler parsers, and loading a scene.

pub mod compare;
pub mod render;

use crate::render::{ControlVariate, SamplerKind, Settings, Strategy};
use crate::scene::{BuildLimits, SceneSource};
use anyhow::Context;
use clap::builder::TypedValueParser;
use std::path::PathBuf;

/// The flags of the light paths and the image that `render` and `compare`
/// share (flattened into both).
#[derive(Debug, Clone, Default, clap::Args)]
pub struct PathArgs {
    /// Render settings as a JSON file (the keys of a job's `settings`); the
    /// flags override it [default: none; every key has its own default].
    #[arg(long, value_name = "FILE")]
    pub settings: Option<PathBuf>,
    /// Bounces: 0 = emitted light only, 1 = direct lighting, N = up to N
    /// bounces [default: 8, or the settings file's].
    #[arg(long, value_name = "N")]
    pub max_depth: Option<u32>,
    /// Russian roulette from this bounce on, or `none` to turn it off
    /// [default: 5, or the settings file's].
    #[arg(long, value_name = "N|none")]
    pub rr_depth: Option<String>,
    /// Seed of the sampler: the same seed and settings give the same image
    /// [default: 0, or the settings file's].
    #[arg(long, value_name = "N")]
    pub seed: Option<u64>,
    /// Image size WIDTHxHEIGHT, e.g. 512x512 [default: the camera's].
    #[arg(long, value_name = "WxH")]
    pub resolution: Option<String>,
    /// Render threads [default: every core].
    #[arg(long, value_name = "N")]
    pub threads: Option<usize>,
}

impl PathArgs {
    /// The settings file (if any) with these flags applied over it (not
    /// yet validated: the caller adds its budget first).
    pub fn settings(&self) -> anyhow::Result<Settings> {
        let mut s = match &self.settings {
            Some(p) => {
                let text = std::fs::read_to_string(p)
                    .with_context(|| format!("cannot read {}", p.display()))?;
                serde_json::from_str(&text)
                    .with_context(|| format!("{}: invalid settings", p.display()))?
            }
            None => Settings::default(),
        };
        if let Some(v) = self.max_depth {
            s.max_depth = v;
        }
        if let Some(v) = &self.rr_depth {
            s.rr_depth = if v == "none" {
                None
            } else {
                Some(
                    v.parse()
                        .context("--rr-depth takes a bounce number or \"none\"")?,
                )
            };
        }
        if let Some(v) = self.seed {
            s.seed = v;
        }
        if let Some(r) = &self.resolution {
            let (w, h) = r
                .split_once('x')
                .context("--resolution takes WIDTHxHEIGHT, e.g. 512x512")?;
            s.resolution = Some([
                w.parse().context("--resolution width")?,
                h.parse().context("--resolution height")?,
            ]);
        }
        Ok(s)
    }

    /// The render threads' pool.
    pub fn pool(&self) -> anyhow::Result<rayon::ThreadPool> {
        rayon::ThreadPoolBuilder::new()
            .num_threads(self.threads.unwrap_or(0))
            .build()
            .context("cannot start the render threads")
    }
}

/// The help of a SCENE argument, with every bundled scene's name.
pub fn scene_help() -> String {
    let names: Vec<&str> = crate::scene::BUNDLED.iter().map(|(n, _)| *n).collect();
    format!(
        "The scene: a JSON file (version 1), or the name of a bundled scene: {}",
        names.join(", ")
    )
}

/// Checks settings, naming the key that is wrong.
pub fn validated(s: Settings) -> anyhow::Result<Settings> {
    s.validate()
        .map_err(|e| anyhow::anyhow!("settings: {}: {}", e.key, e.message))?;
    Ok(s)
}

/// Parses `--strategy`: the names, listed in `--help`.
pub fn strategy_parser() -> impl clap::builder::TypedValueParser<Value = Strategy> {
    clap::builder::PossibleValuesParser::new(Strategy::ALL.map(Strategy::name))
        .try_map(|s| s.parse::<Strategy>())
}

/// Parses `--sampler`: the names, listed in `--help`.
pub fn sampler_parser() -> impl clap::builder::TypedValueParser<Value = SamplerKind> {
    clap::builder::PossibleValuesParser::new(SamplerKind::ALL.map(SamplerKind::name))
        .try_map(|s| s.parse::<SamplerKind>())
}

/// Parses `--control-variate`: the names, listed in `--help`.
pub fn control_variate_parser() -> impl clap::builder::TypedValueParser<Value = ControlVariate> {
    clap::builder::PossibleValuesParser::new(ControlVariate::ALL.map(ControlVariate::name))
        .try_map(|s| s.parse::<ControlVariate>())
}

/// The scene an argument names (a file, or a bundled scene), parsed and
/// imported once, and built: with its source, for messages.
pub fn load_scene(arg: &str) -> anyhow::Result<(SceneSource, crate::render::Scene)> {
    let source = SceneSource::from_arg(arg).map_err(|e| anyhow::anyhow!("{}", e.message))?;
    let scene = source
        .load(&BuildLimits::default())
        .and_then(crate::scene::Loaded::build)
        .map_err(|e| anyhow::anyhow!("{}: {e}", source.label()))?;
    Ok((source, scene))
}
