//! `radiant render`: one image from the command line.

use super::{
    control_variate_parser, load_scene, sampler_parser, strategy_parser, validated, PathArgs,
};
use crate::render::{
    self, ControlVariate, Film, Observer, PassOptions, Progress, SamplerKind, Settings, Strategy,
};
use indicatif::{ProgressBar, ProgressStyle};
use std::io::IsTerminal;
use std::path::PathBuf;

/// Options of `radiant render`.
#[derive(Debug, Clone, clap::Args)]
pub struct RenderArgs {
    #[arg(help = super::scene_help(), value_name = "SCENE")]
    pub scene: String,
    /// Output image, by extension: .png (sRGB, 8-bit) or .exr (linear
    /// float32 RGB).
    #[arg(short, long, value_name = "FILE")]
    pub output: PathBuf,
    /// Samples per pixel [default: 64, or the settings file's].
    #[arg(long, value_name = "N")]
    pub spp: Option<u32>,
    /// Stop after this many seconds with what is rendered (with --spp, the
    /// first of the two) [default: none].
    #[arg(long, value_name = "SECONDS")]
    pub time_limit_s: Option<f64>,
    /// How light is estimated at each bounce [default: mis, or the
    /// settings file's].
    #[arg(long, value_parser = strategy_parser())]
    pub strategy: Option<Strategy>,
    /// Where samples are placed [default: sobol, or the settings file's].
    #[arg(long, value_parser = sampler_parser())]
    pub sampler: Option<SamplerKind>,
    /// `direct`: the unshadowed direct light of quads, triangles and spheres
    /// in closed form at Lambertian points, only what
    /// occluders take estimated (with --strategy light or mis) [default:
    /// none, or the settings file's].
    #[arg(long, value_name = "CV", value_parser = control_variate_parser())]
    pub control_variate: Option<ControlVariate>,
    /// Stop when the image's estimated relative RMSE (√relMSE) reaches this,
    /// e.g. 0.01; --spp and --time-limit-s stay caps (without --spp or a
    /// settings file, there is no spp cap) [default: none].
    #[arg(long, value_name = "E")]
    pub target_error: Option<f64>,
    /// Adaptive sampling: after a base count, samples go to the chunks of
    /// pixels in proportion to their share of the image's error (with
    /// --target-error).
    #[arg(long)]
    pub adaptive: bool,
    #[command(flatten)]
    pub paths: PathArgs,
    /// Also write the per-pixel variance of the pixel mean, as a linear EXR:
    /// where the image's noise is [default: none].
    #[arg(long, value_name = "EXR")]
    pub variance: Option<PathBuf>,
    /// PNG exposure in stops (the image is multiplied by 2^exposure).
    #[arg(long, default_value_t = 0.0, value_name = "STOPS")]
    pub exposure: f32,
    /// Print one JSON line of statistics at the end instead of a summary.
    #[arg(long)]
    pub stats: bool,
    /// The path loop: `auto` (sixteen or eight paths at a time where the
    /// render allows, else one), or `scalar`, `eight`, `sixteen` to compare
    /// them. Every loop renders the same image.
    #[arg(long, value_enum, default_value_t = LanesArg::Auto)]
    pub lanes: LanesArg,
}

/// The values of `--lanes`.
#[derive(Debug, Clone, Copy, clap::ValueEnum)]
pub enum LanesArg {
    Auto,
    Scalar,
    Eight,
    Sixteen,
}

impl LanesArg {
    fn lanes(self) -> anyhow::Result<render::Lanes> {
        Ok(match self {
            LanesArg::Auto => render::Lanes::Auto,
            LanesArg::Scalar => render::Lanes::Scalar,
            LanesArg::Eight => render::Lanes::Eight,
            LanesArg::Sixteen if render::Lanes::avx512() => render::Lanes::Sixteen,
            LanesArg::Sixteen => anyhow::bail!("--lanes sixteen needs a CPU with AVX-512"),
        })
    }
}

impl RenderArgs {
    /// The settings file (if any) with the flags applied over it, checked.
    pub fn settings(&self) -> anyhow::Result<Settings> {
        let mut s = self.paths.settings()?;
        if let Some(v) = self.spp {
            s.spp = Some(v);
        }
        if let Some(v) = self.time_limit_s {
            s.time_limit_s = Some(v);
        }
        if let Some(v) = self.strategy {
            s.strategy = v;
        }
        if let Some(v) = self.sampler {
            s.sampler = v;
        }
        if let Some(v) = self.control_variate {
            s.control_variate = v;
        }
        if let Some(v) = self.target_error {
            s.target_error = Some(v);
            if self.spp.is_none() && self.paths.settings.is_none() {
                s.spp = None;
            }
        }
        if self.adaptive {
            s.adaptive = true;
        }
        validated(s)
    }
}

struct Bar {
    bar: Option<ProgressBar>,
}

impl Observer for Bar {
    fn on_pass(&mut self, p: &Progress, _film: &Film) {
        if let Some(bar) = &self.bar {
            bar.set_position(p.spp as u64);
            let rate = format!("{:.2} M samples/s", p.samples_per_s / 1e6);
            match (p.target_error, p.error) {
                (Some(target), Some(e)) => {
                    let eta = p.eta_s.map_or("?".into(), |s| format!("{s:.0} s"));
                    bar.set_message(format!(
                        "error {e:.4} → {target}, eta {eta}, {:.1} spp mean  {rate}",
                        p.mean_spp
                    ));
                }
                _ => bar.set_message(rate),
            }
        }
    }
}

/// `radiant render`.
pub fn command(args: RenderArgs) -> anyhow::Result<()> {
    let settings = args.settings()?;
    let (source, scene) = load_scene(&args.scene)?;
    for w in render::warnings(&scene, &settings) {
        eprintln!("warning: {w}");
    }
    let pool = args.paths.pool()?;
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
    let options = PassOptions {
        lanes: args.lanes.lanes()?,
        ..PassOptions::default()
    };
    let out = pool.install(|| render::render(&scene, &settings, &options, &mut observer));
    if let Some(b) = &observer.bar {
        b.finish_and_clear();
    }
    let snapshot = out.film.snapshot();
    crate::image::write(&snapshot.mean, &args.output, args.exposure)?;
    if let Some(path) = &args.variance {
        if path.extension().and_then(|e| e.to_str()) != Some("exr") {
            anyhow::bail!(
                "--variance {}: the variance is written as .exr",
                path.display()
            );
        }
        crate::image::write(&snapshot.variance, path, 0.0)?;
    }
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
            "estimated_rel_rmse": err.rel_mse.sqrt(),
            "mean_spp": p.mean_spp,
            "target_error": settings.target_error,
            "target_met": p.target_met,
            "adaptive": settings.adaptive,
            "threads": pool.current_num_threads(),
            "lanes": out.lanes,
            "strategy": settings.strategy.name(),
            "sampler": settings.sampler.name(),
            "control_variate": settings.control_variate.name(),
        });
        println!("{stats}");
    } else {
        println!(
            "wrote {} ({}×{}, {} spp in {:.1} s, {}; {} + {}{})",
            args.output.display(),
            snapshot.mean.width,
            snapshot.mean.height,
            p.spp,
            p.seconds,
            source.label(),
            settings.strategy.name(),
            settings.sampler.name(),
            match settings.control_variate {
                ControlVariate::None => "",
                ControlVariate::Direct => " + direct control variate",
            }
        );
        if let (Some(target), Some(met)) = (settings.target_error, p.target_met) {
            let reached = if met { "reached" } else { "not reached" };
            println!(
                "target error {target}: {reached} (estimated relative RMSE {:.4}, {:.1} spp on average{})",
                snapshot.error().rel_mse.sqrt(),
                p.mean_spp,
                if settings.adaptive { ", adaptive" } else { "" }
            );
        }
    }
    Ok(())
}
