//! `radiant compare`: every requested strategy × sampler on one scene under
//! the same budget, ranked by efficiency against a reference image (the
//! ranking itself is [`crate::report::ranking`]).
//!
//! The reference is, in order: `--reference FILE`; the scene's bundled
//! reference when the scene is a bundled one and the depth and resolution
//! match it; one found in the cache; or a MIS + Sobol render made here and
//! cached. Progress shows as bars on a terminal and as lines elsewhere.

use super::{
    control_variate_parser, load_scene, sampler_parser, strategy_parser, validated, PathArgs,
};
use crate::render::{
    self, ControlVariate, Film, Image, Observer, PassOptions, Progress, SamplerKind, Scene,
    Settings, Strategy,
};
use crate::report::ranking::{
    applicable, csv, markdown, rank, reference_settings, rr, text_table, Report, Row,
};
use crate::report::series::estimator;
use crate::report::{EfficiencyBasis, SeriesObserver};
use crate::scene::SceneSource;
use anyhow::{bail, Context};
use indicatif::{ProgressBar, ProgressStyle};
use std::io::IsTerminal;
use std::path::PathBuf;
use std::time::{Duration, Instant};

/// Options of `radiant compare`.
#[derive(Debug, Clone, clap::Args)]
pub struct CompareArgs {
    #[arg(help = super::scene_help(), value_name = "SCENE")]
    pub scene: String,
    /// Seconds of rendering per combination [default: 2 when --spp is not
    /// given].
    #[arg(long, value_name = "SECONDS")]
    pub time: Option<f64>,
    /// Samples per pixel per combination, instead of (or as well as, the
    /// first reached ends it) a time [default: none].
    #[arg(long, value_name = "N")]
    pub spp: Option<u32>,
    /// Reference image: a linear EXR of the render's resolution [default:
    /// the scene's bundled reference when the scene is bundled and the
    /// depth and resolution match it, else one rendered here and cached].
    #[arg(long, value_name = "EXR")]
    pub reference: Option<PathBuf>,
    /// Samples per pixel of a reference rendered here.
    #[arg(long, default_value_t = 4096, value_name = "N")]
    pub reference_spp: u32,
    /// Where rendered references are cached [default: $XDG_CACHE_HOME/radiant
    /// or ~/.cache/radiant].
    #[arg(long, value_name = "DIR")]
    pub cache_dir: Option<PathBuf>,
    /// Strategies, comma-separated [default: every one that can reach the
    /// scene's lights].
    #[arg(long, value_delimiter = ',', value_parser = strategy_parser())]
    pub strategies: Vec<Strategy>,
    /// Control variates, comma-separated: `none`, `direct` (a row of its own
    /// for each strategy that samples lights: light and mis).
    #[arg(long, value_name = "CV", value_delimiter = ',', value_parser = control_variate_parser(), default_value = "none,direct")]
    pub control_variates: Vec<ControlVariate>,
    /// Samplers, comma-separated [default: all five].
    #[arg(long, value_delimiter = ',', value_parser = sampler_parser())]
    pub samplers: Vec<SamplerKind>,
    /// Output folder for NAME.csv, NAME.md, NAME.svg and NAME.json.
    #[arg(long, default_value = "compare-out", value_name = "DIR")]
    pub out: PathBuf,
    /// Base name of the output files.
    #[arg(long, default_value = "compare")]
    pub name: String,
    #[command(flatten)]
    pub paths: PathArgs,
    /// Aim for passes of about this many seconds (one series point each).
    #[arg(long, default_value_t = 0.1, value_name = "SECONDS")]
    pub pass_seconds: f64,
    /// No progress (bars or lines) on stderr.
    #[arg(long)]
    pub quiet: bool,
}

/// 64-bit FNV-1a: a hash that is stable across Rust releases (the cache key
/// must survive a compiler upgrade; `DefaultHasher` promises no such thing).
fn fnv1a(bytes: &[u8]) -> u64 {
    let mut h = 0xcbf2_9ce4_8422_2325u64;
    for &b in bytes {
        h ^= b as u64;
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h
}

fn default_cache_dir() -> PathBuf {
    if let Some(d) = std::env::var_os("XDG_CACHE_HOME") {
        return PathBuf::from(d).join("radiant");
    }
    if let Some(h) = std::env::var_os("HOME") {
        return PathBuf::from(h).join(".cache/radiant");
    }
    PathBuf::from(".radiant-cache")
}

/// Progress on stderr: bars on a terminal, a line every few seconds
/// elsewhere (a log, CI), nothing with `--quiet`.
#[derive(Clone, Copy)]
enum Shown {
    Quiet,
    Bars,
    Lines,
}

impl Shown {
    fn of(quiet: bool) -> Shown {
        if quiet {
            Shown::Quiet
        } else if std::io::stderr().is_terminal() {
            Shown::Bars
        } else {
            Shown::Lines
        }
    }

    fn bar(self, len: u64, template: &str) -> Option<ProgressBar> {
        matches!(self, Shown::Bars).then(|| {
            let pb = ProgressBar::new(len);
            pb.set_style(ProgressStyle::with_template(template).expect("a valid template"));
            pb
        })
    }

    /// Says what is being done (not with `--quiet`).
    fn say(self, what: &str) {
        if !matches!(self, Shown::Quiet) {
            eprintln!("{what}");
        }
    }
}

/// A line of progress at most every `every`, off a terminal.
struct Lines {
    shown: Shown,
    last: Instant,
    every: Duration,
}

impl Lines {
    fn new(shown: Shown) -> Lines {
        Lines {
            shown,
            last: Instant::now(),
            every: Duration::from_secs(5),
        }
    }

    fn tick(&mut self, line: impl FnOnce() -> String) {
        if matches!(self.shown, Shown::Lines) && self.last.elapsed() >= self.every {
            self.last = Instant::now();
            eprintln!("{}", line());
        }
    }
}

struct Watch<'a> {
    series: SeriesObserver<'a>,
    bar: Option<&'a ProgressBar>,
    label: String,
}

impl Observer for Watch<'_> {
    fn on_pass(&mut self, p: &Progress, film: &Film) {
        self.series.on_pass(p, film);
        if let Some(b) = self.bar {
            b.set_message(format!(
                "{}: {} spp, {:.1} s, {:.2} M samples/s",
                self.label,
                p.spp,
                p.seconds,
                p.samples_per_s / 1e6
            ));
        }
    }
}

/// The reference render's progress.
struct ReferenceProgress<'a> {
    bar: Option<&'a ProgressBar>,
    lines: Lines,
    target: u32,
}

impl Observer for ReferenceProgress<'_> {
    fn on_pass(&mut self, p: &Progress, _: &Film) {
        if let Some(b) = self.bar {
            b.set_position(p.spp as u64);
        }
        let target = self.target;
        self.lines.tick(|| {
            let eta = if p.spp > 0 {
                p.seconds / p.spp as f64 * target.saturating_sub(p.spp) as f64
            } else {
                f64::NAN
            };
            format!(
                "reference: {}/{target} spp, {:.0} s, about {:.0} s left",
                p.spp, p.seconds, eta
            )
        });
    }
}

/// The reference and where it came from (for the report).
struct Reference {
    image: Image,
    note: String,
}

/// The reference: the given file, the bundled one, the cached one, or one
/// rendered now (and cached).
fn reference(
    args: &CompareArgs,
    source: &SceneSource,
    scene: &Scene,
    base: &Settings,
    pool: &rayon::ThreadPool,
    shown: Shown,
) -> anyhow::Result<Reference> {
    if let Some(p) = &args.reference {
        let image = crate::image::read_exr(p)?;
        return Ok(Reference {
            image,
            note: format!("`{}`", p.display()),
        });
    }
    if let Some(r) = bundled_reference(source, scene, base) {
        shown.say(&format!(
            "using the bundled reference of {} ({})",
            r.name, r.about
        ));
        let image = crate::image::decode_exr(r.exr)
            .map_err(|e| anyhow::anyhow!("the bundled reference of {}: {e}", r.name))?;
        return Ok(Reference {
            image,
            note: format!("the bundled reference of {}: {}", r.name, r.about),
        });
    }
    let settings = reference_settings(base, args.reference_spp);
    let key = serde_json::json!({
        "v": 1,
        "spp": settings.spp,
        "max_depth": settings.max_depth,
        "rr_depth": settings.rr_depth,
        "resolution": settings.resolution,
        "seed": settings.seed,
    });
    let mut bytes = source.text()?.as_bytes().to_vec();
    bytes.push(0);
    bytes.extend_from_slice(key.to_string().as_bytes());
    let dir = args.cache_dir.clone().unwrap_or_else(default_cache_dir);
    let path = dir.join(format!("reference-{:016x}.exr", fnv1a(&bytes)));
    let what = format!(
        "MIS + Sobol, {} spp, max_depth {}, rr_depth {}, seed {}",
        args.reference_spp,
        settings.max_depth,
        rr(settings.rr_depth),
        settings.seed
    );
    if path.exists() {
        shown.say(&format!("using the cached reference {}", path.display()));
        let image = crate::image::read_exr(&path)?;
        return Ok(Reference {
            image,
            note: format!("{what}, from the cache `{}`", path.display()),
        });
    }
    shown.say(&format!(
        "rendering a reference first ({what}; no --reference, no bundled one for these settings, none cached) …"
    ));
    let pb = shown.bar(
        args.reference_spp as u64,
        "reference {bar:40} {pos}/{len} spp  {elapsed_precise} (eta {eta})",
    );
    let mut progress = ReferenceProgress {
        bar: pb.as_ref(),
        lines: Lines::new(shown),
        target: args.reference_spp,
    };
    let t0 = Instant::now();
    let out =
        pool.install(|| render::render(scene, &settings, &PassOptions::default(), &mut progress));
    if let Some(b) = &pb {
        b.finish_and_clear();
    }
    let snap = out.film.snapshot();
    std::fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
    crate::image::write(&snap.mean, &path, 0.0)?;
    let meta = serde_json::json!({
        "settings": settings,
        "seconds": t0.elapsed().as_secs_f64(),
        "estimated_rmse": snap.error().rmse,
    });
    std::fs::write(path.with_extension("json"), format!("{meta:#}\n"))?;
    shown.say(&format!(
        "reference rendered in {:.1} s, cached as {}",
        t0.elapsed().as_secs_f64(),
        path.display()
    ));
    Ok(Reference {
        image: snap.mean,
        note: format!(
            "{what}, rendered in {:.1} s and cached as `{}`",
            t0.elapsed().as_secs_f64(),
            path.display()
        ),
    })
}

/// The bundled reference of a bundled scene, when it holds for these
/// settings: the same depth and resolution (roulette is unbiased, so its
/// depth does not matter).
fn bundled_reference(
    source: &SceneSource,
    scene: &Scene,
    base: &Settings,
) -> Option<&'static crate::scene::BundledReference> {
    let r = crate::scene::bundled_reference(source.bundled_name()?)?;
    let res = base
        .resolution
        .unwrap_or([scene.camera.width, scene.camera.height]);
    (r.max_depth == base.max_depth && r.resolution == res).then_some(r)
}

/// Runs the comparison and writes its files; returns what it found.
pub fn run(args: &CompareArgs) -> anyhow::Result<Report> {
    if let Some(t) = args.time {
        if !(t.is_finite() && t > 0.0) {
            bail!("--time must be a positive number of seconds");
        }
    }
    let time = match (args.time, args.spp) {
        (None, None) => Some(2.0),
        (t, _) => t,
    };
    let base = args.paths.settings()?;
    // The budget is checked with the path settings (the strategy and
    // sampler vary).
    validated(Settings {
        spp: args.spp,
        time_limit_s: time,
        sampler: SamplerKind::Independent,
        ..base.clone()
    })?;
    let shown = Shown::of(args.quiet);
    let (source, scene) = load_scene(&args.scene)?;
    let pool = args.paths.pool()?;
    let (w, h) = base
        .resolution
        .map_or((scene.camera.width, scene.camera.height), |[w, h]| (w, h));
    let pixels = (w as f64) * (h as f64);

    let reference = reference(args, &source, &scene, &base, &pool, shown)?;
    if (reference.image.width, reference.image.height) != (w, h) {
        bail!(
            "the reference is {}×{} but the render is {w}×{h}",
            reference.image.width,
            reference.image.height
        );
    }

    let points = scene.lights.list.iter().filter(|l| l.is_delta()).count();
    let (strategies, skipped) = applicable(&args.strategies, points);
    let mut samplers: Vec<SamplerKind> = if args.samplers.is_empty() {
        SamplerKind::ALL.to_vec()
    } else {
        args.samplers.clone()
    };
    // Samplers that need the count in advance run last, with an spp set
    // from the rate the others measured.
    samplers.sort_by_key(|s| s.needs_sample_count());

    let budget = match (time, args.spp) {
        (Some(t), Some(n)) => format!("{t} s or {n} spp per combination, whichever comes first"),
        (Some(t), None) => format!("{t} s per combination"),
        (None, Some(n)) => format!("{n} spp per combination"),
        (None, None) => String::from("none"),
    };
    // Each strategy, and each that samples lights again with each control
    // variate asked for.
    let estimators: Vec<(Strategy, ControlVariate)> = strategies
        .iter()
        .flat_map(|&st| {
            args.control_variates
                .iter()
                .filter(move |&&cv| cv == ControlVariate::None || st.samples_lights())
                .map(move |&cv| (st, cv))
        })
        .collect();
    if estimators.is_empty() {
        bail!("no combination to compare: the control variate `direct` needs the light or mis strategy");
    }
    let combos = estimators.len() * samplers.len();
    shown.say(&format!(
        "comparing {combos} combinations ({} estimators × {} samplers), {budget}",
        estimators.len(),
        samplers.len()
    ));
    let load_before = load1();
    let pb = shown.bar(
        combos as u64,
        "{bar:30} {pos}/{len}  {elapsed_precise} (eta {eta})  {msg}",
    );
    let options = PassOptions {
        pass_seconds: args.pass_seconds,
        ..PassOptions::default()
    };
    let mut rows = Vec::new();
    let mut all_series = Vec::new();
    for &(strategy, control_variate) in &estimators {
        let mut rate: Option<f64> = None;
        for &sampler in &samplers {
            let mut settings = Settings {
                strategy,
                sampler,
                control_variate,
                spp: args.spp,
                time_limit_s: time,
                ..base.clone()
            };
            let mut note = None;
            if let (Some(t), None) = (time, args.spp) {
                if sampler.needs_sample_count() {
                    // A pilot of this very sampler (its cost per sample
                    // can differ a lot from the others'), about t/8 long
                    // by the rate measured so far.
                    let guess = rate.unwrap_or_else(|| pilot(&scene, &settings, &pool, 0.1 * t));
                    let pilot_spp = ((guess * t / 8.0 / pixels).floor() as u32).max(1);
                    let r = pilot_spp_rate(&scene, &settings, &pool, pilot_spp);
                    let n = ((r * t / pixels).floor() as u32).max(1);
                    settings.spp = Some(n);
                    // A safety net only: the spp should take about t.
                    settings.time_limit_s = Some(4.0 * t);
                    note = Some(format!(
                        "{} needs its sample count in advance: {} spp from the {:.2} M samples/s of a {}-spp pilot",
                        sampler.name(),
                        sampler.actual_spp(n),
                        r / 1e6,
                        pilot_spp
                    ));
                }
            }
            let label = format!(
                "{}/{}",
                estimator(strategy, control_variate),
                sampler.name()
            );
            let mut series = SeriesObserver::new(strategy, sampler, Some(&reference.image));
            series.series.control_variate = control_variate;
            let mut watch = Watch {
                series,
                bar: pb.as_ref(),
                label: label.clone(),
            };
            let out = pool.install(|| render::render(&scene, &settings, &options, &mut watch));
            let series = watch.series.into_series();
            let last = series.last().cloned().context("a render with no pass")?;
            if !sampler.needs_sample_count() && rate.is_none() {
                rate = Some(last.samples_per_s);
            }
            if matches!(shown, Shown::Lines) {
                eprintln!(
                    "[{}/{combos}] {label}: {} spp in {:.1} s",
                    rows.len() + 1,
                    out.progress.spp,
                    last.seconds
                );
            }
            rows.push(Row::of(&series, &last, out.progress.spp, note));
            all_series.push(series);
            if let Some(b) = &pb {
                b.inc(1);
            }
        }
    }
    if let Some(b) = &pb {
        b.finish_and_clear();
    }
    rank(&mut rows);
    let mut overheads: Vec<f64> = all_series
        .iter()
        .filter(|s| !s.points.is_empty())
        .map(|s| s.overhead_s / s.points.len() as f64)
        .collect();
    overheads.sort_by(f64::total_cmp);
    let snapshot_median_s = overheads.get(overheads.len() / 2).copied().unwrap_or(0.0);

    let mut report = Report {
        scene: source.label(),
        budget,
        reference: reference.note,
        settings: base,
        threads: pool.current_num_threads(),
        skipped,
        rows,
        series: all_series,
        snapshot_median_s,
        load_before,
        load_after: load1(),
        files: Vec::new(),
    };
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("cannot create {}", args.out.display()))?;
    let file = |ext: &str| args.out.join(format!("{}.{ext}", args.name));
    let title = format!("{}: RMSE against render time", report.scene);
    let outputs = [
        (file("csv"), csv(&report)),
        (file("md"), markdown(&report, &format!("{}.svg", args.name))),
        (
            file("svg"),
            crate::report::svg::plot(&report.series, &title),
        ),
        (file("json"), serde_json::to_string_pretty(&report)? + "\n"),
    ];
    for (path, body) in outputs {
        std::fs::write(&path, body).with_context(|| format!("cannot write {}", path.display()))?;
        report.files.push(path);
    }
    Ok(report)
}

/// Samples per second of `settings`' strategy with independent samples,
/// over about `seconds`.
fn pilot(scene: &Scene, settings: &Settings, pool: &rayon::ThreadPool, seconds: f64) -> f64 {
    let s = Settings {
        sampler: SamplerKind::Independent,
        spp: None,
        time_limit_s: Some(seconds),
        ..settings.clone()
    };
    let out = pool
        .install(|| render::render(scene, &s, &PassOptions::default(), &mut render::NoObserver));
    out.progress.samples_per_s
}

/// Samples per second of `settings` at a fixed `spp`.
fn pilot_spp_rate(scene: &Scene, settings: &Settings, pool: &rayon::ThreadPool, spp: u32) -> f64 {
    let s = Settings {
        spp: Some(spp),
        time_limit_s: None,
        ..settings.clone()
    };
    let out = pool
        .install(|| render::render(scene, &s, &PassOptions::default(), &mut render::NoObserver));
    out.progress.samples_per_s
}

/// The 1-minute load average (Linux), to show how busy the machine was.
fn load1() -> Option<f64> {
    std::fs::read_to_string("/proc/loadavg")
        .ok()?
        .split_whitespace()
        .next()?
        .parse()
        .ok()
}

/// `radiant compare`: runs, prints the table and where the files went.
pub fn command(args: CompareArgs) -> anyhow::Result<()> {
    let r = run(&args)?;
    println!("{}: {}", r.scene, r.budget);
    println!("reference: {}", r.reference);
    for k in &r.skipped {
        println!("skipped {k}");
    }
    let basis = r
        .series
        .first()
        .map(|s| s.efficiency_basis)
        .unwrap_or(EfficiencyBasis::TrueRelMse);
    println!(
        "efficiency = 1/(relMSE·s) with the {} relMSE",
        match basis {
            EfficiencyBasis::TrueRelMse => "true",
            EfficiencyBasis::EstimatedRelMse => "estimated",
        }
    );
    print!("{}", text_table(&r));
    for f in &r.files {
        println!("wrote {}", f.display());
    }
    Ok(())
}
