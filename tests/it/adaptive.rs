//! Asking for an error, not a sample count (issue 18): a render with a
//! `target_error` stops where its estimated relative RMSE reaches it, the
//! true error against the Mitsuba reference agrees with that estimate within
//! its standard error, and adaptive sampling gets there with fewer samples
//! and a bias too small to measure. Adaptive images are the same at any
//! thread count.
//!
//! Most tests use the independent sampler, whose per-pixel sample variance
//! is an unbiased estimate of each pixel's error. A QMC render with a target
//! splits each pixel's samples into two independent randomizations and
//! estimates its error from their spread; the last tests check that
//! estimate against the true error.

use crate::common::server::*;
use crate::common::stats;

use radiant::render::{self, Image, NoObserver, PassOptions, SamplerKind, Settings, Snapshot};
use serde_json::json;

/// Tests of this module that take a z threshold.
const Z_TESTS: usize = 20;

fn reference() -> (Image, u32) {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/references");
    let image = radiant::image::read_exr(&dir.join("cornell-box.exr")).unwrap();
    let meta: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("cornell-box.json")).unwrap())
            .unwrap();
    (image, meta["spp"].as_u64().unwrap() as u32)
}

/// The Cornell box as its reference was rendered, to `target`.
fn settings(target: f64, adaptive: bool) -> Settings {
    Settings {
        spp: Some(4096),
        max_depth: 7,
        rr_depth: Some(4),
        sampler: SamplerKind::Independent,
        seed: 11,
        target_error: Some(target),
        adaptive,
        ..Settings::default()
    }
}

fn cornell() -> radiant::render::Scene {
    let text = radiant::scene::bundled("cornell-box").unwrap();
    radiant::scene::load_str(text, &Default::default()).unwrap()
}

/// The true relMSE against the reference, with its standard error over the
/// pixel-channel terms.
fn true_rel_mse(img: &Image, reference: &Image) -> (f64, f64) {
    let terms: Vec<f64> = img
        .data
        .iter()
        .zip(&reference.data)
        .flat_map(|(a, b)| {
            (0..3).map(move |k| {
                let d = a[k] as f64 - b[k] as f64;
                d * d / ((b[k] as f64).powi(2) + 0.01)
            })
        })
        .collect();
    let n = terms.len() as f64;
    let mean = terms.iter().sum::<f64>() / n;
    let var = terms.iter().map(|t| (t - mean).powi(2)).sum::<f64>() / (n - 1.0);
    (mean, (var / n).sqrt())
}

/// Checks a target-error render of the Cornell box against the reference
/// and returns (true relMSE, mean spp).
fn check_target(label: &str, target: f64, adaptive: bool) -> (f64, f64) {
    let (reference, ref_spp) = reference();
    let scene = cornell();
    let s = settings(target, adaptive);
    let out = render::render(&scene, &s, &PassOptions::default(), &mut NoObserver);
    let p = &out.progress;
    assert_eq!(p.target_met, Some(true), "{label}: {p:?}");
    let est = out.film.estimated_rel_mse();
    let snap: Snapshot = out.film.snapshot();
    let snap_est = snap.error().rel_mse;
    assert!(
        (est - snap_est).abs() <= 1e-4 * snap_est,
        "{label}: the film's and the snapshot's estimates agree: {est} vs {snap_est}"
    );
    assert!(est <= target * target, "{label}: stopped at {est}");
    assert_eq!(p.error, Some(est.sqrt()));

    // The true relMSE holds ours plus the reference's own variance (the
    // same estimator family at ref_spp samples: ours scaled by the ratio).
    let (truth, se) = true_rel_mse(&snap.mean, &reference);
    let expected = est * (1.0 + p.mean_spp / ref_spp as f64);
    let z = stats::sidak_z(Z_TESTS, 0.01);
    assert!(
        (truth - expected).abs() <= z * se + 0.01 * expected,
        "{label}: true relMSE {truth:.3e} vs estimated {expected:.3e} (SE {se:.1e})"
    );
    // The promise: the true relative RMSE at the stop is within
    // ±20% of the target.
    let rel_rmse = truth.sqrt();
    assert!(
        (rel_rmse / target - 1.0).abs() <= 0.2,
        "{label}: true relative RMSE {rel_rmse:.4} for a target of {target}"
    );
    (truth, p.mean_spp)
}

#[test]
fn adaptive_target_error_is_met_and_the_estimate_is_the_true_error() {
    let (_, uniform_spp) = check_target("uniform 3%", 0.03, false);
    let (_, adaptive_spp) = check_target("adaptive 3%", 0.03, true);
    assert!(
        adaptive_spp < uniform_spp,
        "adaptive took {adaptive_spp:.1} spp on average, uniform {uniform_spp:.1}"
    );
}

#[test]
fn adaptive_sampling_has_no_measurable_bias() {
    // Chunks stop on their own variance: the image mean per channel must
    // still agree with the reference within the standard error of the
    // difference (ours per pixel, plus the reference's, as above).
    let (reference, ref_spp) = reference();
    let scene = cornell();
    let out = render::render(
        &scene,
        &settings(0.03, true),
        &PassOptions::default(),
        &mut NoObserver,
    );
    let snap = out.film.snapshot();
    let counts: std::collections::BTreeSet<u32> = out.film.chunk_spp.iter().copied().collect();
    assert!(counts.len() > 4, "chunks got different counts: {counts:?}");
    let n = snap.mean.data.len() as f64;
    let z = stats::sidak_z(Z_TESTS, 0.01);
    for k in 0..3 {
        let (mut diff, mut var) = (0.0f64, 0.0f64);
        for (i, (m, r)) in snap.mean.data.iter().zip(&reference.data).enumerate() {
            diff += m[k] as f64 - r[k] as f64;
            let own = snap.variance.data[i][k] as f64;
            let spp = out.film.pixel_spp(i) as f64;
            var += own * (1.0 + spp / ref_spp as f64);
        }
        let (bias, se) = (diff / n, var.sqrt() / n);
        let level = reference.data.iter().map(|p| p[k] as f64).sum::<f64>() / n;
        assert!(
            bias.abs() <= z * se,
            "channel {k}: mean error {bias:.2e} ({:.3}% of the mean), SE {se:.1e}",
            100.0 * bias / level
        );
    }
}

#[test]
fn adaptive_images_are_the_same_at_any_thread_count() {
    let scene = cornell();
    let s = Settings {
        resolution: Some([64, 64]),
        ..settings(0.05, true)
    };
    let run = |threads| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        // Short passes: the frames fall differently, the image must not.
        let options = PassOptions {
            pass_seconds: 0.001 * threads as f64,
            ..PassOptions::default()
        };
        pool.install(|| render::render(&scene, &s, &options, &mut NoObserver))
    };
    let (a, b) = (run(1), run(2));
    assert_eq!(a.film.chunk_spp, b.film.chunk_spp);
    assert_eq!(a.progress.target_met, Some(true));
    let (ma, mb) = (a.film.mean(), b.film.mean());
    assert!(ma.data == mb.data, "the images differ");
}

#[test]
fn adaptive_settings_are_checked() {
    let bad = |s: Settings| s.validate().unwrap_err().key;
    assert_eq!(
        bad(Settings {
            adaptive: true,
            ..Settings::default()
        }),
        "adaptive"
    );
    for e in [0.0, -0.1, 1.5, f64::NAN] {
        assert_eq!(
            bad(Settings {
                target_error: Some(e),
                ..Settings::default()
            }),
            "target_error"
        );
    }
    // A target alone may end a render: no spp cap needed.
    Settings {
        spp: None,
        target_error: Some(0.01),
        ..Settings::default()
    }
    .validate()
    .unwrap();
}

#[test]
fn adaptive_target_is_capped_by_spp_and_says_it_was_not_met() {
    let scene = cornell();
    let s = Settings {
        spp: Some(8),
        resolution: Some([32, 32]),
        ..settings(0.001, true)
    };
    let out = render::render(&scene, &s, &PassOptions::default(), &mut NoObserver);
    assert_eq!(out.progress.target_met, Some(false));
    assert_eq!(out.progress.spp, 8);
    assert!(!out.cancelled);
    assert!(out.progress.error.unwrap() > 0.001);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn adaptive_job_shows_error_and_target() {
    let (_state, router) = start(config("target-error")).await;
    let spec = spec();
    let body = json!({"scene": "cornell-box", "settings": {
        "spp": 2048, "resolution": [32, 32], "sampler": "independent",
        "target_error": 0.05, "adaptive": true}});
    let (s, job) = post_json(&router, &body).await;
    assert_eq!(s, axum::http::StatusCode::CREATED, "{job}");
    check_schema(&spec, "Job", &job);
    assert_eq!(job["progress"]["target_error"], 0.05);
    let id = job["id"].as_str().unwrap().to_string();
    let done = wait_job(&router, &id, status_is("completed")).await;
    check_schema(&spec, "Job", &done);
    let p = &done["progress"];
    assert_eq!(p["target_met"], true, "{done}");
    let e = p["error"].as_f64().unwrap();
    assert!(e > 0.0 && e <= 0.05, "{p}");
    assert!(p["mean_spp"].as_f64().unwrap() >= p["spp"].as_f64().unwrap());
    assert_eq!(p["fraction"], 1.0);

    let (s, err) = post_json(
        &router,
        &json!({"scene": "cornell-box", "settings": {"adaptive": true}}),
    )
    .await;
    assert_eq!(s, axum::http::StatusCode::UNPROCESSABLE_ENTITY, "{err}");
    assert!(
        err["error"]["path"].as_str().unwrap().contains("adaptive"),
        "{err}"
    );
}

/// The Mitsuba reference's own relMSE against the exact image: it samples
/// independently, so it is ours with the independent sampler per sample
/// over its count (estimated from a short render of ours, whose sample
/// variance is unbiased for it).
fn reference_rel_mse(ref_spp: u32) -> f64 {
    let s = Settings {
        spp: Some(16),
        target_error: None,
        seed: 77,
        ..settings(1.0, false)
    };
    let out = render::render(&cornell(), &s, &PassOptions::default(), &mut NoObserver);
    out.film.estimated_rel_mse() * 16.0 / ref_spp as f64
}

/// Per pixel, the mean over channels of a relMSE term: pixels are
/// independent (each has its own scrambles), channels of one pixel are not.
fn per_pixel(f: impl Fn(usize, usize) -> f64, pixels: usize) -> Vec<f64> {
    (0..pixels)
        .map(|i| (0..3).map(|k| f(i, k)).sum::<f64>() / 3.0)
        .collect()
}

fn mean_and_se(t: &[f64]) -> (f64, f64) {
    let n = t.len() as f64;
    let m = t.iter().sum::<f64>() / n;
    let v = t.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0);
    (m, (v / n).sqrt())
}

/// Sobol's error estimate from two independent randomizations is the true
/// error. The estimate is a mean over P independent pixels of terms
/// V_p·χ²₁-like (one degree of freedom a pixel and channel: from K groups a
/// variance estimate has relative spread √(2/(K − 1)), √2 here), so its
/// standard error is the spread of the per-pixel terms over √P — about
/// √(2/3P)·(spread of V_p) ≈ 1% on 256². It is compared, both over
/// (ref² + 0.01) as the true relMSE is defined, with the measured
/// error (x − ref)², whose per-pixel terms come from the same pixels, so
/// the standard error of the difference is taken from the per-pixel
/// differences; the reference's own relMSE (0.4% in relative RMSE) is
/// subtracted. The iid estimate from the same film overstates the error by
/// many standard errors: the problem the groups solve.
#[test]
fn qmc_error_estimate_from_two_randomizations_is_the_true_error() {
    let (reference, ref_spp) = reference();
    let ref_rel = reference_rel_mse(ref_spp);
    let scene = cornell();
    let z = stats::sidak_z(Z_TESTS, 0.01);
    for spp in [16u32, 64, 256] {
        // A target that is never met: the render runs to its cap, grouped.
        let s = Settings {
            spp: Some(spp),
            sampler: SamplerKind::Sobol,
            ..settings(1e-6, false)
        };
        let out = render::render(&scene, &s, &PassOptions::default(), &mut NoObserver);
        assert!(out.film.is_grouped());
        assert_eq!(out.film.spp, spp);
        let snap = out.film.snapshot();
        let pixels = snap.mean.data.len();
        // The variance estimate is checked with the reference's
        // denominators, as the true error has them.
        let den = |i: usize, k: usize| (reference.data[i][k] as f64).powi(2) + 0.01;
        let est_terms = per_pixel(|i, k| snap.variance.data[i][k] as f64 / den(i, k), pixels);
        // The film's estimate divides by its own mean² + 0.01: at low spp
        // a heavy-tailed pixel's large sample raises both the spread and
        // the denominator, so that estimate runs low by O(its relMSE) there.
        let own = out.film.estimated_rel_mse();
        let true_terms = per_pixel(
            |i, k| {
                let r = reference.data[i][k] as f64;
                (snap.mean.data[i][k] as f64 - r).powi(2) / (r * r + 0.01)
            },
            pixels,
        );
        let (est, est_se) = mean_and_se(&est_terms);
        let (measured, _) = mean_and_se(&true_terms);
        let truth = measured - ref_rel;
        let diffs: Vec<f64> = est_terms
            .iter()
            .zip(&true_terms)
            .map(|(a, b)| a - b)
            .collect();
        let (_, diff_se) = mean_and_se(&diffs);
        eprintln!(
            "sobol {spp} spp: estimated rel. RMSE {:.5} (SE of relMSE {est_se:.2e}; with its own denominators {:.5}), true {:.5} (reference's own {:.5} taken off)",
            est.sqrt(),
            own.sqrt(),
            truth.sqrt(),
            ref_rel.sqrt()
        );
        assert!(
            (est - truth).abs() <= z * diff_se,
            "{spp} spp: estimated relMSE {est:.4e}, true {truth:.4e}, SE of the difference {diff_se:.1e}"
        );

        // The iid estimate the same samples give (sum and sum² per pixel).
        let n = spp as f64;
        let iid_terms = per_pixel(
            |i, k| {
                let a = &out.film.pixels[i];
                let m = a.sum[k] / n;
                let s2 = ((a.sum2[k] - n * m * m) / (n - 1.0)).max(0.0);
                s2 / n / den(i, k)
            },
            pixels,
        );
        let diffs: Vec<f64> = iid_terms
            .iter()
            .zip(&true_terms)
            .map(|(a, b)| a - b)
            .collect();
        let (over, over_se) = mean_and_se(&diffs);
        let over = over + ref_rel;
        eprintln!("  the iid estimate: rel. RMSE {:.5}", (truth + over).sqrt());
        assert!(
            over > z * over_se,
            "{spp} spp: the iid estimate overstates Sobol's error (by {over:.2e}, SE {over_se:.1e})"
        );
    }
}

/// A Sobol render to a target stops where its true error is the target
/// (within the issue's ±20%), and its image mean agrees with the
/// reference's.
#[test]
fn qmc_target_error_is_met_at_the_true_error() {
    let (reference, ref_spp) = reference();
    let ref_rel = reference_rel_mse(ref_spp);
    let scene = cornell();
    let z = stats::sidak_z(Z_TESTS, 0.01);
    for adaptive in [false, true] {
        let target = 0.03;
        let s = Settings {
            sampler: SamplerKind::Sobol,
            ..settings(target, adaptive)
        };
        let out = render::render(&scene, &s, &PassOptions::default(), &mut NoObserver);
        assert_eq!(out.progress.target_met, Some(true));
        let est = out.film.estimated_rel_mse();
        assert!(est <= target * target);
        let snap = out.film.snapshot();
        let (measured, se) = true_rel_mse(&snap.mean, &reference);
        let truth = measured - ref_rel;
        let rel_rmse = truth.sqrt();
        eprintln!(
            "sobol to {target} (adaptive {adaptive}): {:.1} spp, estimated {:.4}, true {rel_rmse:.4} (SE of relMSE {se:.1e})",
            out.progress.mean_spp,
            est.sqrt()
        );
        assert!(
            (rel_rmse / target - 1.0).abs() <= 0.2,
            "adaptive {adaptive}: true relative RMSE {rel_rmse:.4} for a target of {target}"
        );
        let n = snap.mean.data.len() as f64;
        for k in 0..3 {
            let (mut d, mut v) = (0.0f64, 0.0f64);
            for (i, (m, r)) in snap.mean.data.iter().zip(&reference.data).enumerate() {
                d += m[k] as f64 - r[k] as f64;
                let spp = out.film.pixel_spp(i) as f64;
                // The reference's variance: the iid one scaled by the counts.
                let a = &out.film.pixels[i];
                let mk = a.sum[k] / spp;
                let s2 = ((a.sum2[k] - spp * mk * mk) / (spp - 1.0)).max(0.0);
                v += snap.variance.data[i][k] as f64 + s2 / ref_spp as f64;
            }
            let (bias, se) = (d / n, v.sqrt() / n);
            assert!(
                bias.abs() <= z * se,
                "adaptive {adaptive}, channel {k}: mean error {bias:.2e}, SE {se:.1e}"
            );
        }
    }
}
