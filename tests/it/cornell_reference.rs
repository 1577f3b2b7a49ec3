//! The Cornell box converges to Mitsuba 3's reference
//! (scenes/references/cornell-box.exr:
//! Mitsuba's path tracer, 16 896 spp, the same box filter, 7 bounces,
//! roulette from bounce 4).
//!
//! As Mitsuba's own render tests do, each pixel and channel is z-tested with
//! our per-pixel variance of the mean, the threshold Šidák-corrected over all
//! of them at family-wise α = 0.01, and at least 99.75% must pass. The
//! reference's own per-pixel variance is not stored; it is taken as ours
//! scaled by the ratio of sample counts (the same estimator family), which at
//! 64 vs 16 896 spp adds 0.4% to the variance.

use crate::common::stats;

use radiant::render::{self, NoObserver, PassOptions, SamplerKind, Settings, Strategy};

fn reference() -> (radiant::render::Image, u32) {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/references");
    let img = radiant::image::read_exr(&dir.join("cornell-box.exr")).unwrap();
    let meta: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("cornell-box.json")).unwrap())
            .unwrap();
    (img, meta["spp"].as_u64().unwrap() as u32)
}

fn check(strategy: Strategy, sampler: SamplerKind, spp: u32) {
    let (reference, ref_spp) = reference();
    let text = radiant::scene::bundled("cornell-box").unwrap();
    let scene = radiant::scene::load_str(text, &Default::default()).unwrap();
    let settings = Settings {
        spp: Some(spp),
        max_depth: 7,
        rr_depth: Some(4),
        strategy,
        sampler,
        seed: 3,
        ..Settings::default()
    };
    let out = render::render(&scene, &settings, &PassOptions::default(), &mut NoObserver);
    let snap = out.film.snapshot();
    assert_eq!(
        (snap.mean.width, snap.mean.height),
        (reference.width, reference.height)
    );

    let n = snap.mean.data.len() * 3;
    let z = stats::sidak_z(n, 0.01);
    let scale = 1.0 + spp as f64 / ref_spp as f64;
    let mut pass = 0usize;
    let (mut sum, mut sum_ref) = ([0.0f64; 3], [0.0f64; 3]);
    for ((m, v), r) in snap
        .mean
        .data
        .iter()
        .zip(&snap.variance.data)
        .zip(&reference.data)
    {
        for k in 0..3 {
            let d = (m[k] as f64 - r[k] as f64).abs();
            let sd = (v[k] as f64 * scale).sqrt();
            if d <= z * sd + 1e-6 * (r[k] as f64).abs().max(1e-3) {
                pass += 1;
            }
            sum[k] += m[k] as f64;
            sum_ref[k] += r[k] as f64;
        }
    }
    let fraction = pass as f64 / n as f64;
    assert!(
        fraction >= 0.9975,
        "{strategy:?}/{sampler:?}: only {:.3}% of pixel channels within {z:.2} standard errors of the reference",
        100.0 * fraction
    );
    for k in 0..3 {
        let rel = (sum[k] - sum_ref[k]).abs() / sum_ref[k];
        assert!(
            rel < 0.005,
            "{strategy:?}/{sampler:?}: channel {k} mean differs by {:.3}%",
            100.0 * rel
        );
    }
}

#[test]
fn cornell_box_matches_mitsuba_mis_sobol() {
    check(Strategy::Mis, SamplerKind::Sobol, 64);
}

/// Light sampling with independent samples has heavier per-pixel tails (rare
/// large NEE contributions); at 64 spp the sample variance of those pixels
/// underestimates the true one and the normal approximation of the z-test
/// fails for 0.34% of pixel channels. 256 spp makes it valid again.
#[test]
fn cornell_box_matches_mitsuba_light_independent() {
    check(Strategy::Light, SamplerKind::Independent, 256);
}
