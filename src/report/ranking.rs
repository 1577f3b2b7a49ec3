//! Ranking estimators: the rows of a comparison (one per strategy ×
//! sampler), their order by efficiency, which strategies can reach a
//! scene's lights, a reference's settings, and the table as CSV, Markdown
//! and text. Pure: no rendering, no files. `radiant compare`
//! ([`crate::cli::compare`]) and `POST /v1/comparisons` both use it.

use super::series::{estimator, Series, SeriesPoint};
use crate::render::{ControlVariate, SamplerKind, Settings, Strategy};
use serde::Serialize;
use std::fmt::Write as _;
use std::path::PathBuf;

/// One combination's final numbers.
#[derive(Clone, Debug, Serialize)]
pub struct Row {
    pub strategy: Strategy,
    pub sampler: SamplerKind,
    pub control_variate: ControlVariate,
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
            control_variate: series.control_variate,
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

/// A roulette depth as text: the bounce, or `none`.
pub fn rr(r: Option<u32>) -> String {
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
        "rank,strategy,sampler,spp,seconds,samples_per_s,rmse,rel_mse,mae,est_rmse,efficiency,relative_efficiency,control_variate\n",
    );
    for (i, row) in r.rows.iter().enumerate() {
        let _ = writeln!(
            s,
            "{},{},{},{},{:.4},{:.0},{:.6e},{:.6e},{:.6e},{:.6e},{:.6e},{:.4},{}",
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
            row.relative,
            row.control_variate.name()
        );
    }
    s
}

/// The plain-text table printed on the terminal.
pub fn text_table(r: &Report) -> String {
    let mut s = format!(
        "{:>3}  {:<10} {:<11} {:>6} {:>7} {:>10} {:>10} {:>10} {:>11} {:>8}\n",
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
            "{:>3}  {:<10} {:<11} {:>6} {:>7.2} {:>9.2}M {:>10} {:>10} {:>11} {:>8.3}",
            i + 1,
            estimator(row.strategy, row.control_variate),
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
    if r.rows
        .iter()
        .any(|x| x.control_variate == ControlVariate::Direct)
    {
        s.push_str("- `+cv`: with the direct control variate (`control_variate: direct`): the unshadowed direct light of the scene's quads, triangles and spheres in closed form at Lambertian points, only what occluders take estimated.\n");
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
            estimator(row.strategy, row.control_variate),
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
