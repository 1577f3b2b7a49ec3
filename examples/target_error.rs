//! Measures target-error renders against references (issue 18): for each
//! target, uniform and adaptive, the estimated and the true relative RMSE
//! at the stop, the samples and seconds it took, and the bias of the image
//! mean; and what splitting a QMC render into two randomizations costs.
//!
//! ```text
//! cargo run --release --example target_error -- SCENE TARGET... [--sampler S] [--seed N]
//! cargo run --release --example target_error -- SCENE --cost SPP
//! ```
//!
//! `--cost SPP` renders SPP samples a pixel in one sequence and in two
//! randomizations (as a target-error render does) and prints both true
//! errors: the price of the honest estimate.
//!
//! SCENE `cornell-box` is checked against the bundled Mitsuba reference
//! (scenes/references, 16 896 spp, 7 bounces); `small-light` (direct light,
//! `max_depth` 1) against a reference rendered here with the independent
//! sampler at 4096 spp, cached under the system's temp directory, whose
//! per-pixel variance is its own sample variance. The true relMSE is
//! measured against the reference minus the reference's own share
//! (E[(x − ref)²] = Var x + Var ref for independent renders).

use radiant::render::{self, Image, NoObserver, PassOptions, SamplerKind, Settings};
use std::time::Instant;

struct Reference {
    image: Image,
    /// Σ over pixels and channels of the reference's variance over
    /// (ref² + 0.01), divided by 3·pixels: its own relMSE.
    rel_mse: f64,
    /// Per channel, the variance of the reference's image mean.
    mean_var: [f64; 3],
}

fn scene(name: &str) -> radiant::render::Scene {
    let text = radiant::scene::bundled(name).expect("a bundled scene");
    radiant::scene::load_str(text, &Default::default()).expect("the scene loads")
}

fn base(name: &str) -> Settings {
    match name {
        "cornell-box" => Settings {
            max_depth: 7,
            rr_depth: Some(4),
            ..Settings::default()
        },
        "small-light" => Settings {
            max_depth: 1,
            rr_depth: None,
            ..Settings::default()
        },
        _ => panic!("no reference for {name}: cornell-box or small-light"),
    }
}

fn reference(name: &str) -> Reference {
    if name == "cornell-box" {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/references");
        let image = radiant::image::read_exr(&dir.join("cornell-box.exr")).unwrap();
        let meta: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(dir.join("cornell-box.json")).unwrap())
                .unwrap();
        let ref_spp = meta["spp"].as_f64().unwrap();
        // Mitsuba's path tracer samples independently: its relMSE is ours
        // with the independent sampler at one sample, over its count.
        let s = Settings {
            spp: Some(64),
            sampler: SamplerKind::Independent,
            seed: 999,
            ..base(name)
        };
        let out = render::render(&scene(name), &s, &PassOptions::default(), &mut NoObserver);
        let per_sample = out.film.estimated_rel_mse() * 64.0;
        let pixels = image.data.len() as f64;
        let rgb = &meta["noise_rmse_est_rgb"];
        let mean_var = [0, 1, 2].map(|k| rgb[k].as_f64().unwrap().powi(2) / pixels);
        return Reference {
            image,
            rel_mse: per_sample / ref_spp,
            mean_var,
        };
    }
    let cache = std::env::temp_dir().join(format!("radiant-{name}-reference-4096.exr"));
    let var_cache = cache.with_extension("var.exr");
    let (image, var) = if cache.exists() && var_cache.exists() {
        (
            radiant::image::read_exr(&cache).unwrap(),
            radiant::image::read_exr(&var_cache).unwrap(),
        )
    } else {
        eprintln!("rendering the {name} reference (independent, 4096 spp)…");
        let s = Settings {
            spp: Some(4096),
            sampler: SamplerKind::Independent,
            seed: 424242,
            ..base(name)
        };
        let out = render::render(&scene(name), &s, &PassOptions::default(), &mut NoObserver);
        let snap = out.film.snapshot();
        radiant::image::write(&snap.mean, &cache, 0.0).unwrap();
        radiant::image::write(&snap.variance, &var_cache, 0.0).unwrap();
        (snap.mean, snap.variance)
    };
    let n = image.data.len() as f64;
    let mut rel = 0.0;
    let mut mean_var = [0.0; 3];
    for (r, v) in image.data.iter().zip(&var.data) {
        for k in 0..3 {
            rel += v[k] as f64 / ((r[k] as f64).powi(2) + 0.01);
            mean_var[k] += v[k] as f64 / (n * n);
        }
    }
    Reference {
        image,
        rel_mse: rel / (3.0 * n),
        mean_var,
    }
}

/// The relMSE of `img` against the reference, and its standard error over
/// the pixels (the pixels' errors are independent).
fn measured_rel_mse(img: &Image, r: &Image) -> (f64, f64) {
    mean_and_se(&terms(img, r))
}

fn mean_and_se(terms: &[f64]) -> (f64, f64) {
    let n = terms.len() as f64;
    let mean = terms.iter().sum::<f64>() / n;
    let var = terms.iter().map(|t| (t - mean).powi(2)).sum::<f64>() / (n - 1.0);
    (mean, (var / n).sqrt())
}

/// Per pixel, the mean over channels of (x − ref)² / (ref² + 0.01).
fn terms(img: &Image, r: &Image) -> Vec<f64> {
    img.data
        .iter()
        .zip(&r.data)
        .map(|(a, b)| {
            (0..3)
                .map(|k| {
                    let d = a[k] as f64 - b[k] as f64;
                    d * d / ((b[k] as f64).powi(2) + 0.01)
                })
                .sum::<f64>()
                / 3.0
        })
        .collect()
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let name = args.first().expect("SCENE TARGET...").clone();
    let mut targets = Vec::new();
    let mut sampler = SamplerKind::Sobol;
    let mut seed = 5u64;
    let mut cost = None;
    let mut it = args[1..].iter();
    while let Some(a) = it.next() {
        match a.as_str() {
            "--sampler" => sampler = it.next().unwrap().parse().unwrap(),
            "--seed" => seed = it.next().unwrap().parse().unwrap(),
            "--cost" => cost = Some(it.next().unwrap().parse::<u32>().unwrap()),
            t => targets.push(t.parse::<f64>().expect("a target such as 0.01")),
        }
    }
    let r = reference(&name);
    let sc = scene(&name);
    println!(
        "{name}: {} sampler, seed {seed}, {} threads; the reference's own relative RMSE {:.4} (subtracted)",
        sampler.name(),
        rayon::current_num_threads(),
        r.rel_mse.sqrt()
    );
    if let Some(spp) = cost {
        let mut both = Vec::new();
        for (label, target) in [("one sequence", None), ("two randomizations", Some(1e-9))] {
            let s = Settings {
                spp: Some(spp),
                sampler,
                seed,
                target_error: target,
                ..base(&name)
            };
            let out = render::render(&sc, &s, &PassOptions::default(), &mut NoObserver);
            assert_eq!(out.film.spp, spp);
            let t = terms(&out.film.mean(), &r.image);
            let (m, se) = mean_and_se(&t);
            println!(
                "{spp} spp, {label}: true relMSE {:.4e} ± {se:.1e}",
                m - r.rel_mse
            );
            both.push(t);
        }
        // The same pixels in both: the standard error of the difference
        // from the per-pixel differences.
        let d: Vec<f64> = both[1].iter().zip(&both[0]).map(|(a, b)| a - b).collect();
        let (m, se) = mean_and_se(&d);
        println!("two randomizations − one sequence: {m:.4e} ± {se:.1e}");
        return;
    }
    println!();
    println!("| target | sampling | mean spp | seconds | M samples/s | estimated rel. RMSE | true rel. RMSE (± SE) | true / target | bias of the image mean, R G B (z) |");
    println!("| ---: | --- | ---: | ---: | ---: | ---: | ---: | ---: | --- |");
    for &target in &targets {
        for adaptive in [false, true] {
            let s = Settings {
                spp: None,
                sampler,
                seed,
                target_error: Some(target),
                adaptive,
                ..base(&name)
            };
            let t0 = Instant::now();
            let out = render::render(&sc, &s, &PassOptions::default(), &mut NoObserver);
            let secs = t0.elapsed().as_secs_f64();
            let snap = out.film.snapshot();
            let est = out.film.estimated_rel_mse();
            let (m, se) = measured_rel_mse(&snap.mean, &r.image);
            let truth = (m - r.rel_mse).max(0.0);
            // d√x = dx / (2√x).
            let true_rmse = truth.sqrt();
            let rmse_se = se / (2.0 * true_rmse.max(1e-12));
            let n = snap.mean.data.len() as f64;
            let bias: Vec<String> = (0..3)
                .map(|k| {
                    let (mut d, mut v, mut level) = (0.0f64, 0.0f64, 0.0f64);
                    for (i, (a, b)) in snap.mean.data.iter().zip(&r.image.data).enumerate() {
                        d += a[k] as f64 - b[k] as f64;
                        v += snap.variance.data[i][k] as f64;
                        level += b[k] as f64;
                    }
                    let se = (v / (n * n) + r.mean_var[k]).sqrt();
                    format!("{:+.3}% ({:+.1})", 100.0 * d / level, (d / n) / se)
                })
                .collect();
            println!(
                "| {target} | {} | {:.1} | {secs:.2} | {:.2} | {:.4} | {true_rmse:.4} ± {rmse_se:.5} | {:.2} | {} |",
                if adaptive { "adaptive" } else { "uniform" },
                out.progress.mean_spp,
                out.progress.paths as f64 / secs / 1e6,
                est.sqrt(),
                true_rmse / target,
                bias.join(", ")
            );
        }
    }
}
