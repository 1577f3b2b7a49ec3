//! The command-line renderer: `radiant render`.

use crate::render::{self, Film, Observer, PassOptions, Progress, SamplerKind, Settings, Strategy};
use anyhow::{bail, Context};
use indicatif::{ProgressBar, ProgressStyle};
use std::io::IsTerminal;
use std::path::PathBuf;

/// Options of `radiant render`.
#[derive(Debug, Clone, clap::Args)]
pub struct RenderArgs {
    /// The scene (JSON, version 1), or the name of a bundled scene.
    pub scene: String,
    /// Output image: .png (sRGB, 8-bit) or .exr (linear float32).
    #[arg(short, long)]
    pub output: PathBuf,
    /// Render settings as JSON; the flags below override it.
    #[arg(long)]
    pub settings: Option<PathBuf>,
    #[arg(long)]
    pub spp: Option<u32>,
    #[arg(long)]
    pub time_limit_s: Option<f64>,
    #[arg(long)]
    pub max_depth: Option<u32>,
    /// Russian roulette from this bounce on; "none" disables it.
    #[arg(long)]
    pub rr_depth: Option<String>,
    #[arg(long)]
    pub strategy: Option<Strategy>,
    #[arg(long)]
    pub sampler: Option<SamplerKind>,
    #[arg(long)]
    pub seed: Option<u64>,
    /// WIDTHxHEIGHT, overriding the camera's.
    #[arg(long)]
    pub resolution: Option<String>,
    /// PNG exposure in stops (the image is multiplied by 2^exposure).
    #[arg(long, default_value_t = 0.0)]
    pub exposure: f32,
    /// Print one JSON line of statistics at the end.
    #[arg(long)]
    pub stats: bool,
    /// Worker threads (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
}

impl RenderArgs {
    /// The settings file (if any) with the flags applied over it.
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
        if let Some(v) = self.spp {
            s.spp = Some(v);
        }
        if let Some(v) = self.time_limit_s {
            s.time_limit_s = Some(v);
        }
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
        if let Some(v) = self.strategy {
            s.strategy = v;
        }
        if let Some(v) = self.sampler {
            s.sampler = v;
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
        s.validate()
            .map_err(|e| anyhow::anyhow!("settings: {}: {}", e.key, e.message))?;
        Ok(s)
    }
}

/// Reads a scene file, or a bundled scene by name.
pub fn read_scene(arg: &str) -> anyhow::Result<(String, String)> {
    let path = std::path::Path::new(arg);
    if path.exists() {
        let text = std::fs::read_to_string(path).with_context(|| format!("cannot read {arg}"))?;
        return Ok((arg.to_string(), text));
    }
    if let Some(text) = crate::scene::bundled(arg) {
        return Ok((format!("bundled scene {arg}"), text.to_string()));
    }
    let names: Vec<&str> = crate::scene::BUNDLED.iter().map(|(n, _)| *n).collect();
    bail!(
        "{arg}: no such file, and no bundled scene of that name (bundled: {})",
        names.join(", ")
    )
}

/// The build limits for the scene `arg` names: a scene file reads its
/// glTF files from its own folder; a bundled scene the bundled files.
pub fn scene_limits(arg: &str) -> crate::scene::BuildLimits {
    let path = std::path::Path::new(arg);
    if path.is_file() {
        let dir = path
            .parent()
            .filter(|d| !d.as_os_str().is_empty())
            .unwrap_or(std::path::Path::new("."));
        crate::scene::BuildLimits::with_assets(dir)
    } else {
        crate::scene::BuildLimits::bundled()
    }
}

struct Bar {
    bar: Option<ProgressBar>,
}

impl Observer for Bar {
    fn on_pass(&mut self, p: &Progress, _film: &Film) {
        if let Some(bar) = &self.bar {
            bar.set_position(p.spp as u64);
            bar.set_message(format!("{:.2} M samples/s", p.samples_per_s / 1e6));
        }
    }
}

pub fn render_command(args: RenderArgs) -> anyhow::Result<()> {
    let settings = args.settings()?;
    let (name, text) = read_scene(&args.scene)?;
    let scene = crate::scene::load_str(&text, &scene_limits(&args.scene))
        .map_err(|e| anyhow::anyhow!("{name}: {e}"))?;
    for w in render::warnings(&scene, &settings) {
        eprintln!("warning: {w}");
    }
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(args.threads.unwrap_or(0))
        .build()?;
    let bar = std::io::stderr().is_terminal().then(|| {
        let pb = ProgressBar::new(settings.target_spp().unwrap_or(0) as u64);
        pb.set_style(
            ProgressStyle::with_template(
                "{bar:40} {pos}/{len} spp  {elapsed_precise} (eta {eta})  {msg}",
            )
            .expect("a valid template"),
        );
        pb
    });
    let mut observer = Bar { bar };
    let out =
        pool.install(|| render::render(&scene, &settings, &PassOptions::default(), &mut observer));
    if let Some(b) = &observer.bar {
        b.finish_and_clear();
    }
    let snapshot = out.film.snapshot();
    crate::image::write(&snapshot.mean, &args.output, args.exposure)?;
    let p = &out.progress;
    if p.nan_samples > 0 {
        eprintln!(
            "warning: {} samples had NaN or infinite radiance and were dropped",
            p.nan_samples
        );
    }
    if args.stats {
        let err = snapshot.error();
        let stats = serde_json::json!({
            "spp": p.spp,
            "seconds": p.seconds,
            "samples_per_s": p.samples_per_s,
            "paths": p.paths,
            "rays": p.rays,
            "shadow_rays": p.shadow_rays,
            "nan_samples": p.nan_samples,
            "passes": p.passes,
            "estimated_rmse": err.rmse,
            "estimated_rel_mse": err.rel_mse,
            "threads": pool.current_num_threads(),
            "strategy": settings.strategy.name(),
            "sampler": settings.sampler.name(),
        });
        println!("{stats}");
    }
    Ok(())
}
