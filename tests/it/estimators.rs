//! Every strategy × every sampler against closed-form answers
//! (docs/testing.md). Each pixel of a tiny-field-of-view camera (or of a
//! symmetric furnace) is an independent estimate of the same radiance, so the
//! mean over pixels is z-tested against the exact value, with the threshold
//! Šidák-corrected over every case in this file. Zero-variance estimators are
//! checked for equality instead.

use crate::common::stats::{assert_z, render_json, sidak_z};
use radiant::render::{SamplerKind, Settings, Strategy};
use serde_json::{json, Value};

/// Cases z-tested in this file (for the Šidák correction).
const TESTS: usize = 130;

fn z() -> f64 {
    sidak_z(TESTS, 0.01)
}

fn settings(
    strategy: Strategy,
    sampler: SamplerKind,
    spp: u32,
    max_depth: u32,
    rr: Option<u32>,
) -> Settings {
    Settings {
        spp: Some(spp),
        max_depth,
        rr_depth: rr,
        strategy,
        sampler,
        seed: 7,
        ..Settings::default()
    }
}

/// A camera with a tiny field of view looking from `from` at `to`.
fn pinpoint(from: [f64; 3], to: [f64; 3]) -> Value {
    json!({"type": "perspective", "from": from, "to": to, "up": [0, 0, 1], "fov": 1e-4, "resolution": [16, 16]})
}

/// Every sampler, for the strategies given; collects all failures.
fn each(strategies: &[Strategy], mut f: impl FnMut(Strategy, SamplerKind)) {
    for &st in strategies {
        for sa in SamplerKind::ALL {
            f(st, sa);
        }
    }
}

fn furnace(emission: f64, point_light: bool) -> Value {
    let mut sphere = json!({"type": "sphere", "material": "half", "center": [0, 0, 0], "radius": 1, "flip_normals": true});
    if emission > 0.0 {
        sphere["emission"] = json!(emission);
    }
    let lights = if point_light {
        json!([{"type": "point", "position": [0, 0, 0], "intensity": std::f64::consts::PI}])
    } else {
        json!([])
    };
    json!({
        "camera": {"type": "perspective", "from": [0, 0, 0], "to": [0, 0, -1], "up": [0, 1, 0], "fov": 60, "resolution": [16, 16]},
        "materials": {"half": {"type": "diffuse", "albedo": 0.5}},
        "shapes": [sphere],
        "lights": lights
    })
}

#[test]
fn furnace_with_a_point_light() {
    // pbrt-v4's furnace: L = Σ_{k=1..D} 0.5^k = 1 − 0.5^D.
    let scene = furnace(0.0, true);
    each(&[Strategy::Light, Strategy::Mis], |st, sa| {
        for (d, rr) in [(1u32, None), (6, Some(2))] {
            let expected = 1.0 - 0.5f64.powi(d as i32);
            let (s, p) = render_json(&scene, &settings(st, sa, 32, d, rr));
            assert_eq!(p.nan_samples, 0);
            assert_z(
                &format!("furnace point {st:?} {sa:?} depth {d}"),
                &s,
                expected,
                z(),
            );
        }
        // Without roulette every path gives exactly the answer.
        let (s, _) = render_json(&scene, &settings(st, sa, 4, 5, None));
        for px in &s.mean.data {
            assert!(
                (px[0] as f64 - (1.0 - 0.5f64.powi(5))).abs() < 1e-5,
                "{st:?} {sa:?}: {px:?}"
            );
        }
    });
}

#[test]
fn furnace_that_emits() {
    // The sphere emits 0.5 itself: L = Σ_{k=0..D} 0.5^(k+1) = 1 − 0.5^(D+1).
    let scene = furnace(0.5, false);
    each(&Strategy::ALL, |st, sa| {
        let d = 4;
        let expected = 1.0 - 0.5f64.powi(d as i32 + 1);
        let (s, _) = render_json(&scene, &settings(st, sa, 32, d, Some(2)));
        assert_z(
            &format!("emitting furnace {st:?} {sa:?}"),
            &s,
            expected,
            z(),
        );
        if matches!(st, Strategy::Cosine | Strategy::Bsdf) {
            // Cosine sampling of a diffuse furnace has zero variance.
            let (s, _) = render_json(&scene, &settings(st, sa, 2, d, None));
            for px in &s.mean.data {
                assert!(
                    (px[0] as f64 - expected).abs() < 1e-5,
                    "{st:?} {sa:?}: {px:?}"
                );
            }
        }
    });
}

/// A large Lambertian floor in z = 0 facing up, of material "floor".
fn receiver(_rho: f64) -> Value {
    json!({"type": "quad", "material": "floor", "transform": [{"scale": 10}]})
}

#[test]
fn disk_light_over_a_lambertian_point() {
    // E = π·Le·R²/(R² + h²); pixel radiance = ρE/π.
    let (rho, le, r, h) = (0.8, 2.0, 0.5, 1.0);
    let scene = json!({
        "camera": pinpoint([0.0, -2.0, 0.5], [0.0, 0.0, 0.0]),
        "materials": {"floor": {"type": "diffuse", "albedo": rho}},
        "shapes": [
            receiver(rho),
            {"type": "disk", "emission": le, "transform": [{"scale": r}, {"rotate": {"axis": [1, 0, 0], "angle": 180}}, {"translate": [0, 0, h]}]}
        ]
    });
    let expected = rho * le * r * r / (r * r + h * h);
    each(&Strategy::ALL, |st, sa| {
        let (s, _) = render_json(&scene, &settings(st, sa, 64, 1, None));
        assert_z(&format!("disk {st:?} {sa:?}"), &s, expected, z());
    });
}

#[test]
fn sphere_light_over_a_lambertian_point() {
    // E = π·Le·sin²α, sin α = R/d.
    let (rho, le, r, d) = (0.8, 1.5, 0.3, 1.0);
    let scene = json!({
        "camera": pinpoint([0.0, -2.0, 0.5], [0.0, 0.0, 0.0]),
        "materials": {"floor": {"type": "diffuse", "albedo": rho}},
        "shapes": [receiver(rho), {"type": "sphere", "center": [0, 0, d], "radius": r, "emission": le}]
    });
    let expected = rho * le * (r / d) * (r / d);
    each(&Strategy::ALL, |st, sa| {
        let (s, _) = render_json(&scene, &settings(st, sa, 64, 1, None));
        assert_z(&format!("sphere light {st:?} {sa:?}"), &s, expected, z());
    });
}

#[test]
fn point_light_over_an_offset_receiver() {
    // E = I·h/(h² + x²)^(3/2); only light sampling reaches a point light.
    let (rho, i, h, x) = (0.8, 2.0, 1.0, 0.5);
    let scene = json!({
        "camera": pinpoint([x, -2.0, 0.5], [x, 0.0, 0.0]),
        "materials": {"floor": {"type": "diffuse", "albedo": rho}},
        "shapes": [receiver(rho)],
        "lights": [{"type": "point", "position": [0, 0, h], "intensity": i}]
    });
    let expected = rho / std::f64::consts::PI * i * h / (h * h + x * x).powf(1.5);
    each(&[Strategy::Light, Strategy::Mis], |st, sa| {
        let (s, _) = render_json(&scene, &settings(st, sa, 16, 3, None));
        assert_z(&format!("point light {st:?} {sa:?}"), &s, expected, z());
    });
    // The other strategies cannot reach it: black, and a warning says so.
    let desc = radiant::scene::parse_value(&scene).unwrap();
    let built = radiant::scene::build(&desc, &Default::default()).unwrap();
    for st in [Strategy::Uniform, Strategy::Cosine, Strategy::Bsdf] {
        let set = settings(st, SamplerKind::Independent, 4, 3, None);
        let (s, _) = render_json(&scene, &set);
        assert!(s.mean.data.iter().all(|p| p[0] == 0.0));
        let w = radiant::render::warnings(&built, &set);
        assert!(w.iter().any(|w| w.contains("point light")), "{st:?}: {w:?}");
    }
}

#[test]
fn convex_object_in_a_constant_environment() {
    // A convex diffuse object of albedo ρ under radiance 1 reflects ρ.
    let rho = 0.6;
    let scene = json!({
        "camera": pinpoint([0.3, -4.0, 0.2], [0.0, 0.0, 0.0]),
        "materials": {"m": {"type": "diffuse", "albedo": rho}},
        "shapes": [{"type": "sphere", "material": "m", "center": [0, 0, 0], "radius": 1}],
        "lights": [{"type": "environment", "radiance": 1}]
    });
    each(&Strategy::ALL, |st, sa| {
        let (s, _) = render_json(&scene, &settings(st, sa, 32, 3, None));
        assert_z(&format!("environment {st:?} {sa:?}"), &s, rho, z());
        if matches!(st, Strategy::Cosine | Strategy::Bsdf) {
            for px in &s.mean.data {
                assert!((px[0] as f64 - rho).abs() < 1e-6, "{st:?} {sa:?}: {px:?}");
            }
        }
    });
}

#[test]
fn white_object_disappears_in_a_white_environment() {
    // ρ = 1: every pixel, on the objects or not, is exactly 1 under cosine
    // sampling with unbounded depth — a ray that re-hit the surface it left
    // (or slipped into a solid) would darken it.
    let scene = json!({
        "camera": {"type": "perspective", "from": [0, -4, 0], "to": [0, 0, 0], "up": [0, 0, 1], "fov": 40, "resolution": [32, 32]},
        "materials": {"w": {"type": "diffuse", "albedo": 1}},
        "shapes": [
            {"type": "sphere", "material": "w", "center": [0, 0, 0], "radius": 1},
            {"type": "cube", "material": "w", "transform": [{"scale": 0.3}, {"rotate": {"axis": [1, 1, 0], "angle": 30}}, {"translate": [0.9, -1.2, 0.6]}]}
        ],
        "lights": [{"type": "environment", "radiance": 1}]
    });
    for sa in SamplerKind::ALL {
        let (s, _) = render_json(&scene, &settings(Strategy::Cosine, sa, 4, 1000, None));
        for (i, px) in s.mean.data.iter().enumerate() {
            assert!((px[0] - 1.0).abs() < 1e-5, "{sa:?} pixel {i}: {px:?}");
        }
    }
}
