//! The `direct` control variate: the unshadowed direct light in closed
//! form, only the shadowed difference estimated. Where nothing occludes the
//! light the estimate is the closed form itself — no noise at all — and
//! where something does it must stay unbiased: z-tested against plain light
//! sampling and BSDF sampling of the same point, each pixel of a
//! tiny-field-of-view camera an independent estimate of one radiance.

use crate::common::stats::{assert_z, pixel_mean_se, render_json, sidak_z};
use radiant::render::{ControlVariate, SamplerKind, Settings, Strategy};
use serde_json::{json, Value};

/// Cases z-tested in this file (for the Šidák correction).
const TESTS: usize = 2 * 5 * (2 + 3 + 3);

fn z() -> f64 {
    sidak_z(TESTS, 0.01)
}

fn settings(strategy: Strategy, sampler: SamplerKind, spp: u32, cv: ControlVariate) -> Settings {
    Settings {
        spp: Some(spp),
        max_depth: 1,
        rr_depth: None,
        strategy,
        sampler,
        control_variate: cv,
        seed: 11,
        ..Settings::default()
    }
}

const RHO: f64 = 0.8;

/// A Lambertian floor in z = 0 seen at one point, (0.1, 0.05, 0), by a
/// camera of tiny field of view, with `lights` (shapes) and `extra` lights.
fn floor_scene(shapes: Vec<Value>, lights: Value) -> Value {
    let mut all = vec![json!({"type": "quad", "material": "floor", "transform": [{"scale": 10}]})];
    all.extend(shapes);
    json!({
        "camera": {"type": "perspective", "from": [2.1, 0.05, 0.8], "to": [0.1, 0.05, 0.0], "up": [0, 0, 1], "fov": 1e-4, "resolution": [16, 16]},
        "materials": {"floor": {"type": "diffuse", "albedo": RHO}},
        "shapes": all,
        "lights": lights
    })
}

/// An emitting 2a × 2b rectangle at height h facing down, centred above the
/// seen point.
fn ceiling_quad(a: f64, b: f64, h: f64, le: f64) -> Value {
    json!({"type": "quad", "emission": le, "transform": [
        {"scale": [a, b, 1]}, {"rotate": {"axis": [1, 0, 0], "angle": 180}}, {"translate": [0.1, 0.05, h]}
    ]})
}

/// Radiance ρ/π · Le · Ω⊥ below the centre of the rectangle, by the
/// classical form factor of four corner rectangles.
fn below_rectangle(a: f64, b: f64, h: f64, le: f64) -> f64 {
    let (x, y) = (a / h, b / h);
    let ff = (x / (1.0 + x * x).sqrt() * (y / (1.0 + x * x).sqrt()).atan()
        + y / (1.0 + y * y).sqrt() * (x / (1.0 + y * y).sqrt()).atan())
        / (2.0 * std::f64::consts::PI);
    RHO * le * 4.0 * ff
}

/// Where nothing is in the way, every sample of every pixel is the closed
/// form: the pixels equal the exact radiance, and their variance is zero
/// but for single-precision rounding.
#[test]
fn unoccluded_light_is_exact_and_noiseless() {
    let (a, b, h, le) = (0.6, 0.4, 1.2, 3.0);
    let (r, d) = (0.25, 1.5);
    let cases = [
        (
            "quad",
            floor_scene(vec![ceiling_quad(a, b, h, le)], json!([])),
            below_rectangle(a, b, h, le),
        ),
        (
            "sphere",
            floor_scene(
                vec![
                    json!({"type": "sphere", "center": [0.1, 0.05, d], "radius": r, "emission": le}),
                ],
                json!([]),
            ),
            RHO * le * (r / d) * (r / d),
        ),
    ];
    for (name, scene, want) in &cases {
        for st in [Strategy::Light, Strategy::Mis] {
            for sa in SamplerKind::ALL {
                let (s, _) = render_json(scene, &settings(st, sa, 8, ControlVariate::Direct));
                for (px, var) in s.mean.data.iter().zip(&s.variance.data) {
                    let got = px[0] as f64;
                    assert!(
                        (got - want).abs() <= 2e-5 * want,
                        "{name} {st:?} {sa:?}: {got} vs the exact {want}"
                    );
                    assert!(
                        (var[0] as f64).sqrt() <= 1e-5 * want,
                        "{name} {st:?} {sa:?}: standard error {} where no sample can differ",
                        (var[0] as f64).sqrt()
                    );
                }
            }
        }
    }
}

/// Two independent estimates of the same radiance agree within their
/// standard errors.
fn assert_agree(label: &str, a: (f64, f64), b: (f64, f64)) {
    let se = (a.1 * a.1 + b.1 * b.1).sqrt();
    let dev = (a.0 - b.0).abs();
    assert!(
        dev <= z() * se + 1e-6 * a.0.abs(),
        "{label}: {:.6} vs {:.6}, {:.2} standard errors apart (threshold {:.2})",
        a.0,
        b.0,
        dev / se.max(1e-300),
        z()
    );
}

/// A point in the penumbra of a blocker, one in its umbra, and one under
/// a sky that an emitting quad hides in part: the shadowed difference is
/// all the estimate has left, and it must carry no bias.
#[test]
fn occluded_light_is_estimated_without_bias() {
    let (a, b, h, le) = (0.6, 0.4, 1.2, 3.0);
    let light = ceiling_quad(a, b, h, le);
    // Blockers at half the light's height: one hides part of the light
    // from the seen point, one all of it.
    let penumbra = json!({"type": "quad", "material": "floor", "transform": [
        {"scale": [0.3, 0.5, 1]}, {"translate": [0.3, 0.05, 0.6]}
    ]});
    let umbra = json!({"type": "quad", "material": "floor", "transform": [
        {"scale": [0.5, 0.5, 1]}, {"translate": [0.1, 0.05, 0.6]}
    ]});
    let sky = 0.5;
    let cases = [
        (
            "penumbra",
            floor_scene(vec![light.clone(), penumbra], json!([])),
            None,
        ),
        (
            "umbra",
            floor_scene(vec![light.clone(), umbra], json!([])),
            Some(0.0),
        ),
        (
            "quad under a sky",
            floor_scene(
                vec![light],
                json!([{"type": "environment", "radiance": sky}]),
            ),
            // Sky everywhere but the quad's solid angle, where the quad's
            // own radiance is. The sky is left to plain light sampling.
            Some(RHO * sky + below_rectangle(a, b, h, le - sky)),
        ),
    ];
    let independent = SamplerKind::Independent;
    for (name, scene, exact) in &cases {
        let plain = settings(Strategy::Light, independent, 256, ControlVariate::None);
        let plain = pixel_mean_se(&render_json(scene, &plain).0, 0);
        let bsdf = settings(Strategy::Bsdf, independent, 1024, ControlVariate::None);
        let bsdf = pixel_mean_se(&render_json(scene, &bsdf).0, 0);
        assert!(plain.0 > 0.0 || *name == "umbra", "{name}: lit");
        for st in [Strategy::Light, Strategy::Mis] {
            for sa in SamplerKind::ALL {
                let (s, _) = render_json(scene, &settings(st, sa, 64, ControlVariate::Direct));
                let cv = pixel_mean_se(&s, 0);
                let label = format!("{name}, {st:?} {sa:?} with the control variate");
                assert_agree(&format!("{label} vs light sampling"), cv, plain);
                assert_agree(&format!("{label} vs BSDF sampling"), cv, bsdf);
                if let Some(want) = exact {
                    // In the umbra the closed form and the estimate of what
                    // the blocker takes cancel on average, not per sample.
                    assert_z(&label, &s, *want, z());
                }
            }
        }
    }
}

/// Under strategies that do not sample lights there is nothing to estimate
/// the shadowed difference with: the setting is refused, by name.
#[test]
fn the_setting_needs_light_sampling() {
    for st in [Strategy::Uniform, Strategy::Cosine, Strategy::Bsdf] {
        let e = settings(st, SamplerKind::Independent, 4, ControlVariate::Direct)
            .validate()
            .unwrap_err();
        assert_eq!(e.key, "control_variate");
        assert!(e.message.contains("light"), "{}", e.message);
    }
    for st in [Strategy::Light, Strategy::Mis] {
        settings(st, SamplerKind::Independent, 4, ControlVariate::Direct)
            .validate()
            .unwrap();
    }
}
