//! Strategies agree, everywhere. Every strategy that can reach a scene's
//! lights is an unbiased estimator of the same image, and so is the same
//! scene moved far from the origin: any two renders that differ beyond
//! their standard errors prove a bug, whatever the true image is. Each pair
//! is compared block by block (8×8 pixels) and over the whole image, per
//! channel, with the standard error of the difference from both images' own
//! per-pixel variances (independent samples, so that variance is honest),
//! and the threshold is Šidák-corrected over every comparison in the test.
//!
//! This is the check that finds what closed forms miss: the sphere-light
//! self-occlusion of `cornell-sphere` (a shadow ray stopped by the very
//! light it aims at) made `light` and `mis` 1–3% dark in most blocks while
//! every closed-form sphere test passed; moved 100 scene radii away the bias
//! vanished, and the moved render disagrees with the original by tens of
//! standard errors.

use crate::common::meshes;
use crate::common::stats::{sidak_z, Family};
use radiant::render::{
    self, ControlVariate, NoObserver, PassOptions, SamplerKind, Settings, Snapshot, Strategy,
};
use radiant::scene::{self, BuildLimits};
use serde_json::{json, Value};

const BLOCK: usize = 8;
/// Samples per pixel of light sampling and MIS.
const SPP: u32 = 64;

fn render(scene: &Value, settings: &Settings) -> Snapshot {
    let desc = scene::parse_value(scene).unwrap_or_else(|e| panic!("bad test scene: {e}"));
    let built = scene::build(&desc, &BuildLimits::bundled()).unwrap();
    let out = render::render(&built, settings, &PassOptions::default(), &mut NoObserver);
    out.film.snapshot()
}

/// `p`·s + t for a point given as JSON.
fn moved_point(p: &Value, s: f64, t: [f64; 3]) -> Value {
    let p: Vec<f64> = p
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    json!([p[0] * s + t[0], p[1] * s + t[1], p[2] * s + t[2]])
}

/// A transform (16 numbers, a list of steps, or none) followed by a uniform
/// scale `s` and a translation `t`.
fn moved_transform(tr: Option<&Value>, s: f64, t: [f64; 3]) -> Value {
    let steps = json!([{"scale": s}, {"translate": t}]);
    match tr {
        None => steps,
        Some(Value::Array(a)) if a.len() == 16 && a.iter().all(Value::is_number) => {
            // Row-major 4×4: the rows of the linear part scale, the last
            // column scales and moves.
            let mut m: Vec<f64> = a.iter().map(|x| x.as_f64().unwrap()).collect();
            for r in 0..3 {
                for c in 0..4 {
                    m[r * 4 + c] *= s;
                }
                m[r * 4 + 3] += t[r];
            }
            json!(m)
        }
        Some(Value::Array(a)) => {
            let mut a = a.clone();
            a.extend(steps.as_array().unwrap().iter().cloned());
            Value::Array(a)
        }
        Some(other) => panic!("unexpected transform {other}"),
    }
}

/// The scene scaled by `s` about the origin and translated by `t`, camera
/// and lights with it: the same image. A point light's intensity scales with
/// s² so that the irradiance it gives stays the same.
fn moved(scene: &Value, s: f64, t: [f64; 3]) -> Value {
    let mut out = scene.clone();
    let cam = &mut out["camera"];
    if !cam.is_null() {
        cam["from"] = moved_point(&cam["from"], s, t);
        cam["to"] = moved_point(&cam["to"], s, t);
        if let Some(e) = cam.get("extent").cloned() {
            cam["extent"] = json!([e[0].as_f64().unwrap() * s, e[1].as_f64().unwrap() * s]);
        }
    }
    for shape in out["shapes"].as_array_mut().unwrap() {
        if shape["type"] == "sphere" {
            shape["center"] = moved_point(&shape["center"], s, t);
            shape["radius"] = json!(shape["radius"].as_f64().unwrap() * s);
        } else {
            shape["transform"] = moved_transform(shape.get("transform"), s, t);
        }
    }
    if let Some(lights) = out.get_mut("lights").and_then(Value::as_array_mut) {
        for light in lights {
            if light["type"] == "point" {
                light["position"] = moved_point(&light["position"], s, t);
                let i = &light["intensity"];
                light["intensity"] = match i.as_f64() {
                    Some(v) => json!(v * s * s),
                    None => json!(i
                        .as_array()
                        .unwrap()
                        .iter()
                        .map(|c| c.as_f64().unwrap() * s * s)
                        .collect::<Vec<_>>()),
                };
            }
        }
    }
    out
}

/// About 3000 pixels with the camera's aspect ratio.
fn small_resolution(scene: &Value) -> [u32; 2] {
    let r = &scene["camera"]["resolution"];
    let (w, h) = match r.as_array() {
        Some(a) => (a[0].as_f64().unwrap(), a[1].as_f64().unwrap()),
        None => (256.0, 256.0),
    };
    let k = (3000.0 / (w * h)).sqrt();
    [
        ((w * k).round() as u32).max(8),
        ((h * k).round() as u32).max(8),
    ]
}

fn has_point_lights(scene: &Value) -> bool {
    scene["lights"]
        .as_array()
        .is_some_and(|l| l.iter().any(|l| l["type"] == "point"))
}

/// The bounding radius of a scene, as the renderer computes it.
fn radius(scene: &Value) -> f64 {
    let desc = scene::parse_value(scene).unwrap();
    scene::build(&desc, &BuildLimits::bundled())
        .unwrap()
        .bounds_radius as f64
}

/// Bundled scenes where BSDF and light sampling alone are sums of rare
/// large samples at any sample count this test can afford, so that their
/// block means are not near normal and their own variance says little —
/// nor does the effective sample count, when the rare sample never came.
/// There only MIS is checked, against itself moved far away; the strategies
/// that scene's light needs are compared on scenes made for it.
const RARE_EVENTS: &[(&str, &str)] = &[(
    "showcase-sky",
    "under the sun map BSDF sampling finds the sun (5e-4 sr, 3/4 of the \
     light) a few dozen times per 16x16 block at 16x the samples; light \
     sampling alone finds the sky in the polished steel's narrow lobe a \
     few times per block (at 16384 spp it is still 6% low there, rising \
     with the count); and at depth 6 both BSDF and MIS reach the sun's \
     caustics through the glass sphere only by BSDF sampling. \
     tests/it/envmap.rs compares bsdf, light and mis under maps where \
     each estimate is well behaved, and against closed forms",
)];

#[test]
fn strategies_agree_on_every_bundled_scene_and_far_from_the_origin() {
    let mut family = Family::new();
    let mut cases = 0;
    for (name, text) in scene::BUNDLED {
        let scene: Value = serde_json::from_str(text).unwrap();
        let resolution = Some(small_resolution(&scene));
        let rare = RARE_EVENTS.iter().find(|(n, _)| n == name);
        if let Some((n, why)) = rare {
            eprintln!("{n}: MIS only, moved and not: {why}");
        }
        let strategies: &[Strategy] = if rare.is_some() {
            &[Strategy::Mis]
        } else if has_point_lights(&scene) {
            &[Strategy::Light, Strategy::Mis]
        } else {
            &[Strategy::Bsdf, Strategy::Light, Strategy::Mis]
        };
        let r = radius(&scene);
        let far = moved(&scene, 1.0, [60.0 * r, 40.0 * r, -50.0 * r]);
        for (max_depth, rr_depth) in [(1, None), (6, Some(3))] {
            for seed in [1, 2] {
                let settings = |strategy, spp| Settings {
                    spp: Some(spp),
                    max_depth,
                    rr_depth,
                    strategy,
                    sampler: SamplerKind::Independent,
                    seed,
                    resolution,
                    ..Settings::default()
                };
                // Light sampling and MIS here and moved far away, at the
                // base sample count, in 8×8 blocks; BSDF sampling finds a
                // small light by chance, so it gets 16× the samples and is
                // compared in 16×16 blocks, where a block's mean still rests
                // on a hundred or more hits of the smallest bundled light.
                let mut renders: Vec<(String, Snapshot, usize)> = Vec::new();
                for &st in strategies {
                    let (spp, block) = if st == Strategy::Bsdf {
                        (16 * SPP, 2 * BLOCK)
                    } else {
                        (SPP, BLOCK)
                    };
                    renders.push((
                        st.name().to_string(),
                        render(&scene, &settings(st, spp)),
                        block,
                    ));
                }
                // The direct control variate with each strategy it works
                // with: the same image.
                for &st in strategies.iter().filter(|s| s.samples_lights()) {
                    let cv = Settings {
                        control_variate: ControlVariate::Direct,
                        ..settings(st, SPP)
                    };
                    renders.push((
                        format!("{} + control variate", st.name()),
                        render(&scene, &cv),
                        BLOCK,
                    ));
                }
                renders.push((
                    "mis moved 100 radii".to_string(),
                    render(&far, &settings(Strategy::Mis, SPP)),
                    BLOCK,
                ));
                for (i, (a, ia, block_a)) in renders.iter().enumerate() {
                    for (b, ib, block_b) in &renders[i + 1..] {
                        let label = format!("{name}, depth {max_depth}, seed {seed}: {a} vs {b}");
                        family.compare(&label, ia, ib, *block_a.max(block_b));
                    }
                }
                cases += 1;
            }
        }
    }
    eprintln!(
        "{cases} cases, {} z-tests ({} blocks left out for too few effective samples), {:.2}% within the uncorrected 99% bound",
        family.len(),
        family.skipped(),
        100.0 * family.share_within_99()
    );
    family.assert_all(0.01);
}

/// A sphere of `radius` on a floor under a small sphere light, seen from
/// above: the sphere analytic, or (`Some(level)`) a mesh of the subdivided
/// octahedron's flat triangles with its vertices on that sphere.
fn sphere_on_a_floor(mesh_level: Option<u32>) -> Value {
    let (radius, center) = (0.6, [0.0, 0.0, 0.6]);
    let sphere = match mesh_level {
        None => json!({"type": "sphere", "material": "clay", "center": center, "radius": radius}),
        Some(level) => {
            let (positions, indices) = meshes::octahedron(level);
            json!({"type": "mesh", "material": "clay", "positions": positions, "indices": indices,
                   "transform": [{"scale": radius}, {"translate": center}]})
        }
    };
    json!({
        "camera": {"type": "perspective", "from": [0, -3.2, 2.2], "to": [0, 0, 0.45],
                   "up": [0, 0, 1], "fov": 40, "resolution": [48, 48]},
        "materials": {
            "floor": {"type": "diffuse", "albedo": 0.7},
            "clay": {"type": "diffuse", "albedo": [0.8, 0.35, 0.2]}
        },
        "shapes": [
            {"type": "quad", "material": "floor", "transform": [{"scale": 4}]},
            sphere,
            {"type": "sphere", "emission": 60, "center": [0.8, -0.6, 2.6], "radius": 0.25}
        ]
    })
}

/// A sphere made of 32 768 flat triangles (level 6), in the BVH rather than
/// the flat list, renders as the analytic sphere it approximates: the same
/// image within the standard errors, block by block, its shading, its
/// silhouette and its shadow. The faceting is far below those errors: each
/// face lies at most about 1e-4 of the radius inside the sphere, and a
/// pixel averages dozens of faces' normals. That the comparison can see
/// faceting at all is checked on a coarse mesh (level 2, 128 faces), which
/// must fail it.
#[test]
fn a_triangulated_sphere_renders_as_the_analytic_one() {
    let settings = |seed| Settings {
        spp: Some(SPP),
        max_depth: 6,
        rr_depth: Some(3),
        strategy: Strategy::Mis,
        sampler: SamplerKind::Independent,
        seed,
        ..Settings::default()
    };
    let analytic = render(&sphere_on_a_floor(None), &settings(1));
    let fine = render(&sphere_on_a_floor(Some(6)), &settings(2));
    let mut family = Family::new();
    family.compare("level-6 mesh vs analytic sphere", &fine, &analytic, BLOCK);
    eprintln!(
        "level 6: {} z-tests, worst |z| {:.2}, {:.2}% within the uncorrected 99% bound",
        family.len(),
        family.worst(),
        100.0 * family.share_within_99()
    );
    family.assert_all(0.01);

    let coarse = render(&sphere_on_a_floor(Some(2)), &settings(3));
    let mut coarse_family = Family::new();
    coarse_family.compare("level-2 mesh vs analytic sphere", &coarse, &analytic, BLOCK);
    let threshold = sidak_z(coarse_family.len(), 0.01);
    eprintln!(
        "level 2: worst |z| {:.2} against the threshold {threshold:.2}",
        coarse_family.worst()
    );
    assert!(
        coarse_family.worst() > threshold,
        "a 128-face sphere passed for the analytic one: the comparison cannot see faceting"
    );
}
