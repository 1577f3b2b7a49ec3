//! Convergence rates on a smooth direct-lighting case: RMSE against the exact
//! answer over N samples falls as N^-1/2 for independent samples and clearly
//! faster for stratified and quasi-Monte Carlo points (docs/testing.md).
//!
//! The case: a Lambertian point under an unoccluded disk light, estimated by
//! light sampling, so each sample is a smooth function of two dimensions.
//! Every pixel of a pinpoint camera is an independent replicate; RMSE is
//! taken over pixels and averaged over seeds, and the slope is fitted by
//! least squares on log RMSE against log N.

use crate::common::stats;

use radiant::render::{SamplerKind, Settings, Strategy};
use serde_json::json;

fn slope(sampler: SamplerKind) -> f64 {
    let (rho, le, r, h) = (0.8, 2.0, 0.5, 1.0);
    let scene = json!({
        "camera": {"type": "perspective", "from": [0, -2, 0.5], "to": [0, 0, 0], "up": [0, 0, 1], "fov": 1e-4, "resolution": [16, 16]},
        "materials": {"floor": {"type": "diffuse", "albedo": rho}},
        "shapes": [
            {"type": "quad", "material": "floor", "transform": [{"scale": 10}]},
            {"type": "disk", "emission": le, "transform": [{"scale": r}, {"rotate": {"axis": [1, 0, 0], "angle": 180}}, {"translate": [0, 0, h]}]}
        ]
    });
    let exact = rho * le * r * r / (r * r + h * h);
    let ns = [16u32, 64, 256, 1024];
    let mut pts = Vec::new();
    for &n in &ns {
        let mut mse = 0.0;
        let seeds = 4;
        for seed in 0..seeds {
            let settings = Settings {
                spp: Some(n),
                max_depth: 1,
                rr_depth: None,
                strategy: Strategy::Light,
                sampler,
                seed,
                ..Settings::default()
            };
            let (s, _) = stats::render_json(&scene, &settings);
            mse += s
                .mean
                .data
                .iter()
                .map(|p| (p[0] as f64 - exact).powi(2))
                .sum::<f64>()
                / s.mean.data.len() as f64;
        }
        pts.push(((n as f64).ln(), (mse / seeds as f64).sqrt().ln()));
    }
    let k = pts.len() as f64;
    let (mx, my) = (
        pts.iter().map(|p| p.0).sum::<f64>() / k,
        pts.iter().map(|p| p.1).sum::<f64>() / k,
    );
    let num: f64 = pts.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    let den: f64 = pts.iter().map(|p| (p.0 - mx).powi(2)).sum();
    num / den
}

#[test]
fn independent_converges_at_one_over_root_n() {
    let s = slope(SamplerKind::Independent);
    assert!((-0.6..=-0.4).contains(&s), "slope {s:.3}");
}

#[test]
fn stratified_and_qmc_converge_faster() {
    for sampler in [
        SamplerKind::Stratified,
        SamplerKind::Sobol,
        SamplerKind::Halton,
        SamplerKind::Hammersley,
    ] {
        let s = slope(sampler);
        eprintln!("{sampler:?}: slope {s:.3}");
        assert!(
            s < -0.75,
            "{sampler:?}: slope {s:.3}, not clearly steeper than -1/2"
        );
    }
}
