//! `radiant compare`: every requested strategy × sampler on one scene under
//! the same budget, ranked by efficiency against a reference image.

use super::series::{EfficiencyBasis, Series, SeriesObserver, SeriesPoint};
use crate::cli::{read_scene, RenderArgs};
use crate::render::{
    self, Film, Image, Observer, PassOptions, Progress, SamplerKind, Scene, Settings, Strategy,
};
use anyhow::{bail, Context};
use indicatif::{ProgressBar, ProgressStyle};
use serde::Serialize;
use std::fmt::Write as _;
use std::io::IsTerminal;
use std::path::PathBuf;
use std::time::Instant;

/// Options of `radiant compare`.
#[derive(Debug, Clone, clap::Args)]
pub struct CompareArgs {
    /// The scene (JSON, version 1), or the name of a bundled scene.
    pub scene: String,
    /// Seconds of rendering per combination (the default budget: 2 s).
    #[arg(long)]
    pub time: Option<f64>,
    /// Samples per pixel per combination, instead of (or as well as) a time.
    #[arg(long)]
    pub spp: Option<u32>,
    /// Reference image (linear EXR of the camera's resolution). Without one,
    /// a long MIS + Sobol render is made and cached.
    #[arg(long)]
    pub reference: Option<PathBuf>,
    /// Samples per pixel of a reference rendered here.
    #[arg(long, default_value_t = 4096)]
    pub reference_spp: u32,
    /// Where rendered references are cached (default: $XDG_CACHE_HOME/radiant
    /// or ~/.cache/radiant).
    #[arg(long)]
    pub cache_dir: Option<PathBuf>,
    /// Strategies, comma-separated (default: all that can reach the lights).
    #[arg(long, value_delimiter = ',')]
    pub strategies: Vec<Strategy>,
    /// Samplers, comma-separated (default: all five).
    #[arg(long, value_delimiter = ',')]
    pub samplers: Vec<SamplerKind>,
    /// Output directory for NAME.csv, NAME.md, NAME.svg and NAME.json.
    #[arg(long, default_value = "compare-out")]
    pub out: PathBuf,
    /// Base name of the output files.
    #[arg(long, default_value = "compare")]
    pub name: String,
    /// Render settings as JSON; the flags below override it.
    #[arg(long)]
    pub settings: Option<PathBuf>,
    #[arg(long)]
    pub max_depth: Option<u32>,
    /// Russian roulette from this bounce on; "none" disables it.
    #[arg(long)]
    pub rr_depth: Option<String>,
    #[arg(long)]
    pub seed: Option<u64>,
    /// WIDTHxHEIGHT, overriding the camera's.
    #[arg(long)]
    pub resolution: Option<String>,
    /// Worker threads (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Aim for passes of about this many seconds (one series point each).
    #[arg(long, default_value_t = 0.1)]
    pub pass_seconds: f64,
    /// No progress bar even on a terminal.
    #[arg(long)]
    pub quiet: bool,
}

/// One combination's final numbers.
#[derive(Clone, Debug, Serialize)]
pub struct Row {
    pub strategy: Strategy,
    pub sampler: SamplerKind,
    pub spp: u32,
    pub seconds: f64,
    pub samples_per_s: f64,
    pub rmse: f64,
    pub rel_mse: f64,
    pub mae: f64,
    /// Estimated from the per-pixel variance (assumes independent samples).
    pub est_rmse: f64,
    pub efficiency: f64,
    /// Efficiency divided by the best one.
    pub relative: f64,
    /// How the spp was chosen under a time budget, when not by the clock.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub note: Option<String>,
}

impl Row {
    /// The row of a finished series whose last point is `last`.
    pub fn of(series: &Series, last: &SeriesPoint, spp: u32, note: Option<String>) -> Row {
        let te = last.true_error.unwrap_or_default();
        Row {
            strategy: series.strategy,
            sampler: series.sampler,
            spp,
            seconds: last.seconds,
            samples_per_s: last.samples_per_s,
            rmse: te.rmse,
            rel_mse: te.rel_mse,
            mae: te.mae,
            est_rmse: last.est_mse.sqrt(),
            efficiency: last.efficiency,
            relative: f64::NAN,
            note,
        }
    }
}

/// Sorts rows by efficiency, best first, and fills in `relative`.
pub fn rank(rows: &mut [Row]) {
    let best = rows
        .iter()
        .map(|r| r.efficiency)
        .filter(|e| e.is_finite())
        .fold(0.0f64, f64::max);
    for r in rows.iter_mut() {
        r.relative = r.efficiency / best;
    }
    rows.sort_by(|a, b| {
        let key = |e: f64| if e.is_finite() { e } else { f64::NEG_INFINITY };
        key(b.efficiency).total_cmp(&key(a.efficiency))
    });
}

/// Everything `compare` produced.
#[derive(Clone, Debug, Serialize)]
pub struct Report {
    pub scene: String,
    pub budget: String,
    pub reference: String,
    pub settings: Settings,
    pub threads: usize,
    pub skipped: Vec<String>,
    /// Rows sorted by efficiency, best first.
    pub rows: Vec<Row>,
    pub series: Vec<Series>,
    /// Median seconds one series point (snapshot + errors) took.
    pub snapshot_median_s: f64,
    /// 1-minute load average before and after the runs (Linux): other work
    /// on the machine skews samples/s, and so efficiency.
    pub load_before: Option<f64>,
    pub load_after: Option<f64>,
    pub files: Vec<PathBuf>,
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

/// The seed of a reference rendered here: never one of the compared renders'
/// seeds, or the MIS + Sobol render would share its first samples with the
/// reference and look better than it is.
fn reference_seed(seed: u64) -> u64 {
    seed ^ 0x9e37_79b9_7f4a_7c15
}

/// The settings of a reference rendered for a comparison whose combinations
/// use `base`: MIS + Sobol at `spp`, with a seed of its own so its noise is
/// independent of theirs.
pub fn reference_settings(base: &Settings, spp: u32) -> Settings {
    Settings {
        spp: Some(spp),
        time_limit_s: None,
        strategy: Strategy::Mis,
        sampler: SamplerKind::Sobol,
        seed: reference_seed(base.seed),
        ..base.clone()
    }
}

/// The strategies of `asked` (all when empty) that can reach every light
/// of a scene with `point_lights` point lights, and why the others are
/// left out.
pub fn applicable(asked: &[Strategy], point_lights: usize) -> (Vec<Strategy>, Vec<String>) {
    let asked: &[Strategy] = if asked.is_empty() {
        &Strategy::ALL
    } else {
        asked
    };
    let mut skipped = Vec::new();
    let mut strategies = Vec::new();
    for &s in asked {
        if point_lights > 0 && !s.samples_lights() {
            skipped.push(format!(
                "{}: the scene has {point_lights} point light(s), which only light sampling (light, mis) can reach",
                s.name()
            ));
        } else {
            strategies.push(s);
        }
    }
    (strategies, skipped)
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

struct BarOnly<'a>(Option<&'a ProgressBar>);
impl Observer for BarOnly<'_> {
    fn on_pass(&mut self, p: &Progress, _: &Film) {
        if let Some(b) = self.0 {
            b.set_position(p.spp as u64);
        }
    }
}

fn bar(len: u64, template: &str, quiet: bool) -> Option<ProgressBar> {
    (!quiet && std::io::stderr().is_terminal()).then(|| {
        let pb = ProgressBar::new(len);
        pb.set_style(ProgressStyle::with_template(template).expect("a valid template"));
        pb
    })
}

/// The reference: read, or found in the cache, or rendered and cached.
fn reference(
    args: &CompareArgs,
    scene_text: &str,
    scene: &Scene,
    base: &Settings,
    pool: &rayon::ThreadPool,
) -> anyhow::Result<(Image, String)> {
    if let Some(p) = &args.reference {
        let img = crate::image::read_exr(p)?;
        return Ok((img, format!("`{}`", p.display())));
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
    let mut bytes = scene_text.as_bytes().to_vec();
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
        let img = crate::image::read_exr(&path)?;
        return Ok((img, format!("{what}, from the cache `{}`", path.display())));
    }
    eprintln!("rendering the reference ({what}) …");
    let pb = bar(
        args.reference_spp as u64,
        "reference {bar:40} {pos}/{len} spp  {elapsed_precise} (eta {eta})",
        args.quiet,
    );
    let t0 = Instant::now();
    let out = pool.install(|| {
        render::render(
            scene,
            &settings,
            &PassOptions::default(),
            &mut BarOnly(pb.as_ref()),
        )
    });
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
    Ok((
        snap.mean,
        format!(
            "{what}, rendered in {:.1} s and cached as `{}`",
            t0.elapsed().as_secs_f64(),
            path.display()
        ),
    ))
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
    // The settings handling of `radiant render`, with a placeholder budget.
    let base = RenderArgs {
        scene: args.scene.clone(),
        output: PathBuf::new(),
        settings: args.settings.clone(),
        spp: Some(args.spp.unwrap_or(1)),
        time_limit_s: None,
        max_depth: args.max_depth,
        rr_depth: args.rr_depth.clone(),
        strategy: None,
        sampler: None,
        seed: args.seed,
        resolution: args.resolution.clone(),
        exposure: 0.0,
        stats: false,
        threads: args.threads,
    }
    .settings()?;
    let (name, text) = read_scene(&args.scene)?;
    let scene = crate::scene::load_str(&text, &Default::default())
        .map_err(|e| anyhow::anyhow!("{name}: {e}"))?;
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(args.threads.unwrap_or(0))
        .build()?;
    let (w, h) = base
        .resolution
        .map_or((scene.camera.width, scene.camera.height), |[w, h]| (w, h));
    let pixels = (w as f64) * (h as f64);

    let (reference, ref_note) = reference(args, &text, &scene, &base, &pool)?;
    if (reference.width, reference.height) != (w, h) {
        bail!(
            "the reference is {}×{} but the render is {w}×{h}",
            reference.width,
            reference.height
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
        (None, None) => unreachable!(),
    };
    let combos = strategies.len() * samplers.len();
    let load_before = load1();
    let pb = bar(
        combos as u64,
        "{bar:30} {pos}/{len}  {elapsed_precise} (eta {eta})  {msg}",
        args.quiet,
    );
    let options = PassOptions {
        pass_seconds: args.pass_seconds,
    };
    let mut rows = Vec::new();
    let mut all_series = Vec::new();
    for &strategy in &strategies {
        let mut rate: Option<f64> = None;
        for &sampler in &samplers {
            let mut settings = Settings {
                strategy,
                sampler,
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
            let label = format!("{}/{}", strategy.name(), sampler.name());
            let mut watch = Watch {
                series: SeriesObserver::new(strategy, sampler, Some(&reference)),
                bar: pb.as_ref(),
                label,
            };
            let out = pool.install(|| render::render(&scene, &settings, &options, &mut watch));
            let series = watch.series.into_series();
            let last = series.last().cloned().context("a render with no pass")?;
            if !sampler.needs_sample_count() && rate.is_none() {
                rate = Some(last.samples_per_s);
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
        scene: name,
        budget,
        reference: ref_note,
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
        (file("svg"), super::svg::plot(&report.series, &title)),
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

fn rr(r: Option<u32>) -> String {
    r.map_or("none".into(), |v| v.to_string())
}

fn sig(v: f64) -> String {
    if !v.is_finite() {
        return "–".into();
    }
    if v != 0.0 && (v.abs() >= 1e5 || v.abs() < 1e-3) {
        format!("{v:.3e}")
    } else {
        format!("{v:.4}")
    }
}

/// The table as CSV, best first.
pub fn csv(r: &Report) -> String {
    let mut s = String::from(
        "rank,strategy,sampler,spp,seconds,samples_per_s,rmse,rel_mse,mae,est_rmse,efficiency,relative_efficiency\n",
    );
    for (i, row) in r.rows.iter().enumerate() {
        let _ = writeln!(
            s,
            "{},{},{},{},{:.4},{:.0},{:.6e},{:.6e},{:.6e},{:.6e},{:.6e},{:.4}",
            i + 1,
            row.strategy.name(),
            row.sampler.name(),
            row.spp,
            row.seconds,
            row.samples_per_s,
            row.rmse,
            row.rel_mse,
            row.mae,
            row.est_rmse,
            row.efficiency,
            row.relative
        );
    }
    s
}

/// The plain-text table printed on the terminal.
pub fn text_table(r: &Report) -> String {
    let mut s = format!(
        "{:>3}  {:<8} {:<11} {:>6} {:>7} {:>10} {:>10} {:>10} {:>11} {:>8}\n",
        "#",
        "strategy",
        "sampler",
        "spp",
        "sec",
        "samples/s",
        "RMSE",
        "relMSE",
        "efficiency",
        "relative"
    );
    for (i, row) in r.rows.iter().enumerate() {
        let _ = writeln!(
            s,
            "{:>3}  {:<8} {:<11} {:>6} {:>7.2} {:>9.2}M {:>10} {:>10} {:>11} {:>8.3}",
            i + 1,
            row.strategy.name(),
            row.sampler.name(),
            row.spp,
            row.seconds,
            row.samples_per_s / 1e6,
            sig(row.rmse),
            sig(row.rel_mse),
            sig(row.efficiency),
            row.relative
        );
    }
    s
}

/// The report as Markdown, with the plot `svg_name` beside it.
pub fn markdown(r: &Report, svg_name: &str) -> String {
    let mut s = format!("# Estimators compared: {}\n\n", r.scene);
    let st = &r.settings;
    let res = st
        .resolution
        .map_or("the camera's".to_string(), |[w, h]| format!("{w}×{h}"));
    let _ = writeln!(
        s,
        "- Budget: {}; {} threads; 1-minute load average {} before, {} after (other work on the machine lowers samples/s).\n- Path settings: max_depth {}, rr_depth {}, seed {}, resolution {res}.\n- Reference: {}.\n- Efficiency = 1 / (relMSE · seconds), with the **true** relMSE against the reference (mean over pixels and channels of (x − ref)² / (ref² + 0.01)); seconds are render time without the series' own snapshots (median {:.2} ms per pass).",
        r.budget,
        r.threads,
        r.load_before.map_or("?".into(), |l| format!("{l:.2}")),
        r.load_after.map_or("?".into(), |l| format!("{l:.2}")),
        st.max_depth,
        rr(st.rr_depth),
        st.seed,
        r.reference,
        r.snapshot_median_s * 1e3
    );
    if r.skipped.is_empty() {
        s.push_str("- Skipped: none.\n");
    } else {
        s.push_str("- Skipped:\n");
        for k in &r.skipped {
            let _ = writeln!(s, "  - {k}");
        }
    }
    let notes: Vec<&String> = r.rows.iter().filter_map(|x| x.note.as_ref()).collect();
    if let Some(n) = notes.first() {
        let _ = writeln!(
            s,
            "- Under a time budget, stratified and hammersley render a fixed spp computed from the measured rate (e.g. {n})."
        );
    }
    s.push_str("- \"est. RMSE\" is the render's own estimate from per-pixel variance; it assumes independent samples, so it overstates the error of stratified and QMC samplers.\n\n");
    s.push_str("| # | strategy | sampler | spp | seconds | samples/s | RMSE | relMSE | MAE | est. RMSE | efficiency | relative |\n");
    s.push_str(
        "| ---: | --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |\n",
    );
    for (i, row) in r.rows.iter().enumerate() {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {:.2} | {:.2} M | {} | {} | {} | {} | {} | {:.3} |",
            i + 1,
            row.strategy.name(),
            row.sampler.name(),
            row.spp,
            row.seconds,
            row.samples_per_s / 1e6,
            sig(row.rmse),
            sig(row.rel_mse),
            sig(row.mae),
            sig(row.est_rmse),
            sig(row.efficiency),
            row.relative
        );
    }
    let _ = writeln!(
        s,
        "\n![RMSE against render time, log–log, with a 1/√t slope]({svg_name})"
    );
    s
}

/// `radiant compare`: runs, prints the table and where the files went.
pub fn compare_command(args: CompareArgs) -> anyhow::Result<()> {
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
