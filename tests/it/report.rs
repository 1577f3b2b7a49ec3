//! The error a render reports about itself agrees with its true error on a
//! case whose exact image is known, the true error falls with spp at the
//! Monte Carlo rate, and `radiant compare` runs end to end.
//!
//! The known case is the pinpoint camera of tests/estimators.rs looking at
//! a Lambertian point under an on-axis disk light: every pixel is an
//! independent estimate of the same radiance ρ·Le·R²/(R² + h²), so the
//! exact image is constant.

use crate::common::stats;

use clap::Parser;
use radiant::cli::compare::{self, CompareArgs};
use radiant::render::{
    self, ControlVariate, PassOptions, SamplerKind, Settings, Snapshot, Strategy,
};
use radiant::report::{EfficiencyBasis, SeriesObserver};
use serde_json::{json, Value};

/// z-tested quantities in this file (Šidák correction at α = 0.01).
const TESTS: usize = 4;

fn z() -> f64 {
    stats::sidak_z(TESTS, 0.01)
}

const RHO: f64 = 0.8;
const LE: f64 = 2.0;
const R: f64 = 0.5;
const H: f64 = 1.0;

fn exact() -> f64 {
    RHO * LE * R * R / (R * R + H * H)
}

fn disk_scene(res: u32) -> Value {
    json!({
        "camera": {"type": "perspective", "from": [0, -2, 0.5], "to": [0, 0, 0], "up": [0, 0, 1], "fov": 1e-4, "resolution": [res, res]},
        "materials": {"floor": {"type": "diffuse", "albedo": RHO}},
        "shapes": [
            {"type": "quad", "material": "floor", "transform": [{"scale": 10}]},
            {"type": "disk", "emission": LE, "transform": [{"scale": R}, {"rotate": {"axis": [1, 0, 0], "angle": 180}}, {"translate": [0, 0, H]}]}
        ]
    })
}

fn settings(strategy: Strategy, sampler: SamplerKind, spp: u32, seed: u64) -> Settings {
    Settings {
        spp: Some(spp),
        max_depth: 1,
        rr_depth: None,
        strategy,
        sampler,
        seed,
        ..Settings::default()
    }
}

fn constant_image(w: u32, h: u32, v: f64) -> render::Image {
    let mut img = render::Image::new(w, h);
    img.data.iter_mut().for_each(|p| *p = [v as f32; 3]);
    img
}

/// Per pixel (channel 0; the scene is grey, so the channels are equal):
/// the true squared error e_i = (m_i − μ)² and the estimated variance of the
/// mean v_i = s_i²/n.
fn per_pixel(s: &Snapshot) -> (Vec<f64>, Vec<f64>) {
    let mu = exact();
    let e = s
        .mean
        .data
        .iter()
        .map(|p| (p[0] as f64 - mu).powi(2))
        .collect();
    let v = s.variance.data.iter().map(|p| p[0] as f64).collect();
    (e, v)
}

fn mean_sd(x: &[f64]) -> (f64, f64) {
    let n = x.len() as f64;
    let m = x.iter().sum::<f64>() / n;
    let var = x.iter().map(|v| (v - m).powi(2)).sum::<f64>() / (n - 1.0);
    (m, var.sqrt())
}

/// Paired z statistic of mean(e − v) against 0.
///
/// Derivation. A pixel's n samples are i.i.d. with mean μ and variance σ²
/// (independent sampler), so its mean m has E[(m − μ)²] = σ²/n, and the
/// unbiased sample variance s² has E[s²/n] = σ²/n: the true squared error
/// e = (m − μ)² and the estimate v = s²/n have the same expectation, and
/// d = e − v has mean 0. (Their spreads are not small — e/(σ²/n) is about
/// χ²₁, v/(σ²/n) about χ²ₙ₋₁/(n − 1) — which is why a per-pixel check would
/// be hopeless, and why the image-wide MSE needs many pixels.) The P pixels
/// of the pinpoint camera are independent and identically distributed, and
/// d is bounded (radiance is bounded), so by the central limit theorem
/// mean(d) ≈ N(0, Var d / P). With Var d estimated by the sample variance of
/// the P values, z = mean(d) / (sd(d)/√P) is standard normal: the estimated
/// MSE of the image (mean v) and its true MSE (mean e) agree within z·SE.
/// Pairing e and v of the same pixel removes nothing they share, but it
/// needs no model of their correlation.
fn paired_z(e: &[f64], v: &[f64]) -> (f64, f64, f64) {
    let d: Vec<f64> = e.iter().zip(v).map(|(a, b)| a - b).collect();
    let (md, sd) = mean_sd(&d);
    let se = sd / (d.len() as f64).sqrt();
    (md / se, mean_sd(e).0, mean_sd(v).0)
}

fn render_with_series(
    scene: &Value,
    s: &Settings,
    reference: &render::Image,
) -> (Snapshot, radiant::report::Series) {
    let desc = radiant::scene::parse_value(scene).unwrap();
    let scene = radiant::scene::build(&desc, &Default::default()).unwrap();
    let mut obs = SeriesObserver::new(s.strategy, s.sampler, Some(reference));
    let out = render::render(&scene, s, &PassOptions::default(), &mut obs);
    (out.film.snapshot(), obs.into_series())
}

#[test]
fn estimated_mse_agrees_with_true_mse() {
    let res = 64;
    let reference = constant_image(res, res, exact());
    for (strategy, spp) in [(Strategy::Uniform, 16), (Strategy::Light, 8)] {
        let s = settings(strategy, SamplerKind::Independent, spp, 11);
        let (snap, series) = render_with_series(&disk_scene(res), &s, &reference);
        let (e, v) = per_pixel(&snap);
        let (zd, true_mse, est_mse) = paired_z(&e, &v);
        eprintln!("{strategy:?}: true MSE {true_mse:.4e}, estimated {est_mse:.4e}, z = {zd:.2}");
        assert!(
            zd.abs() <= z(),
            "{strategy:?}: true MSE {true_mse:.4e} vs estimated {est_mse:.4e}: z = {zd:.2} (threshold {:.2})",
            z()
        );
        // The series' last point is the same numbers.
        let last = series.last().unwrap();
        assert_eq!(series.efficiency_basis, EfficiencyBasis::TrueRelMse);
        assert_eq!(last.spp, spp);
        let te = last.true_error.unwrap();
        assert!((te.rmse.powi(2) - true_mse).abs() <= 1e-6 * true_mse + 1e-12);
        assert!((last.est_mse - est_mse).abs() <= 1e-6 * est_mse + 1e-12);
        assert!(
            (last.efficiency - 1.0 / (te.rel_mse * last.seconds)).abs() <= 1e-9 * last.efficiency
        );
    }
}

#[test]
fn variance_overstates_the_error_of_sobol_points() {
    // The per-pixel variance assumes independent samples. Sobol points on
    // this smooth two-dimensional integrand converge far faster than 1/n,
    // so the estimate must be significantly larger than the true MSE — the
    // reason `compare` ranks by the true error.
    let res = 64;
    let reference = constant_image(res, res, exact());
    let s = settings(Strategy::Light, SamplerKind::Sobol, 64, 5);
    let (snap, _) = render_with_series(&disk_scene(res), &s, &reference);
    let (e, v) = per_pixel(&snap);
    let (zd, true_mse, est_mse) = paired_z(&e, &v);
    eprintln!("sobol: true MSE {true_mse:.4e}, estimated {est_mse:.4e}, z = {zd:.2}");
    assert!(zd < -z(), "z = {zd:.2}");
}

#[test]
fn true_error_falls_with_spp() {
    // MSE ∝ 1/n for independent samples: 16× the samples, 1/16 the MSE.
    // Two independent renders (different seeds); each MSE is a mean over P
    // i.i.d. pixels, so ln(MSE) has standard error ≈ sd(e)/(mean(e)·√P)
    // (delta method), and the log ratio is z-tested against ln 16.
    let res = 64;
    let reference = constant_image(res, res, exact());
    let mut logs = Vec::new();
    for (spp, seed) in [(16u32, 1u64), (256, 2)] {
        let s = settings(Strategy::Light, SamplerKind::Independent, spp, seed);
        let (snap, series) = render_with_series(&disk_scene(res), &s, &reference);
        let (e, _) = per_pixel(&snap);
        let (m, sd) = mean_sd(&e);
        logs.push((m.ln(), sd / (m * (e.len() as f64).sqrt())));
        // Along one progressive render the recorded spp only grow.
        assert!(series.points.windows(2).all(|w| w[0].spp < w[1].spp));
        assert!(series.points.iter().all(|p| p.seconds > 0.0));
    }
    let ratio = logs[0].0 - logs[1].0;
    let se = (logs[0].1.powi(2) + logs[1].1.powi(2)).sqrt();
    let zr = (ratio - 16f64.ln()) / se;
    eprintln!("MSE(16)/MSE(256) = {:.2}, z = {zr:.2}", ratio.exp());
    assert!(ratio > 0.0, "the error did not fall");
    assert!(zr.abs() <= z(), "ln ratio {ratio:.3} vs ln 16: z = {zr:.2}");
}

#[derive(Parser)]
struct Cmd {
    #[command(flatten)]
    args: CompareArgs,
}

fn tmp(name: &str) -> std::path::PathBuf {
    let d = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join(name);
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn compare_runs_end_to_end_and_writes_its_files() {
    let dir = tmp("compare-e2e");
    let scene = dir.join("disk.json");
    std::fs::write(&scene, disk_scene(8).to_string()).unwrap();
    let argv = |out: &str| {
        vec![
            "compare".to_string(),
            scene.display().to_string(),
            "--spp".into(),
            "4".into(),
            "--reference-spp".into(),
            "32".into(),
            "--max-depth".into(),
            "1".into(),
            "--rr-depth".into(),
            "none".into(),
            "--cache-dir".into(),
            dir.join("cache").display().to_string(),
            "--out".into(),
            dir.join(out).display().to_string(),
            "--name".into(),
            "tiny".into(),
            "--quiet".into(),
        ]
    };
    let args = Cmd::parse_from(argv("a")).args;
    let r = compare::run(&args).unwrap();
    // Five strategies and the two that sample lights again with the
    // control variate, by five samplers.
    assert_eq!(r.rows.len(), 35);
    let with_cv: Vec<_> = r
        .rows
        .iter()
        .filter(|row| row.control_variate == ControlVariate::Direct)
        .collect();
    assert_eq!(with_cv.len(), 10);
    assert!(with_cv
        .iter()
        .all(|row| matches!(row.strategy, Strategy::Light | Strategy::Mis)));
    assert!(r.skipped.is_empty());
    assert!(r.reference.contains("cached as"), "{}", r.reference);
    assert!(r
        .rows
        .windows(2)
        .all(|w| w[0].efficiency >= w[1].efficiency));
    assert_eq!(r.rows[0].relative, 1.0);
    for ext in ["csv", "md", "svg", "json"] {
        let p = dir.join("a").join(format!("tiny.{ext}"));
        let text = std::fs::read_to_string(&p).unwrap();
        assert!(!text.is_empty(), "{}", p.display());
    }
    let csv = std::fs::read_to_string(dir.join("a/tiny.csv")).unwrap();
    assert_eq!(csv.lines().count(), 36);
    assert!(csv.starts_with("rank,strategy,sampler,spp,"));
    assert_eq!(csv.matches(",direct\n").count(), 10);
    let md = std::fs::read_to_string(dir.join("a/tiny.md")).unwrap();
    assert!(md.contains("| # | strategy | sampler |") && md.contains("(tiny.svg)"));
    assert!(md.contains("| mis+cv | sobol |"), "{md}");
    let svg = std::fs::read_to_string(dir.join("a/tiny.svg")).unwrap();
    assert!(svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"));
    assert_eq!(svg.matches("<polyline").count(), 35);
    let json: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("a/tiny.json")).unwrap()).unwrap();
    assert_eq!(json["series"].as_array().unwrap().len(), 35);

    // The second run finds the reference in the cache.
    let r2 = compare::run(&Cmd::parse_from(argv("b")).args).unwrap();
    assert!(r2.reference.contains("from the cache"), "{}", r2.reference);
}

#[test]
fn compare_skips_strategies_that_cannot_reach_point_lights() {
    let dir = tmp("compare-point");
    let args = Cmd::parse_from([
        "compare",
        "furnace",
        "--time",
        "0.05",
        "--samplers",
        "independent,stratified",
        "--resolution",
        "8x8",
        "--reference-spp",
        "16",
        "--max-depth",
        "2",
        "--cache-dir",
        dir.join("cache").to_str().unwrap(),
        "--out",
        dir.join("out").to_str().unwrap(),
        "--quiet",
    ])
    .args;
    let r = compare::run(&args).unwrap();
    assert_eq!(r.skipped.len(), 3, "{:?}", r.skipped);
    // light and mis, each also with the control variate, by two samplers.
    assert_eq!(r.rows.len(), 8);
    assert!(r
        .rows
        .iter()
        .all(|row| matches!(row.strategy, Strategy::Light | Strategy::Mis)));
    // Stratified needs its count in advance: set from the measured rate.
    assert!(r
        .rows
        .iter()
        .filter(|row| row.sampler == SamplerKind::Stratified)
        .all(|row| row.note.is_some()));
}

/// A render split by sample index adds up to the render in one piece: the
/// films of samples 0..5 and 5..16 summed are the film of 0..16, pixel by
/// pixel, to f64 rounding (what a farm of workers relies on).
#[test]
fn batches_of_samples_add_up_to_the_whole_render() {
    let text = radiant::scene::bundled("cornell-box").unwrap();
    let scene = radiant::scene::load_str(text, &Default::default()).unwrap();
    for sampler in [
        SamplerKind::Independent,
        SamplerKind::Sobol,
        SamplerKind::Stratified,
    ] {
        let settings = Settings {
            spp: Some(16),
            sampler,
            resolution: Some([32, 32]),
            ..Settings::default()
        };
        let whole = render::render_samples(&scene, &settings, 0, 16, &render::NoObserver);
        let a = render::render_samples(&scene, &settings, 0, 5, &render::NoObserver);
        let b = render::render_samples(&scene, &settings, 5, 11, &render::NoObserver);
        let full = render::render(
            &scene,
            &settings,
            &PassOptions::default(),
            &mut render::NoObserver,
        );
        for (i, w) in whole.film.pixels.iter().enumerate() {
            for k in 0..3 {
                let parts = a.film.pixels[i].sum[k] + b.film.pixels[i].sum[k];
                let tol = 1e-12 * w.sum[k].abs().max(1e-30);
                assert!(
                    (parts - w.sum[k]).abs() <= tol,
                    "{sampler:?} pixel {i}: {parts} vs {}",
                    w.sum[k]
                );
                let prog = full.film.pixels[i].sum[k];
                assert!(
                    (prog - w.sum[k]).abs() <= tol,
                    "{sampler:?} pixel {i}: progressive {prog} vs {}",
                    w.sum[k]
                );
            }
        }
        assert_eq!(whole.film.spp, 16);
    }
}
