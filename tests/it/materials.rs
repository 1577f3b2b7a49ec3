//! Conductors, glass and the principled BSDF end to end, under every
//! strategy: closed forms where a delta BSDF makes the answer exact
//! (equality), z-tests against values computed from the material's own
//! `eval` by quadrature or from its own `sample` by Monte Carlo otherwise
//! (docs/testing.md), and no NaN anywhere.

use crate::common::stats::{assert_z, pixel_mean_se, render_json, sidak_z};
use glam::{Vec2, Vec3};
use radiant::render::material::{Bsdf, Fresnel};
use radiant::render::{SamplerKind, Settings, Strategy};
use serde_json::{json, Value};

/// Cases z-tested in this file (for the Šidák correction).
const TESTS: usize = 60;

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
        seed: 3,
        ..Settings::default()
    }
}

fn each(
    strategies: &[Strategy],
    samplers: &[SamplerKind],
    mut f: impl FnMut(Strategy, SamplerKind),
) {
    for &st in strategies {
        for &sa in samplers {
            f(st, sa);
        }
    }
}

fn view(resolution: u32) -> Value {
    json!({"type": "perspective", "from": [0, -4, 0.3], "to": [0, 0, 0], "up": [0, 0, 1], "fov": 45, "resolution": [resolution, resolution]})
}

fn assert_all(label: &str, s: &radiant::render::Snapshot, expected: f32, tol: f32) {
    for (i, px) in s.mean.data.iter().enumerate() {
        for (c, v) in px.iter().enumerate() {
            assert!(
                (v - expected).abs() <= tol,
                "{label}: pixel {i} channel {c} = {v} (expected {expected})"
            );
        }
    }
}

#[test]
fn mirrors_in_a_white_environment_are_exactly_white() {
    // A smooth conductor with F = 1 reflects everything into one direction:
    // every path ends in the environment with weight exactly 1, however many
    // mirrors it meets — under every strategy, since at a delta vertex each
    // follows the mirror's own sample and counts the hit in full. A
    // two-sided mirror seen from behind is a mirror too.
    let scene = json!({
        "camera": view(24),
        "materials": {
            "mirror": {"type": "conductor"},
            "both": {"type": "conductor", "specular": 1, "two_sided": true}
        },
        "shapes": [
            {"type": "sphere", "material": "mirror", "center": [-0.6, 0, 0], "radius": 0.55},
            {"type": "sphere", "material": "mirror", "center": [0.6, 0, 0], "radius": 0.55},
            {"type": "quad", "material": "both", "transform": [{"scale": 0.4}, {"rotate": {"axis": [1, 0, 0], "angle": 100}}, {"translate": [0, -1.5, 0.7]}]}
        ],
        "lights": [{"type": "environment", "radiance": 1}]
    });
    each(&Strategy::ALL, &SamplerKind::ALL, |st, sa| {
        let (s, p) = render_json(&scene, &settings(st, sa, 2, 64, None));
        assert_eq!(p.nan_samples, 0);
        assert_all(&format!("mirrors {st:?} {sa:?}"), &s, 1.0, 1e-5);
    });
    // A one-sided mirror seen from behind is black.
    let scene = json!({
        "camera": {"type": "perspective", "from": [0, 0, -3], "to": [0, 0, 0], "up": [0, 1, 0], "fov": 1e-3, "resolution": [4, 4]},
        "materials": {"mirror": {"type": "conductor"}},
        "shapes": [{"type": "quad", "material": "mirror"}],
        "lights": [{"type": "environment", "radiance": 1}]
    });
    for st in Strategy::ALL {
        let (s, _) = render_json(&scene, &settings(st, SamplerKind::Independent, 2, 8, None));
        assert_all(&format!("back of a mirror {st:?}"), &s, 0.0, 0.0);
    }
}

#[test]
fn coloured_mirror_reflects_its_fresnel() {
    // A smooth Schlick conductor seen head-on reflects F0 of a white sky.
    let scene = json!({
        "camera": {"type": "perspective", "from": [0, 0, 3], "to": [0, 0, 0], "up": [0, 1, 0], "fov": 1e-3, "resolution": [4, 4]},
        "materials": {"m": {"type": "conductor", "specular": [0.9, 0.5, 0.2]}},
        "shapes": [{"type": "quad", "material": "m"}],
        "lights": [{"type": "environment", "radiance": 1}]
    });
    for st in Strategy::ALL {
        let (s, _) = render_json(&scene, &settings(st, SamplerKind::Sobol, 2, 4, None));
        for px in &s.mean.data {
            for (c, f0) in [0.9f32, 0.5, 0.2].into_iter().enumerate() {
                assert!((px[c] - f0).abs() < 1e-5, "{st:?}: {px:?}");
            }
        }
    }
}

fn glass_scene(ior: f64) -> Value {
    json!({
        "camera": view(16),
        "materials": {"glass": {"type": "dielectric", "ior": ior}},
        "shapes": [{"type": "sphere", "material": "glass", "center": [0, 0, 0], "radius": 1}],
        "lights": [{"type": "environment", "radiance": 1}]
    })
}

#[test]
fn glass_sphere_in_a_white_environment_is_white() {
    // Each path picks reflection (weight 1) or refraction (weight
    // (η_o/η_i)²) at every boundary; a path that leaves the sphere has
    // crossed in as often as out, so its weight is exactly 1 — the sphere
    // disappears. (In a sphere no ray is trapped by total internal
    // reflection, so unbounded depth ends every path.)
    for ior in [1.5, 1.0 / 1.33] {
        let scene = glass_scene(ior);
        each(&Strategy::ALL, &SamplerKind::ALL, |st, sa| {
            let (s, p) = render_json(&scene, &settings(st, sa, 4, 1000, None));
            assert_eq!(p.nan_samples, 0);
            assert_all(&format!("glass {ior} {st:?} {sa:?}"), &s, 1.0, 1e-4);
        });
    }
    // With Russian roulette the estimate is unbiased but noisy: z-tests.
    let scene = glass_scene(1.5);
    each(&Strategy::ALL, &SamplerKind::ALL, |st, sa| {
        let (s, _) = render_json(&scene, &settings(st, sa, 16, 1000, Some(1)));
        assert_z(&format!("glass with roulette {st:?} {sa:?}"), &s, 1.0, z());
    });
}

#[test]
fn camera_inside_glass_sees_radiance_times_eta_squared() {
    // Radiance/η² is what crosses a boundary unchanged, so from inside glass
    // of index η the white sky has radiance η² — exactly, on every path
    // (reflections inside carry 1, the way out (η_o/η_i)² = η²). A camera
    // outside cannot tell η² from any other symmetric scaling; this can.
    // The camera is near the centre, so every ray meets the surface at
    // sin θ ≤ 0.23 < 1/η: none is trapped by total internal reflection.
    for ior in [1.5f32, 2.4] {
        let scene = json!({
            "camera": {"type": "perspective", "from": [0.1, -0.2, 0.05], "to": [0, 1, 0], "up": [0, 0, 1], "fov": 90, "resolution": [16, 16]},
            "materials": {"glass": {"type": "dielectric", "ior": ior}},
            "shapes": [{"type": "sphere", "material": "glass", "center": [0, 0, 0], "radius": 1}],
            "lights": [{"type": "environment", "radiance": 1}]
        });
        for st in Strategy::ALL {
            let (s, p) = render_json(
                &scene,
                &settings(st, SamplerKind::Independent, 4, 1000, None),
            );
            assert_eq!(p.nan_samples, 0);
            assert_all(
                &format!("inside glass {ior} {st:?}"),
                &s,
                ior * ior,
                1e-4 * ior * ior,
            );
        }
    }
}

#[test]
fn glass_stays_white_at_every_scale() {
    // Refracted rays start on the far side of the surface past its error
    // bound (spawn_origin), at any scale and far from the origin: a ray
    // spawned on the wrong side would re-hit the surface or skip the
    // sphere, and a pixel would stop being exactly 1.
    for (scale, offset) in [(1e-4f64, 0.0f64), (1e5, 0.0), (1.0, 1e4)] {
        let c = [offset, offset, 0.0];
        let scene = json!({
            "camera": {"type": "perspective", "from": [offset, offset - 4.0 * scale, 0.3 * scale], "to": c, "up": [0, 0, 1], "fov": 45, "resolution": [16, 16]},
            "materials": {"glass": {"type": "dielectric", "ior": 1.5}},
            "shapes": [{"type": "sphere", "material": "glass", "center": c, "radius": scale}],
            "lights": [{"type": "environment", "radiance": 1}]
        });
        for st in [Strategy::Bsdf, Strategy::Mis] {
            let (s, p) = render_json(&scene, &settings(st, SamplerKind::Sobol, 4, 1000, None));
            assert_eq!(p.nan_samples, 0);
            assert_all(
                &format!("glass at scale {scale}, offset {offset} {st:?}"),
                &s,
                1.0,
                1e-4,
            );
        }
    }
}

/// ∫ Le·f(wo, wi)·cos θi dω over a disk light of radius `r` at height `h`
/// over the origin, facing down, for the receiver's BSDF `m` (normal +z):
/// the midpoint rule on a polar grid of the disk in area measure,
/// dω = cos θl/d² dA.
fn disk_integral(m: &Bsdf, wo: Vec3, le: f64, r: f64, h: f64) -> f64 {
    let (nr, nphi) = (1000, 1000);
    let mut sum = 0.0f64;
    for i in 0..nr {
        let rr = r * (i as f64 + 0.5) / nr as f64;
        for j in 0..nphi {
            let phi = 2.0 * std::f64::consts::PI * (j as f64 + 0.5) / nphi as f64;
            let y = glam::DVec3::new(rr * phi.cos(), rr * phi.sin(), h);
            let d2 = y.length_squared();
            let wi = (y / d2.sqrt()).as_vec3();
            let f = m.eval(wo, wi).x as f64;
            sum += f * (h / d2.sqrt()) / d2 * rr;
        }
    }
    le * sum * (r / nr as f64) * (2.0 * std::f64::consts::PI / nphi as f64)
}

#[test]
fn glossy_floor_under_a_disk_light() {
    // Direct light reflected by a principled floor, every strategy and
    // sampler, against a quadrature of the BSDF's own eval over the light.
    let (le, r, h) = (2.0, 0.5, 1.0);
    let eye = Vec3::new(0.0, -2.0, 0.5);
    let (base, metallic, roughness) = (0.8, 0.5, 0.5);
    let scene = json!({
        "camera": {"type": "perspective", "from": eye.to_array(), "to": [0, 0, 0], "up": [0, 0, 1], "fov": 1e-4, "resolution": [16, 16]},
        "materials": {"floor": {"type": "principled", "base_color": base, "metallic": metallic, "roughness": roughness}},
        "shapes": [
            {"type": "quad", "material": "floor", "transform": [{"scale": 10}]},
            {"type": "disk", "emission": le, "transform": [{"scale": r}, {"rotate": {"axis": [1, 0, 0], "angle": 180}}, {"translate": [0, 0, h]}]}
        ]
    });
    let m = Bsdf::principled(
        Vec3::splat(base as f32),
        metallic as f32,
        (roughness * roughness) as f32,
        false,
    );
    let expected = disk_integral(&m, eye.normalize(), le, r, h);
    each(&Strategy::ALL, &SamplerKind::ALL, |st, sa| {
        let (s, _) = render_json(&scene, &settings(st, sa, 64, 1, None));
        assert_z(&format!("glossy floor {st:?} {sa:?}"), &s, expected, z());
    });
}

#[test]
fn rough_metal_sphere_reflects_its_albedo() {
    // A convex principled sphere with base colour 1 and metallic 1 (F = 1)
    // in a white sky: a reflected ray never meets the sphere again, so a
    // pixel is the BSDF's albedo ∫ f cos dω at the point it sees, estimated
    // independently from the material's own samples (z-test on the
    // difference, both standard errors).
    let q = Vec3::new(0.0, -1.0, 0.0); // the point seen, normal -y
    let v = Vec3::new(0.0, -0.5, 0.75f32.sqrt()); // 60° from the normal
    let eye = q + 3.0 * v;
    let scene = json!({
        "camera": {"type": "perspective", "from": eye.to_array(), "to": q.to_array(), "up": [0, 0, 1], "fov": 1e-4, "resolution": [16, 16]},
        "materials": {"m": {"type": "principled", "base_color": 1, "metallic": 1, "roughness": 0.5}},
        "shapes": [{"type": "sphere", "material": "m", "center": [0, 0, 0], "radius": 1}],
        "lights": [{"type": "environment", "radiance": 1}]
    });
    let m = Bsdf::principled(Vec3::ONE, 1.0, 0.25, false);
    let wo = Vec3::new(0.0, 0.75f32.sqrt(), 0.5); // local: 60° from z
    let mut rng = radiant::render::sampler::Pcg::new(99);
    let n = 2_000_000;
    let (mut s1, mut s2) = (0.0f64, 0.0f64);
    for _ in 0..n {
        let u = Vec2::new(rng.next_f32(), rng.next_f32());
        let w = m
            .sample(wo, u, rng.next_f32())
            .map_or(0.0, |s| s.weight.x as f64);
        s1 += w;
        s2 += w * w;
    }
    let albedo = s1 / n as f64;
    let se_ref = ((s2 / n as f64 - albedo * albedo) / n as f64).sqrt();
    assert!(albedo < 1.0 && albedo > 0.5, "{albedo}");
    each(
        &Strategy::ALL,
        &[SamplerKind::Independent, SamplerKind::Sobol],
        |st, sa| {
            let (s, _) = render_json(&scene, &settings(st, sa, 64, 3, None));
            let (mean, se) = pixel_mean_se(&s, 0);
            let se_all = (se * se + se_ref * se_ref).sqrt();
            assert!(
                (mean - albedo).abs() <= z() * se_all + 2e-5,
                "rough metal {st:?} {sa:?}: {mean} vs albedo {albedo}: {:.2} SE",
                (mean - albedo).abs() / se_all
            );
        },
    );
    // The reference agrees with a smooth F = 1 mirror's bound.
    let mirror = Bsdf::conductor(Fresnel::Schlick(Vec3::ONE), 0.0, false);
    assert_eq!(
        mirror.sample(wo, Vec2::ZERO, 0.0).unwrap().weight,
        Vec3::ONE
    );
}

#[test]
fn every_material_under_every_strategy_renders_without_nan() {
    let scene = json!({
        "camera": {"type": "perspective", "from": [0, -5, 1.5], "to": [0, 0, 0.5], "up": [0, 0, 1], "fov": 50, "resolution": [40, 30]},
        "materials": {
            "floor": {"type": "diffuse", "albedo": 0.6},
            "mirror": {"type": "conductor"},
            "gold": {"type": "conductor", "metal": "gold", "roughness": 0.3, "two_sided": true},
            "copper": {"type": "conductor", "eta": [0.27, 0.68, 1.32], "k": [3.6, 2.6, 2.3], "roughness": 0.05},
            "glass": {"type": "dielectric", "ior": 1.5},
            "bubble": {"type": "dielectric", "ior": 0.75},
            "paint": {"type": "principled", "base_color": [0.8, 0.1, 0.1], "metallic": 0, "roughness": 0.2},
            "steel": {"type": "principled", "base_color": 0.6, "metallic": 1, "roughness": 0, "two_sided": true}
        },
        "shapes": [
            {"type": "quad", "material": "floor", "transform": [{"scale": 4}]},
            {"type": "sphere", "material": "mirror", "center": [-1.5, 0, 0.5], "radius": 0.5},
            {"type": "sphere", "material": "glass", "center": [0, 0, 0.5], "radius": 0.5},
            {"type": "sphere", "material": "bubble", "center": [0, 0, 0.5], "radius": 0.2},
            {"type": "sphere", "material": "paint", "center": [1.5, 0, 0.5], "radius": 0.5},
            {"type": "cube", "material": "copper", "transform": [{"scale": 0.3}, {"rotate": {"axis": [0, 0, 1], "angle": 30}}, {"translate": [-0.7, -1.2, 0.3]}]},
            {"type": "quad", "material": "gold", "transform": [{"scale": 0.5}, {"rotate": {"axis": [1, 0, 0], "angle": -80}}, {"translate": [0.8, -1.3, 0.6]}]},
            {"type": "mesh", "material": "steel", "positions": [[-2, 1, 0], [2, 1, 0], [0, 1.5, 2]], "indices": [[0, 1, 2]],
             "normals": [[0, -1, 0.3], [0.2, -1, 0], [0, -1, -0.4]]},
            {"type": "mesh", "material": "glass", "positions": [[1, -2, 0.1], [2, -2, 0.1], [1.5, -2, 1]], "indices": [[0, 1, 2]],
             "normals": [[0.3, -1, 0], [-0.3, -1, 0], [0, -1, 0.5]]},
            {"type": "disk", "emission": 8, "transform": [{"scale": 0.4}, {"rotate": {"axis": [1, 0, 0], "angle": 180}}, {"translate": [0, 0, 3]}]}
        ],
        "lights": [
            {"type": "point", "position": [1, -1, 2], "intensity": 3},
            {"type": "environment", "radiance": 0.3}
        ]
    });
    for st in Strategy::ALL {
        for (depth, rr) in [(12, Some(3)), (200, None)] {
            let (s, p) = render_json(&scene, &settings(st, SamplerKind::Sobol, 8, depth, rr));
            assert_eq!(p.nan_samples, 0, "{st:?} depth {depth}");
            assert!(s
                .mean
                .data
                .iter()
                .all(|px| px.iter().all(|c| c.is_finite() && *c >= 0.0)));
            let (mean, _) = pixel_mean_se(&s, 0);
            assert!(mean > 0.05, "{st:?}: mean {mean}");
        }
    }
}
