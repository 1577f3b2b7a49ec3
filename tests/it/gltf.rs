//! The `gltf` shape, on files made by trimesh and pygltflib
//! (tests/data/gltf/make_fixtures.py) and checked by the Khronos validator
//! (tests/data/gltf/README.md). Expected values come from the files'
//! *.expected.json, which the script computed on its own from the scene
//! graph and the texture.

use crate::common::stats::{assert_z, sidak_z};
use glam::Vec3;
use radiant::render::geometry::Ray;
use radiant::render::material::{Bsdf, Dielectric, Principled};
use radiant::render::{self, NoObserver, PassOptions, SamplerKind, Settings, Strategy};
use radiant::scene::{self, BuildLimits, SceneErrorKind};
use serde_json::{json, Value};
use std::path::{Path, PathBuf};

fn data() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/gltf")
}

fn expected(name: &str) -> Value {
    serde_json::from_slice(&std::fs::read(data().join(name)).unwrap()).unwrap()
}

fn build_in(dir: &Path, scene: &Value) -> Result<render::Scene, scene::SceneError> {
    let desc = scene::parse_value(scene)?;
    scene::build(&desc, &BuildLimits::with_assets(dir))
}

fn build(scene: &Value) -> Result<render::Scene, scene::SceneError> {
    build_in(&data(), scene)
}

/// A camera with a tiny field of view aimed at `at` from `from`.
fn probe_camera(from: [f64; 3], at: [f64; 3]) -> Value {
    json!({"type": "perspective", "from": from, "to": at, "up": [0, 1, 0], "fov": 0.001, "resolution": [8, 8]})
}

fn render(scene: &render::Scene, settings: &Settings) -> render::Snapshot {
    render::render(scene, settings, &PassOptions::default(), &mut NoObserver)
        .film
        .snapshot()
}

fn mean(s: &render::Snapshot) -> [f64; 3] {
    let n = s.mean.data.len() as f64;
    let mut m = [0.0; 3];
    for p in &s.mean.data {
        for k in 0..3 {
            m[k] += p[k] as f64 / n;
        }
    }
    m
}

fn settings(spp: u32, max_depth: u32, strategy: Strategy) -> Settings {
    Settings {
        spp: Some(spp),
        max_depth,
        rr_depth: None,
        strategy,
        sampler: SamplerKind::Independent,
        ..Settings::default()
    }
}

#[test]
fn texture_colour_is_the_linearized_texel_times_the_factor() {
    // A ray down onto each texel's centre of a textured quad: the material
    // resolved at the hit (glTF's metallic-roughness, our `principled`)
    // has base colour factor × linear(texel), exactly.
    let exp = expected("textured.expected.json");
    let scene = json!({
        "camera": probe_camera([0.0, 0.0, 5.0], [0.0, 0.0, 0.0]),
        "shapes": [{"type": "gltf", "file": "textured.glb"}],
        "lights": [{"type": "environment", "radiance": 1}]
    });
    let built = build(&scene).unwrap();
    assert_eq!(built.textures.len(), 1);
    for probe in exp["probes"].as_array().unwrap() {
        let p: Vec<f32> = serde_json::from_value(probe["point"].clone()).unwrap();
        let ray = Ray::new(Vec3::new(p[0], p[1], 5.0), Vec3::NEG_Z);
        let it = built.intersect(&ray).expect("the ray hits the quad");
        let id = built.shapes[it.shape as usize].material.unwrap();
        let Bsdf::Principled(Principled {
            base_color,
            metallic,
            ..
        }) = built.bsdf_at(id, &it)
        else {
            panic!("a glTF material is principled");
        };
        assert_eq!(metallic, 0.0);
        let want: Vec<f32> = serde_json::from_value(probe["albedo"].clone()).unwrap();
        for k in 0..3 {
            assert!(
                (base_color[k] - want[k]).abs() <= 1e-4 * want[k].max(1e-2),
                "texel {} at {p:?}: channel {k} is {} but the linearized texel × factor is {}",
                probe["texel"],
                base_color[k],
                want[k]
            );
        }
    }
    // And it renders: a lit, finite image.
    let s = render(&built, &settings(4, 1, Strategy::Mis));
    let m = mean(&s);
    assert!(m.iter().all(|c| c.is_finite() && *c > 0.0), "{m:?}");
}

#[test]
fn node_transforms_place_the_geometry_where_the_graph_says() {
    let exp = expected("hierarchy.expected.json");
    let scene = json!({
        "camera": probe_camera([0.0, 0.0, 40.0], [0.0, 0.0, 0.0]),
        "shapes": [{"type": "gltf", "file": "hierarchy.gltf"}]
    });
    let built = build(&scene).unwrap();
    // The three meshes lie apart in x: box in [8, 12], the mirrored quad in
    // [-2, 2], the non-indexed quad in [18, 22].
    let mut found = std::collections::BTreeMap::new();
    for prim in built.accel.prims() {
        let radiant::render::accel::PrimRef::Tri { p, tri } = prim else {
            continue;
        };
        let name = match p[0].x {
            x if (7.5..12.5).contains(&x) => "box",
            x if (-2.5..2.5).contains(&x) => "mirrored",
            x if (17.5..22.5).contains(&x) => "flat",
            x => panic!("a triangle at x = {x}, where no node puts one"),
        };
        let e = found.entry(name).or_insert((
            glam::Vec3::splat(f32::INFINITY),
            glam::Vec3::splat(f32::NEG_INFINITY),
            Vec::new(),
        ));
        for v in p {
            e.0 = e.0.min(v);
            e.1 = e.1.max(v);
        }
        e.2.push((p, built.tris[tri as usize]));
    }
    assert_eq!(found.len(), 3, "{:?}", found.keys());
    assert_eq!(found["box"].2.len(), 12);
    assert_eq!(found["mirrored"].2.len(), 2);
    assert_eq!(found["flat"].2.len(), 2, "the non-indexed quad");
    for (name, (lo, hi, tris)) in &found {
        let want_lo: [f32; 3] = serde_json::from_value(exp[name]["min"].clone()).unwrap();
        let want_hi: [f32; 3] = serde_json::from_value(exp[name]["max"].clone()).unwrap();
        assert!(
            (*lo - glam::Vec3::from(want_lo)).abs().max_element() < 1e-5
                && (*hi - glam::Vec3::from(want_hi)).abs().max_element() < 1e-5,
            "{name}: bounds {lo:?}..{hi:?}, the scene graph says {want_lo:?}..{want_hi:?}"
        );
        if let Some(n) = exp[name].get("normal") {
            let want: [f32; 3] = serde_json::from_value(n.clone()).unwrap();
            let want = glam::Vec3::from(want);
            for (p, info) in tris {
                // The front (winding) faces the inverse-transpose normal,
                // also where the determinant is negative...
                let ng = (p[1] - p[0]).cross(p[2] - p[0]).normalize();
                assert!(
                    (ng - want).length() < 1e-5,
                    "{name} (det {}): geometric normal {ng:?}, want {want:?}",
                    exp[name]["det"]
                );
                // ...and so do the file's vertex normals.
                let ix = info.normals.expect("the file has normals");
                for i in ix {
                    let ns = built.normals[i as usize];
                    assert!((ns - want).length() < 1e-5, "{name}: shading normal {ns:?}");
                }
            }
        }
    }
}

#[test]
fn the_files_camera_is_used_when_the_scene_has_none() {
    let exp = expected("hierarchy.expected.json")["camera"].clone();
    let scene = json!({"shapes": [{"type": "gltf", "file": "hierarchy.gltf"}]});
    let built = build(&scene).unwrap();
    let c = &built.camera;
    let from: [f32; 3] = serde_json::from_value(exp["from"].clone()).unwrap();
    assert!((c.origin - glam::Vec3::from(from)).length() < 1e-5);
    assert!((c.forward - glam::Vec3::NEG_Z).length() < 1e-6);
    assert!((c.up - glam::Vec3::Y).length() < 1e-6);
    let fov = exp["fov_deg"].as_f64().unwrap();
    match c.projection {
        radiant::render::camera::Projection::Perspective { tan_half } => {
            let want = (fov.to_radians() / 2.0).tan() as f32;
            assert!((tan_half - want).abs() < 1e-6, "{tan_half} vs {want}");
        }
        _ => panic!("a perspective camera"),
    }
    // The aspect ratio is the scene's (the default 256 × 256), not the
    // file's 1.5.
    assert_eq!((c.width, c.height), (256, 256));
    // The shape's transform moves the camera with the model.
    let moved = json!({"shapes": [{"type": "gltf", "file": "hierarchy.gltf", "transform": [{"translate": [1, 2, 3]}]}]});
    let c = build(&moved).unwrap().camera;
    assert!((c.origin - glam::Vec3::new(1.0, 2.0, 33.0)).length() < 1e-5);
    // Without a camera anywhere: a clear error.
    let e = build(&json!({"shapes": [{"type": "gltf", "file": "textured.glb"}]}))
        .err()
        .unwrap();
    assert_eq!(e.path, "/camera");
    assert!(e.message.contains("none of its glTF files has one"), "{e}");
}

#[test]
fn emissive_strength_scales_the_emitted_radiance() {
    let exp = expected("emissive.expected.json");
    let factor: [f64; 3] = serde_json::from_value(exp["emissive_factor"].clone()).unwrap();
    let strength = exp["emissive_strength"].as_f64().unwrap();
    assert!(strength > 1.0);
    let scene = json!({
        "camera": probe_camera([0.2, 0.1, 5.0], [0.2, 0.1, 0.0]),
        "shapes": [{"type": "gltf", "file": "emissive.glb"}]
    });
    let built = build(&scene).unwrap();
    assert_eq!(
        built.lights.list.len(),
        1,
        "the emissive mesh is an area light"
    );
    // Seen by the camera: factor × strength, exactly.
    let got = mean(&render(&built, &settings(2, 0, Strategy::Mis)));
    for k in 0..3 {
        let want = factor[k] * strength;
        assert!(
            (got[k] - want).abs() <= 1e-6 * want,
            "channel {k}: {} vs factor × strength = {want}",
            got[k]
        );
    }
}

/// Irradiance at a point under the centre of a square emitter of half-side
/// `s` at height `h`, radiance `le`: four corner rectangles, each with the
/// differential-area-to-parallel-rectangle form factor.
fn square_irradiance(le: f64, s: f64, h: f64) -> f64 {
    let x = s / h;
    let a = (1.0 + x * x).sqrt();
    let f = (x / a * (x / a).atan() * 2.0) / (2.0 * std::f64::consts::PI);
    4.0 * std::f64::consts::PI * le * f
}

#[test]
fn an_emissive_mesh_lights_the_scene_as_an_area_light() {
    // The emissive quad turned to face down at height 1 over a diffuse
    // floor of albedo 0.5: the floor's radiance is ρ·E/π with E from the
    // form factor, for light sampling and for MIS (z-test).
    let exp = expected("emissive.expected.json");
    let factor: [f64; 3] = serde_json::from_value(exp["emissive_factor"].clone()).unwrap();
    let le = factor[0] * exp["emissive_strength"].as_f64().unwrap();
    let scene = json!({
        "camera": probe_camera([3.0, 0.0, 0.5], [0.0, 0.0, 0.0]),
        "materials": {"floor": {"type": "diffuse", "albedo": 0.5}},
        "shapes": [
            {"type": "quad", "material": "floor", "transform": [{"scale": 10}]},
            {"type": "gltf", "file": "emissive.glb",
             "transform": [{"rotate": {"axis": [1, 0, 0], "angle": 180}}, {"translate": [0, 0, 1]}]}
        ]
    });
    let want = 0.5 * square_irradiance(le, 1.0, 1.0) / std::f64::consts::PI;
    let z = sidak_z(2, 0.01);
    for strategy in [Strategy::Light, Strategy::Mis] {
        let s = render_json_in(&scene, &settings(256, 1, strategy));
        assert_z(&format!("{strategy:?}"), &s, want, z);
    }
}

fn render_json_in(scene: &Value, settings: &Settings) -> render::Snapshot {
    let built = build(scene).unwrap();
    render(&built, settings)
}

#[test]
fn an_unsupported_required_extension_is_named() {
    let scene = json!({
        "camera": probe_camera([0.0, 0.0, 5.0], [0.0, 0.0, 0.0]),
        "shapes": [{"type": "quad"}, {"type": "gltf", "file": "draco-required.glb"}]
    });
    let e = build(&scene).err().unwrap();
    assert_eq!(e.kind, SceneErrorKind::Unsupported);
    assert_eq!(e.path, "/shapes/1/file");
    assert!(
        e.message.contains("KHR_draco_mesh_compression")
            && e.message.contains("draco-required.glb"),
        "{e}"
    );
}

/// A folder holding `root/` (the asset folder) and a file beside it that a
/// traversal would reach.
fn sandbox(tag: &str) -> (PathBuf, PathBuf) {
    let dir = std::env::temp_dir().join(format!("radiant-gltf-{tag}-{}", std::process::id()));
    let root = dir.join("root");
    std::fs::create_dir_all(&root).unwrap();
    std::fs::write(dir.join("escape.bin"), vec![0u8; 4096]).unwrap();
    (dir, root)
}

#[test]
fn paths_out_of_the_asset_folder_are_refused() {
    let (dir, root) = sandbox("escape");
    let cam = probe_camera([0.0, 0.0, 5.0], [0.0, 0.0, 0.0]);
    // In the shape's file: refused at parse time, naming the path.
    for (file, needle) in [
        ("../escape.glb", "'..'"),
        ("models/../../escape.glb", "'..'"),
        ("/tmp/escape.glb", "absolute"),
        ("file:///tmp/escape.glb", "file: URIs"),
    ] {
        let e = build_in(
            &root,
            &json!({"camera": cam, "shapes": [{"type": "gltf", "file": file}]}),
        )
        .err()
        .unwrap();
        assert_eq!(e.path, "/shapes/0/file", "{file}");
        assert!(
            e.message.contains(file) && e.message.contains(needle),
            "{file}: {e}"
        );
    }
    // In a buffer's uri inside the .gltf (the fixture points at
    // ../escape.bin, which exists beside the folder), and variants of it.
    let text = std::fs::read_to_string(data().join("escape.gltf")).unwrap();
    let mut gltf: Value = serde_json::from_str(&text).unwrap();
    // The bytes the buffer should hold.
    let bytes = std::fs::read(data().join("escape-quad.bin")).unwrap();
    let abs = dir.join("escape.bin").to_string_lossy().to_string();
    for (uri, needle) in [
        ("../escape.bin".to_string(), "'..'"),
        ("%2E%2E/escape.bin".to_string(), "'..'"),
        (abs.clone(), "absolute"),
        (format!("file://{abs}"), "file: URIs"),
    ] {
        gltf["buffers"][0]["uri"] = json!(uri);
        std::fs::write(root.join("model.gltf"), gltf.to_string()).unwrap();
        let e = build_in(
            &root,
            &json!({"camera": cam, "shapes": [{"type": "gltf", "file": "model.gltf"}]}),
        )
        .err()
        .unwrap();
        assert_eq!(e.path, "/shapes/0/file", "{uri}");
        assert!(
            e.message.contains("buffer 0")
                && e.message.contains(&uri)
                && e.message.contains(needle),
            "{uri}: {e}"
        );
    }
    // The same file with its buffer inside the folder loads: as a data:
    // URI, and as a file in a folder beside it.
    let load = |gltf: &Value| {
        std::fs::write(root.join("model.gltf"), gltf.to_string()).unwrap();
        build_in(
            &root,
            &json!({"camera": cam, "shapes": [{"type": "gltf", "file": "model.gltf"}]}),
        )
        .map(|s| s.triangle_count())
    };
    use base64::Engine;
    let b64 = base64::engine::general_purpose::STANDARD.encode(&bytes);
    gltf["buffers"][0]["uri"] = json!(format!("data:application/octet-stream;base64,{b64}"));
    assert_eq!(load(&gltf), Ok(2));
    std::fs::create_dir_all(root.join("bin")).unwrap();
    std::fs::write(root.join("bin/quad.bin"), bytes).unwrap();
    gltf["buffers"][0]["uri"] = json!("bin/quad.bin");
    assert_eq!(load(&gltf), Ok(2));
    // A link inside the folder that leads out is refused too.
    #[cfg(unix)]
    {
        std::os::unix::fs::symlink(data().join("textured.glb"), root.join("link.glb")).unwrap();
        let e = build_in(
            &root,
            &json!({"camera": cam, "shapes": [{"type": "gltf", "file": "link.glb"}]}),
        )
        .err()
        .unwrap();
        assert!(e.message.contains("outside the asset folder"), "{e}");
    }
    // A missing file is named.
    let e = build_in(
        &root,
        &json!({"camera": cam, "shapes": [{"type": "gltf", "file": "nope.glb"}]}),
    )
    .err()
    .unwrap();
    assert!(
        e.message.contains("\"nope.glb\"") && e.message.contains("no such file"),
        "{e}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn triangles_of_gltf_files_count_against_the_limit() {
    let scene = json!({
        "camera": probe_camera([0.0, 0.0, 40.0], [0.0, 0.0, 0.0]),
        "shapes": [{"type": "gltf", "file": "hierarchy.gltf"}]
    });
    let desc = scene::parse_value(&scene).unwrap();
    let mut limits = BuildLimits::with_assets(data());
    limits.max_triangles = 15;
    let e = scene::build(&desc, &limits).err().unwrap();
    assert_eq!(e.kind, SceneErrorKind::TooLarge);
    assert!(scene::import_files(&desc, &limits).is_err());
    limits.max_triangles = 16;
    assert!(scene::import_files(&desc, &limits).is_ok());
    assert_eq!(scene::build(&desc, &limits).unwrap().triangle_count(), 16);
}

#[test]
fn a_scene_without_textures_keeps_no_uvs() {
    // Model only what a scene needs: the untextured hierarchy keeps no
    // texture coordinates and no textures, the textured quad keeps four.
    let h = build(&json!({"shapes": [{"type": "gltf", "file": "hierarchy.gltf"}]})).unwrap();
    assert!(h.uvs.is_empty() && h.textures.is_empty());
    assert!(h.tris.iter().all(|t| t.uvs.is_none()));
    let t = build(&json!({
        "camera": probe_camera([0.0, 0.0, 5.0], [0.0, 0.0, 0.0]),
        "shapes": [{"type": "gltf", "file": "textured.glb"}]
    }))
    .unwrap();
    assert_eq!(t.uvs.len(), 4);
    // The sample model for the showcase loads too.
    let models = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes");
    let s = build_in(&models, &json!({"shapes": [{"type": "gltf", "file": "models/still-life.glb"}], "camera": probe_camera([0.0, 3.0, 6.0], [0.0, 0.5, 0.0])})).unwrap();
    assert!(s.triangle_count() > 500 && s.textures.len() == 1);
    // Memory: at most 200 bytes a triangle besides the textures.
    let tex: usize = s.textures.iter().map(|t| t.memory_bytes()).sum();
    let per_tri = (s.memory_bytes() - tex) as f64 / s.triangle_count() as f64;
    assert!(per_tri <= 200.0, "{per_tri:.1} bytes a triangle");
    eprintln!(
        "still-life: {} triangles, {per_tri:.1} bytes a triangle besides {tex} bytes of texture",
        s.triangle_count()
    );
}

#[test]
fn the_bundled_showcase_brings_glass_metal_and_a_texture_from_its_gltf() {
    // scenes/showcase.json by name: its model is read from the files
    // bundled in the binary. Glass comes from KHR_materials_transmission +
    // KHR_materials_ior, metal from metallic 1.
    let text = scene::bundled("showcase").unwrap();
    let desc = scene::parse_str(text).unwrap();
    let built = scene::build(&desc, &BuildLimits::bundled()).unwrap();
    assert_eq!(built.textures.len(), 1, "the checker floor");
    let glass = built
        .materials
        .iter()
        .filter(|m| matches!(m.bsdf, Bsdf::Dielectric(Dielectric { eta }) if eta == 1.5))
        .count();
    let metals = built
        .materials
        .iter()
        .filter(
            |m| matches!(m.bsdf, Bsdf::Principled(Principled { metallic, .. }) if metallic == 1.0),
        )
        .count();
    assert_eq!((glass, metals), (1, 2), "{:?}", built.materials);
    // Without the bundled files a bundled scene's model cannot be found.
    let Err(err) = scene::build(&desc, &BuildLimits::with_assets(data())) else {
        panic!("the model is not in tests/data/gltf");
    };
    assert!(err.message.contains("showcase.glb"), "{err}");
}
