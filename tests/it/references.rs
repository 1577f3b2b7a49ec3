//! The bundled scenes with references converge to them: the Cornell box and
//! the Cornell box lit by a small sphere (`cornell-sphere`), each rendered by
//! Mitsuba 3, an independent renderer (scenes/references/: its path tracer,
//! 16 896 and 16 384 spp, the same box filter, 7 bounces, roulette from
//! bounce 4).
//!
//! As Mitsuba's own render tests do, each pixel and channel is z-tested with
//! our per-pixel variance of the mean plus the reference's, the threshold
//! Šidák-corrected over all of them at family-wise α = 0.01, and at least
//! 99.75% must pass; and the image means agree per channel within their
//! standard errors. The reference's per-pixel variance comes from the
//! spread of its passes where its maker kept it (`NAME.var.exr`); the Cornell
//! box reference has none, and its variance is taken as ours scaled by the
//! ratio of sample counts (the same estimator family), which at 64 vs 16 896
//! spp adds 0.4% to the variance.

use crate::common::stats;

use radiant::render::{
    self, ControlVariate, NoObserver, PassOptions, SamplerKind, Settings, Strategy,
};

/// A reference image, its sample count, and the per-pixel variance of its
/// mean when its maker kept one (`NAME.var.exr`).
struct Reference {
    image: radiant::render::Image,
    spp: u32,
    variance: Option<radiant::render::Image>,
}

fn reference(name: &str) -> Reference {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/references");
    let image = radiant::image::read_exr(&dir.join(format!("{name}.exr"))).unwrap();
    let meta: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join(format!("{name}.json"))).unwrap())
            .unwrap();
    let var = dir.join(format!("{name}.var.exr"));
    Reference {
        image,
        spp: meta["spp"].as_u64().unwrap() as u32,
        variance: var
            .exists()
            .then(|| radiant::image::read_exr(&var).unwrap()),
    }
}

/// Settings of the references' renders: `max_depth` 7 with roulette from
/// bounce 4, or direct light only (`max_depth` 1).
fn settings(max_depth: u32, strategy: Strategy, sampler: SamplerKind, spp: u32) -> Settings {
    Settings {
        spp: Some(spp),
        max_depth,
        rr_depth: (max_depth > 1).then_some(4),
        strategy,
        sampler,
        seed: 3,
        ..Settings::default()
    }
}

fn check(name: &str, strategy: Strategy, sampler: SamplerKind, spp: u32) {
    check_against(name, name, &settings(7, strategy, sampler, spp));
}

/// Bundled scene `scene` rendered with `settings` against reference `name`.
fn check_against(name: &str, scene: &str, settings: &Settings) {
    let (strategy, sampler) = (settings.strategy, settings.sampler);
    let Reference {
        image: reference,
        spp: ref_spp,
        variance: ref_variance,
    } = reference(name);
    let spp = settings.spp.unwrap();
    let text = radiant::scene::bundled(scene).unwrap();
    let scene = radiant::scene::load_str(text, &Default::default()).unwrap();
    let out = render::render(&scene, settings, &PassOptions::default(), &mut NoObserver);
    let snap = out.film.snapshot();
    assert_eq!(
        (snap.mean.width, snap.mean.height),
        (reference.width, reference.height)
    );

    let n = snap.mean.data.len() * 3;
    let z = stats::sidak_z(n, 0.01);
    let scale = 1.0 + spp as f64 / ref_spp as f64;
    // Pixels with no noise at all (the light seen directly, with direct
    // light only) differ by the reference's own rounding: a sum of N f32
    // samples is off by about √N ulps.
    let rounding = (ref_spp as f64).sqrt() * f32::EPSILON as f64;
    let mut pass = 0usize;
    let mut worst: Vec<(f64, String)> = Vec::new();
    let (mut sum, mut sum_ref, mut sum_var) = ([0.0f64; 3], [0.0f64; 3], [0.0f64; 3]);
    for (i, ((m, v), r)) in snap
        .mean
        .data
        .iter()
        .zip(&snap.variance.data)
        .zip(&reference.data)
        .enumerate()
    {
        for k in 0..3 {
            let d = (m[k] as f64 - r[k] as f64).abs();
            let sd = match &ref_variance {
                Some(rv) => (v[k] as f64 + rv.data[i][k] as f64).sqrt(),
                None => (v[k] as f64 * scale).sqrt(),
            };
            if d <= z * sd + rounding * (r[k] as f64).abs().max(1e-3) {
                pass += 1;
            } else {
                let (x, y) = (i % snap.mean.width as usize, i / snap.mean.width as usize);
                worst.push((
                    d / sd,
                    format!(
                        "({x}, {y}) channel {k}: {} vs {} (ours ± {:.2e}, both ± {sd:.2e})",
                        m[k],
                        r[k],
                        (v[k] as f64).sqrt()
                    ),
                ));
            }
            sum[k] += m[k] as f64;
            sum_ref[k] += r[k] as f64;
            sum_var[k] += sd * sd;
        }
    }
    let fraction = pass as f64 / n as f64;
    worst.sort_by(|a, b| b.0.total_cmp(&a.0));
    let worst: Vec<String> = worst
        .iter()
        .take(8)
        .map(|(z, s)| format!("  z = {z:.1}: {s}"))
        .collect();
    assert!(
        fraction >= 0.9975,
        "{name} {strategy:?}/{sampler:?}: only {:.3}% of pixel channels within {z:.2} standard errors of the reference; worst:\n{}",
        100.0 * fraction,
        worst.join("\n")
    );
    // The image means, per channel: their difference over its standard
    // error (the pixels' variances summed), at the Šidák threshold of three.
    let z_mean = stats::sidak_z(3, 0.01);
    let pixels = snap.mean.data.len() as f64;
    for k in 0..3 {
        let d = (sum[k] - sum_ref[k]) / pixels;
        let se = sum_var[k].sqrt() / pixels;
        assert!(
            d.abs() <= z_mean * se,
            "{name} {strategy:?}/{sampler:?}: channel {k} mean differs by {:.3}% ({:.1} standard errors)",
            100.0 * d / (sum_ref[k] / pixels),
            d / se
        );
    }
}

#[test]
fn cornell_box_matches_mitsuba_mis_sobol() {
    check("cornell-box", Strategy::Mis, SamplerKind::Sobol, 64);
}

/// Light sampling with independent samples has heavier per-pixel tails (rare
/// large NEE contributions); at 64 spp the sample variance of those pixels
/// underestimates the true one and the normal approximation of the z-test
/// fails for 0.34% of pixel channels. 256 spp makes it valid again.
#[test]
fn cornell_box_matches_mitsuba_light_independent() {
    check(
        "cornell-box",
        Strategy::Light,
        SamplerKind::Independent,
        256,
    );
}

/// The sphere light: the scene whose light sampling was 0.7% dark while a
/// shadow ray could be stopped by the light it aimed at. Its shadows are lit
/// only through bounces off the walls: at 64 spp their pixels' samples are
/// heavy-tailed and 0.3% of pixel channels fall outside the normal
/// approximation, as for light sampling in the box; 256 spp is past that.
#[test]
fn cornell_sphere_matches_mitsuba_mis_sobol() {
    check("cornell-sphere", Strategy::Mis, SamplerKind::Sobol, 256);
}

#[test]
fn cornell_sphere_matches_mitsuba_light_independent() {
    check(
        "cornell-sphere",
        Strategy::Light,
        SamplerKind::Independent,
        256,
    );
}

/// The direct control variate at every diffuse vertex of the path; light
/// sampling with independent samples at 256 spp, for the heavy tails of the
/// pixels lit only through bounces (as without it).
#[test]
fn cornell_box_matches_mitsuba_with_the_control_variate() {
    for (strategy, sampler, spp) in [
        (Strategy::Mis, SamplerKind::Sobol, 64),
        (Strategy::Light, SamplerKind::Independent, 256),
    ] {
        let settings = Settings {
            control_variate: ControlVariate::Direct,
            ..settings(7, strategy, sampler, spp)
        };
        check_against("cornell-box", "cornell-box", &settings);
    }
}
