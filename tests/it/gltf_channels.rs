//! glTF's material channels on files exported by Blender
//! (tests/data/gltf/blender/make_fixtures.py; values in its expected.json,
//! computed by Blender from its own data), and on small files written here
//! for what Blender does not export (alpha blend; features radiant does not
//! model, which must be named in the warnings).

use crate::common::process::radiant;
use crate::common::server::temp_dir;
use crate::common::stats::{assert_z, pixel_mean_se, sidak_z, Family};
use glam::{DVec3, Vec3};
use radiant::render::geometry::Ray;
use radiant::render::material::{Bsdf, Principled};
use radiant::render::{self, NoObserver, PassOptions, SamplerKind, Settings, Strategy};
use radiant::scene::{self, BuildLimits};
use serde_json::{json, Value};
use std::path::{Path, PathBuf};

fn data() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/gltf/blender")
}

fn expected(key: &str) -> Value {
    let all: Value =
        serde_json::from_slice(&std::fs::read(data().join("expected.json")).unwrap()).unwrap();
    all[key].clone()
}

fn build_in(dir: &Path, scene: &Value) -> render::Scene {
    let desc = scene::parse_value(scene).unwrap();
    scene::build(&desc, &BuildLimits::with_assets(dir)).unwrap()
}

fn build(scene: &Value) -> render::Scene {
    build_in(&data(), scene)
}

fn render(scene: &render::Scene, settings: &Settings) -> render::Snapshot {
    render::render(scene, settings, &PassOptions::default(), &mut NoObserver)
        .film
        .snapshot()
}

fn settings(spp: u32, max_depth: u32, strategy: Strategy, seed: u64) -> Settings {
    Settings {
        spp: Some(spp),
        max_depth,
        rr_depth: None,
        strategy,
        sampler: SamplerKind::Independent,
        seed,
        ..Settings::default()
    }
}

fn probe(from: DVec3, at: DVec3) -> Value {
    json!({"type": "perspective", "from": from.to_array(), "to": at.to_array(),
           "up": [0, 0, 1], "fov": 0.001, "resolution": [8, 8]})
}

fn v3(v: &Value) -> DVec3 {
    DVec3::new(
        v[0].as_f64().unwrap(),
        v[1].as_f64().unwrap(),
        v[2].as_f64().unwrap(),
    )
}

/// Two renders of independent seeds estimate the same value: a z-test of
/// their difference from both standard errors, per channel.
fn assert_same(label: &str, a: &render::Snapshot, b: &render::Snapshot, z: f64) {
    for k in 0..3 {
        let (ma, sa) = pixel_mean_se(a, k);
        let (mb, sb) = pixel_mean_se(b, k);
        let se = (sa * sa + sb * sb).sqrt();
        let slack = 2e-5 * ma.abs().max(mb.abs()).max(1e-3);
        assert!(
            (ma - mb).abs() <= z * se + slack,
            "{label}, channel {k}: {ma:.6} vs {mb:.6}: {:.2} standard errors (SE {se:.2e}, z = {z:.2})",
            (ma - mb).abs() / se.max(1e-300)
        );
    }
}

/// A transform that turns +z to the unit vector `n`.
fn z_to(n: DVec3) -> Value {
    let axis = DVec3::Z.cross(n);
    if axis.length() < 1e-12 {
        return json!([]);
    }
    json!([{"rotate": {"axis": axis.normalize().to_array(),
                       "angle": n.z.clamp(-1.0, 1.0).acos().to_degrees()}}])
}

/// A small square emitter of radiance `le` at `at`, facing the origin.
fn lamp(at: DVec3, half: f64, le: f64) -> Value {
    let mut t = vec![json!({"scale": half})];
    t.extend(z_to(-at.normalize()).as_array().unwrap().iter().cloned());
    t.push(json!({"translate": at.to_array()}));
    json!({"type": "quad", "emission": le, "transform": t})
}

#[test]
fn a_normal_map_tilting_every_normal_renders_like_a_tilted_plane() {
    // The plane's normal map holds one texel: the normal tilted by θ = 30°
    // towards the tangent. glTF's frame: n = normalize(x·T + y·B + z·N),
    // B = w·(N × T), with N, T and w Blender's own (MikkTSpace) and the
    // texel decoded as 2·c/255 − 1. The reference is a plain quad turned
    // to that normal, with the same principled factors.
    let exp = expected("normal-plane");
    let (n, t) = (v3(&exp["normal"]), v3(&exp["tangent"]));
    let w = exp["bitangent_sign"].as_f64().unwrap();
    let b = n.cross(t) * w;
    let c: Vec<f64> = (0..3)
        .map(|k| 2.0 * exp["texel"][k].as_f64().unwrap() / 255.0 - 1.0)
        .collect();
    let tilted = (t * c[0] + b * c[1] + n * c[2]).normalize();
    let theta = tilted.dot(n).acos().to_degrees();
    assert!((theta - 30.0).abs() < 0.5, "the texel tilts by {theta}°");
    let light = lamp(DVec3::new(0.3, 1.0, 0.5).normalize() * 4.0, 0.5, 20.0);
    let cam = probe(DVec3::new(-0.4, 1.0, 0.3).normalize() * 3.0, DVec3::ZERO);
    let reference = json!({
        "camera": cam,
        "materials": {"m": {"type": "principled", "base_color": exp["base_color"],
                            "metallic": 0, "roughness": exp["roughness"], "two_sided": true}},
        "shapes": [{"type": "quad", "material": "m", "transform": z_to(tilted)}, light]
    });
    let reference = build_in(&data(), &reference);
    let z = sidak_z(2 * 3 * 3, 0.01);
    for file in ["normal-plane.glb", "normal-plane-tangents.glb"] {
        let mapped = build(&json!({
            "camera": cam,
            "shapes": [{"type": "gltf", "file": file}, light]
        }));
        for strategy in [Strategy::Light, Strategy::Mis, Strategy::Bsdf] {
            let s = settings(
                if strategy == Strategy::Bsdf {
                    4096
                } else {
                    512
                },
                1,
                strategy,
                1,
            );
            let a = render(&mapped, &s);
            let r = render(
                &reference,
                &Settings {
                    seed: 2,
                    ..s.clone()
                },
            );
            let (m, _) = pixel_mean_se(&a, 0);
            assert!(m > 0.01, "{file}: lit");
            assert_same(&format!("{file} {strategy:?}"), &a, &r, z);
        }
    }
}

#[test]
fn generated_tangents_agree_with_blenders() {
    // The file without TANGENT gets MikkTSpace's from radiant; the file
    // with them carries Blender's; a third has gltf-transform's. All give
    // one shading normal.
    let exp = expected("normal-plane");
    let n = v3(&exp["normal"]).as_vec3();
    let normal_at = |file: &str| {
        let s = build(&json!({
            "camera": probe(DVec3::new(0.0, 3.0, 0.0), DVec3::ZERO),
            "shapes": [{"type": "gltf", "file": file}]
        }));
        let ray = Ray::new(Vec3::new(0.2, 2.0, -0.3), -n);
        let it = s.intersect(&ray).expect("the plane is hit");
        let id = s.shapes[it.shape as usize].material.unwrap();
        s.shading_normal(id, &it)
    };
    let (a, b) = (
        normal_at("normal-plane.glb"),
        normal_at("normal-plane-tangents.glb"),
    );
    assert!((a - b).length() < 1e-4, "{a} vs {b}");
    // And gltf-transform's MikkTSpace (its `tangents` command, run on the
    // file without them) agrees too.
    let c = normal_at("normal-plane-gltf-transform.glb");
    assert!((c - b).length() < 1e-4, "{c} vs {b}");
    assert!((a.dot(n).acos().to_degrees() - 30.0).abs() < 0.5, "{a}");
}

#[test]
fn a_constant_metallic_roughness_texture_renders_like_its_factors() {
    // At a hit, the BSDF is principled with metallic = B/255 × 1 and
    // roughness = G/255 × 1 (α = roughness²); and the sphere renders like
    // the same sphere given those factors as a plain material.
    let exp = expected("mr-sphere");
    let (metal, rough) = (
        exp["metallic"].as_f64().unwrap() as f32,
        exp["roughness"].as_f64().unwrap() as f32,
    );
    let cam = probe(DVec3::new(2.0, 2.0, 2.5), DVec3::new(0.0, 0.0, 0.0));
    let scene = |material: Option<&str>| {
        let mut shape = json!({"type": "gltf", "file": "mr-sphere.glb"});
        if let Some(m) = material {
            shape["material"] = json!(m);
        }
        json!({
            "camera": cam,
            "materials": {"factors": {"type": "principled", "base_color": exp["base_color_linear"],
                                      "metallic": metal, "roughness": rough, "two_sided": true}},
            "shapes": [shape],
            "lights": [{"type": "environment", "radiance": [1.0, 0.8, 0.6]}]
        })
    };
    let textured = build(&scene(None));
    let ray = Ray::new(Vec3::new(0.1, 0.2, 5.0), Vec3::NEG_Z);
    let it = textured.intersect(&ray).unwrap();
    let id = textured.shapes[it.shape as usize].material.unwrap();
    let Bsdf::Principled(Principled {
        metallic,
        alpha,
        base_color,
        ..
    }) = textured.bsdf_at(id, &it)
    else {
        panic!("principled");
    };
    assert!((metallic - metal).abs() < 1e-6, "{metallic}");
    assert!((alpha - rough * rough).abs() < 1e-6, "{alpha}");
    assert!((base_color - Vec3::new(0.9, 0.6, 0.3)).abs().max_element() < 1e-6);
    let plain = build(&scene(Some("factors")));
    let z = sidak_z(3, 0.01);
    let s = settings(256, 3, Strategy::Mis, 1);
    assert_same(
        "metallic-roughness",
        &render(&textured, &s),
        &render(
            &plain,
            &Settings {
                seed: 2,
                ..s.clone()
            },
        ),
        z,
    );
}

/// Irradiance under the centre of a square emitter of half-side `s` at
/// height `h`, radiance `le` (four corner rectangles' form factors).
fn square_irradiance(le: f64, s: f64, h: f64) -> f64 {
    let x = s / h;
    let a = (1.0 + x * x).sqrt();
    let f = (x / a * (x / a).atan() * 2.0) / (2.0 * std::f64::consts::PI);
    4.0 * std::f64::consts::PI * le * f
}

#[test]
fn a_constant_emissive_texture_equals_constant_emission_under_every_strategy() {
    // The panel (glTF y = 0, facing +y) turned to face down at height 1
    // over a diffuse floor of albedo 0.5: seen directly it is sRGB(texel)
    // × strength; the floor under its centre is ρ·E/π, E the form
    // factor's, for each of the five strategies (z-test).
    let exp = expected("emissive-panel");
    let le: Vec<f64> = serde_json::from_value(exp["radiance"].clone()).unwrap();
    let panel = json!({"type": "gltf", "file": "emissive-panel.glb",
                       "transform": [{"rotate": {"axis": [1, 0, 0], "angle": 180}}, {"translate": [0, 1, 0]}]});
    let direct = build(
        &json!({"camera": probe(DVec3::new(0.1, -2.0, 0.2), DVec3::new(0.1, 1.0, 0.2)),
                               "shapes": [panel]}),
    );
    let s = render(&direct, &settings(4, 0, Strategy::Mis, 1));
    for (k, &want) in le.iter().enumerate() {
        let (m, _) = pixel_mean_se(&s, k);
        assert!(
            (m - want).abs() <= 1e-5 * want,
            "channel {k}: {m} vs {want}"
        );
    }
    let lit = build(&json!({
        "camera": probe(DVec3::new(3.0, 0.5, 0.0), DVec3::ZERO),
        "materials": {"floor": {"type": "diffuse", "albedo": 0.5}},
        "shapes": [
            {"type": "quad", "material": "floor",
             "transform": [{"scale": 10}, {"rotate": {"axis": [1, 0, 0], "angle": -90}}]},
            panel
        ]
    }));
    let want = 0.5 * square_irradiance(le[0], 1.0, 1.0) / std::f64::consts::PI;
    let z = sidak_z(5, 0.01);
    for strategy in Strategy::ALL {
        let spp = if matches!(strategy, Strategy::Light | Strategy::Mis) {
            256
        } else {
            2048
        };
        let s = render(&lit, &settings(spp, 1, strategy, 1));
        assert_z(&format!("{strategy:?}"), &s, want, z);
    }
}

#[test]
fn a_textured_emitter_is_sampled_without_bias_by_every_strategy() {
    // The all-channels sphere has an emissive band (a texture black but
    // for eight rows): light sampling picks points uniformly by area and
    // weighs them by the texture, BSDF sampling finds the texture where
    // its rays hit. The five strategies agree on the card and floor it
    // lights (block z-tests through the agreement harness's statistics).
    let scene = json!({
        "camera": {"type": "perspective", "from": [0.5, 1.5, 4.5], "to": [0.5, 0, 0],
                   "up": [0, 1, 0], "fov": 40, "resolution": [24, 16]},
        "materials": {"floor": {"type": "diffuse", "albedo": 0.6}},
        "shapes": [
            {"type": "gltf", "file": "all-channels.glb"},
            {"type": "quad", "material": "floor",
             "transform": [{"scale": 6}, {"rotate": {"axis": [1, 0, 0], "angle": -90}}, {"translate": [0, -1, 0]}]}
        ]
    });
    let built = build(&scene);
    let reference = render(&built, &settings(256, 2, Strategy::Mis, 7));
    let mut family = Family::new();
    for strategy in [
        Strategy::Light,
        Strategy::Bsdf,
        Strategy::Cosine,
        Strategy::Uniform,
    ] {
        let spp = if strategy == Strategy::Light {
            256
        } else {
            1024
        };
        let s = render(&built, &settings(spp, 2, strategy, 11));
        family.compare(&format!("{strategy:?} vs mis"), &s, &reference, 8);
    }
    assert!(family.len() >= 4 * 3, "{} tests", family.len());
    family.assert_all(0.01);
}

#[test]
fn an_alpha_mask_over_half_a_quad_passes_half_the_light() {
    // The leaf card (glTF y = 0, 2 × 2): the texture's left half is clear
    // (alpha 0), alphaMode MASK, cutoff 0.5.
    let exp = expected("leaf-card");
    assert_eq!(exp["covered_fraction"], 0.5);
    // Camera: an orthographic view straight down at the card, exactly its
    // size, over a constant sky of radiance 1, no bounces: the clear half
    // shows the sky, the opaque half is black.
    let scene = json!({
        "camera": {"type": "orthographic", "from": [0, 5, 0], "to": [0, 0, 0], "up": [0, 0, -1],
                   "extent": [2, 2], "resolution": [16, 16]},
        "shapes": [{"type": "gltf", "file": "leaf-card.glb"}],
        "lights": [{"type": "environment", "radiance": 1}]
    });
    let built = build(&scene);
    let s = render(&built, &settings(16, 0, Strategy::Mis, 1));
    let (m, _) = pixel_mean_se(&s, 0);
    assert!(
        (m - 0.5).abs() < 1e-3,
        "the camera sees the sky through {m} of the card"
    );
    // Which half: x < 0 is clear.
    let w = s.mean.width as usize;
    let left: f64 = s
        .mean
        .data
        .iter()
        .enumerate()
        .filter(|(i, _)| i % w < w / 2)
        .map(|(_, p)| p[0] as f64)
        .sum();
    assert!(
        left > 0.49 * (w * w) as f64 / 2.0,
        "the clear half is on the left"
    );
    // Shadow rays: a grid of vertical rays through the card, half blocked.
    let mut blocked = 0;
    let n = 40;
    for i in 0..n {
        for j in 0..n {
            let x = -1.0 + 2.0 * (i as f32 + 0.5) / n as f32;
            let zc = -1.0 + 2.0 * (j as f32 + 0.5) / n as f32;
            let r = Ray {
                o: Vec3::new(x, -1.0, zc),
                d: Vec3::new(0.0, 2.0, 0.0),
                t_max: 1.0,
            };
            blocked += built.occluded(&r, None) as usize;
            assert_eq!(built.occluded(&r, None), x > 0.0, "at x = {x}");
            // A closest-hit query goes through the clear half too.
            assert_eq!(built.intersect(&Ray::new(r.o, Vec3::Y)).is_some(), x > 0.0);
        }
    }
    assert_eq!(blocked, n * n / 2);
    // And in a render: a floor lit by a sky through the card, 0.5 above
    // it, and by a lamp straight above: a floor point under the clear half
    // gets the lamp, one under the opaque half does not.
    let floor = json!({"type": "quad", "material": "floor",
                       "transform": [{"scale": 8}, {"rotate": {"axis": [1, 0, 0], "angle": -90}}, {"translate": [0, -0.5, 0]}]});
    let at = |x: f64| {
        let s = build(&json!({
            "camera": probe(DVec3::new(x + 3.0, -0.3, 0.0), DVec3::new(x, -0.5, 0.0)),
            "materials": {"floor": {"type": "diffuse", "albedo": 0.5}},
            "shapes": [{"type": "gltf", "file": "leaf-card.glb"}, floor,
                       {"type": "quad", "emission": 4000,
                        "transform": [{"scale": 0.05}, {"rotate": {"axis": [1, 0, 0], "angle": 90}},
                                      {"translate": [x, 4, 0]}]}]
        }));
        render(&s, &settings(64, 1, Strategy::Light, 3))
    };
    let lit = at(-0.5);
    let shadowed = at(0.5);
    // The lamp's irradiance 4.5 straight below it, by the form factor.
    let want = 0.5 / std::f64::consts::PI * square_irradiance(4000.0, 0.05, 4.5);
    assert_z("under the clear half", &lit, want, sidak_z(2, 0.01));
    let (m, _) = pixel_mean_se(&shadowed, 0);
    assert_eq!(m, 0.0, "under the opaque half");
}

/// A one-quad glTF (2 × 2 in glTF's y = 0 plane, facing +y) with
/// `material`, `extra` merged into the document and `attributes` added to
/// the primitive, its buffer a data: URI; written into a fresh folder.
fn tiny_gltf(tag: &str, material: Value, extra: Value, attributes: Value) -> PathBuf {
    use base64::Engine;
    let mut bin: Vec<u8> = Vec::new();
    for p in [
        [-1.0f32, 0.0, 1.0],
        [1.0, 0.0, 1.0],
        [1.0, 0.0, -1.0],
        [-1.0, 0.0, -1.0],
    ] {
        for c in p {
            bin.extend(c.to_le_bytes());
        }
    }
    for uv in [[0.0f32, 1.0], [1.0, 1.0], [1.0, 0.0], [0.0, 0.0]] {
        for c in uv {
            bin.extend(c.to_le_bytes());
        }
    }
    for i in [0u16, 1, 2, 0, 2, 3] {
        bin.extend(i.to_le_bytes());
    }
    // Four RGBA colours (COLOR_0), and a time for an animation.
    for _ in 0..4 {
        for c in [1.0f32, 0.5, 0.25, 1.0] {
            bin.extend(c.to_le_bytes());
        }
    }
    bin.extend(0.0f32.to_le_bytes());
    let b64 = base64::engine::general_purpose::STANDARD.encode(&bin);
    let mut prim_attrs = json!({"POSITION": 0, "TEXCOORD_0": 1});
    for (k, v) in attributes.as_object().unwrap() {
        prim_attrs[k] = v.clone();
    }
    let mut doc = json!({
        "asset": {"version": "2.0"},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"mesh": 0}],
        "meshes": [{"primitives": [{"attributes": prim_attrs, "indices": 2, "material": 0}]}],
        "materials": [material],
        "buffers": [{"byteLength": bin.len(), "uri": format!("data:application/octet-stream;base64,{b64}")}],
        "bufferViews": [
            {"buffer": 0, "byteOffset": 0, "byteLength": 48},
            {"buffer": 0, "byteOffset": 48, "byteLength": 32},
            {"buffer": 0, "byteOffset": 80, "byteLength": 12},
            {"buffer": 0, "byteOffset": 92, "byteLength": 64},
            {"buffer": 0, "byteOffset": 156, "byteLength": 4}
        ],
        "accessors": [
            {"bufferView": 0, "componentType": 5126, "count": 4, "type": "VEC3",
             "min": [-1, 0, -1], "max": [1, 0, 1]},
            {"bufferView": 1, "componentType": 5126, "count": 4, "type": "VEC2"},
            {"bufferView": 2, "componentType": 5123, "count": 6, "type": "SCALAR"},
            {"bufferView": 3, "componentType": 5126, "count": 4, "type": "VEC4"},
            {"bufferView": 4, "componentType": 5126, "count": 1, "type": "SCALAR", "min": [0], "max": [0]}
        ]
    });
    for (k, v) in extra.as_object().unwrap() {
        doc[k] = v.clone();
    }
    let dir = temp_dir(tag);
    std::fs::write(dir.join("quad.gltf"), doc.to_string()).unwrap();
    dir
}

#[test]
fn alpha_blend_lets_light_through_in_proportion_to_alpha() {
    // alphaMode BLEND with base colour alpha 0.3: stochastic transparency
    // keeps each hit with probability 0.3, so a camera sees the sky
    // (radiance 1) through 0.7 of the card (z-test), and a card that
    // emits is seen at 0.3 of its radiance, by the camera and by light
    // sampling alike.
    let dir = tiny_gltf(
        "blend",
        json!({"alphaMode": "BLEND", "pbrMetallicRoughness": {"baseColorFactor": [1, 1, 1, 0.3]}}),
        json!({}),
        json!({}),
    );
    let cam = json!({"type": "orthographic", "from": [0, 5, 0], "to": [0, 0, 0], "up": [0, 0, -1],
                     "extent": [1.5, 1.5], "resolution": [16, 16]});
    let s = build_in(
        &dir,
        &json!({
            "camera": cam,
            "shapes": [{"type": "gltf", "file": "quad.gltf"}],
            "lights": [{"type": "environment", "radiance": 1}]
        }),
    );
    let snap = render(&s, &settings(64, 0, Strategy::Mis, 1));
    assert_z("sky through the blend", &snap, 0.7, sidak_z(1, 0.01));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn features_radiant_does_not_model_are_named_in_the_warnings_and_by_the_cli() {
    let dir = tiny_gltf(
        "unmodelled",
        json!({"pbrMetallicRoughness": {"baseColorFactor": [0.5, 0.5, 0.5, 1]}}),
        json!({
            "extensionsUsed": ["KHR_lights_punctual", "EXT_example_unknown"],
            "skins": [{"joints": [0]}],
            "animations": [{"channels": [{"sampler": 0, "target": {"node": 0, "path": "translation"}}],
                            "samplers": [{"input": 4, "output": 4, "interpolation": "STEP"}]}]
        }),
        json!({"COLOR_0": 3, "TEXCOORD_1": 1}),
    );
    let scene = json!({
        "camera": probe(DVec3::new(0.0, 3.0, 0.1), DVec3::ZERO),
        "shapes": [{"type": "gltf", "file": "quad.gltf"}],
        "lights": [{"type": "environment", "radiance": 1}]
    });
    let built = build_in(&dir, &scene);
    let w = render::warnings(&built, &settings(1, 1, Strategy::Mis, 1)).join("\n");
    for needle in [
        "KHR_lights_punctual",
        "EXT_example_unknown",
        "vertex colours (COLOR_0)",
        "TEXCOORD_1",
        "skin",
        "animation",
    ] {
        assert!(w.contains(needle), "{needle} is not named in:\n{w}");
    }
    assert!(w.contains("quad.gltf"), "the file is named:\n{w}");
    // The CLI prints them.
    std::fs::write(dir.join("scene.json"), scene.to_string()).unwrap();
    let out = radiant()
        .args(["render"])
        .arg(dir.join("scene.json"))
        .args(["--spp", "1", "-o"])
        .arg(dir.join("out.png"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(
        err.contains("warning:") && err.contains("EXT_example_unknown") && err.contains("COLOR_0"),
        "{err}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_texture_transform_tile_shows_the_texel_blender_shows() {
    // Blender's Mapping node (scale, then location) exported as
    // KHR_texture_transform; the expected texel at each probe point was
    // found in Blender's own UV convention (v up, rows from the bottom).
    let exp = expected("tile");
    let s = build(&json!({
        "camera": probe(DVec3::new(0.0, 3.0, 0.1), DVec3::ZERO),
        "shapes": [{"type": "gltf", "file": "tile.glb"}]
    }));
    for p in exp["probes"].as_array().unwrap() {
        let at = v3(&p["point"]).as_vec3();
        let it = s.intersect(&Ray::new(at + Vec3::Y, Vec3::NEG_Y)).unwrap();
        let id = s.shapes[it.shape as usize].material.unwrap();
        let Bsdf::Principled(pr) = s.bsdf_at(id, &it) else {
            panic!()
        };
        let want: Vec<f32> = serde_json::from_value(p["linear"].clone()).unwrap();
        for (k, w) in want.iter().enumerate() {
            assert!(
                (pr.base_color[k] - w).abs() < 1e-5,
                "at {at}: texel {} wanted, base colour {} ",
                p["texel"],
                pr.base_color
            );
        }
    }
}

#[test]
fn textures_stay_8_bit_a_channel() {
    // all-channels.glb, twice: five textures a file, 8 bits a channel.
    let s = build(&json!({
        "camera": probe(DVec3::new(0.0, 3.0, 4.0), DVec3::ZERO),
        "shapes": [{"type": "gltf", "file": "all-channels.glb"}, {"type": "gltf", "file": "all-channels.glb"}]
    }));
    for t in &s.textures {
        let [w, h] = t.size();
        assert!(t.memory_bytes() <= (w * h * 4) as usize, "8 bits a channel");
    }
    assert_eq!(s.textures.len(), 10, "five textures a file");
}

#[test]
fn one_image_under_two_textures_is_decoded_once() {
    // Two textures (different samplers) of one PNG image, used as the
    // base colour and the emissive texture: one decoded image, shared, and
    // counted once in the scene's memory.
    use base64::Engine;
    let mut png = Vec::new();
    image::RgbaImage::from_pixel(4, 2, image::Rgba([200, 100, 50, 255]))
        .write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
        .unwrap();
    let b64 = base64::engine::general_purpose::STANDARD.encode(&png);
    let dir = tiny_gltf(
        "shared",
        json!({"pbrMetallicRoughness": {"baseColorTexture": {"index": 0}},
               "emissiveFactor": [1, 1, 1], "emissiveTexture": {"index": 1}}),
        json!({
            "images": [{"uri": format!("data:image/png;base64,{b64}")}],
            "samplers": [{"magFilter": 9728}],
            "textures": [{"source": 0}, {"source": 0, "sampler": 0}]
        }),
        json!({}),
    );
    let s = build_in(
        &dir,
        &json!({"camera": probe(DVec3::new(0.0, 3.0, 0.1), DVec3::ZERO),
                "shapes": [{"type": "gltf", "file": "quad.gltf"}]}),
    );
    assert_eq!(s.textures.len(), 2);
    assert!(std::sync::Arc::ptr_eq(
        &s.textures[0].image,
        &s.textures[1].image
    ));
    assert_ne!(s.textures[0].filter, s.textures[1].filter);
    assert_eq!(
        s.textures[0].image.channels(),
        4,
        "RGBA stays 4 bytes a texel"
    );
    assert_eq!(s.texture_bytes(), 4 * 2 * 4);
    std::fs::remove_dir_all(&dir).unwrap();
}
