//! Scene parsing errors name the JSON pointer of what is wrong.

use super::*;

fn err(text: &str) -> SceneError {
    match parse_str(text) {
        Ok(_) => panic!("accepted: {text}"),
        Err(e) => e,
    }
}

const CAM: &str = r#""camera": {"type": "perspective", "from": [0,0,5], "to": [0,0,0], "fov": 40, "resolution": [8, 8]}"#;

fn with(rest: &str) -> String {
    format!("{{{CAM}, {rest}}}")
}

#[test]
fn pointers_name_the_bad_value() {
    let cases: &[(String, &str, &str)] = &[
        (with(r#""shapes": [{"type": "sphere", "center": [0,0,0], "radius": -1}]"#), "/shapes/0/radius", "positive"),
        (with(r#""shapes": [{"type": "quad"}, {"type": "sphere", "center": [0,0,0], "radius": 1, "radiuss": 2}]"#), "/shapes/1/radiuss", "unknown field"),
        (with(r#""shapes": [{"type": "quad", "material": "nope"}]"#), "/shapes/0/material", "no material named"),
        (with(r#""shapes": [{"type": "torus"}]"#), "/shapes/0/type", "torus"),
        (with(r#""shapes": [{"type": "gltf", "file": "../a.glb"}]"#), "/shapes/0/file", "'..' would leave the asset folder"),
        (with(r#""shapes": [{"type": "gltf", "file": "/etc/a.glb"}]"#), "/shapes/0/file", "absolute paths are not allowed"),
        (with(r#""shapes": [{"type": "gltf", "file": "file:///etc/a.glb"}]"#), "/shapes/0/file", "file: URIs are not allowed"),
        (with(r#""shapes": [{"type": "gltf", "file": "a.obj"}]"#), "/shapes/0/file", "not a .gltf or .glb"),
        (r#"{"shapes": [{"type": "quad"}]}"#.to_string(), "", "missing field `camera`"),
        (with(r#""shapes": [{"type": "quad", "transform": [1,0,0,0, 0,1,0,0, 0,0,0,0, 0,0,0,1]}]"#), "/shapes/0/transform", "singular"),
        (with(r#""shapes": [{"type": "quad", "transform": [{"rotate": {"axis": [0,0,0], "angle": 3}}]}]"#), "/shapes/0/transform/0/rotate/axis", "zero"),
        (with(r#""shapes": [{"type": "quad", "transform": [{"spin": 3}]}]"#), "/shapes/0/transform/0/spin", "unknown transform step"),
        (with(r#""shapes": [{"type": "mesh", "positions": [[0,0,0]], "indices": [[0,0,1]]}]"#), "/shapes/0/indices/0/2", "out of range"),
        (with(r#""materials": {"m": {"type": "diffuse", "albedo": [0.5, -0.1, 0.5]}}"#), "/materials/m/albedo", "non-negative"),
        (with(r#""materials": {"m": {"type": "diffuse", "albedo": 1.5}}"#), "/materials/m/albedo", "at most 1"),
        (with(r#""materials": {"m": {"type": "velvet"}}"#), "/materials/m/type", "principled"),
        (with(r#""materials": {"m": {"type": "conductor", "roughness": 1.5}}"#), "/materials/m/roughness", "between 0 and 1"),
        (with(r#""materials": {"m": {"type": "conductor", "roughness": -0.1}}"#), "/materials/m/roughness", "between 0 and 1"),
        (with(r#""materials": {"m": {"type": "conductor", "roughnes": 0.1}}"#), "/materials/m/roughnes", "unknown field"),
        (with(r#""materials": {"m": {"type": "conductor", "specular": 1.2}}"#), "/materials/m/specular", "at most 1"),
        (with(r#""materials": {"m": {"type": "conductor", "specular": 0.9, "metal": "gold"}}"#), "/materials/m/metal", "one Fresnel model"),
        (with(r#""materials": {"m": {"type": "conductor", "metal": "tin"}}"#), "/materials/m/metal", "unknown variant"),
        (with(r#""materials": {"m": {"type": "conductor", "eta": [0.2, 0.4, 1.4]}}"#), "/materials/m", "needs k"),
        (with(r#""materials": {"m": {"type": "conductor", "eta": [0.2, 0, 1.4], "k": 3}}"#), "/materials/m/eta", "positive"),
        (with(r#""materials": {"m": {"type": "conductor", "eta": 0.2, "k": -3}}"#), "/materials/m/k", "non-negative"),
        (with(r#""materials": {"m": {"type": "dielectric", "ior": 0}}"#), "/materials/m/ior", "positive"),
        (with(r#""materials": {"m": {"type": "dielectric", "ior": -1.5}}"#), "/materials/m/ior", "positive"),
        (with(r#""materials": {"m": {"type": "dielectric", "ior": "glass"}}"#), "/materials/m/ior", "invalid type"),
        (with(r#""materials": {"m": {"type": "dielectric", "roughness": 0.1}}"#), "/materials/m/roughness", "unknown field"),
        (with(r#""materials": {"m": {"type": "principled", "metallic": 2}}"#), "/materials/m/metallic", "between 0 and 1"),
        (with(r#""materials": {"m": {"type": "principled", "roughness": 1.01}}"#), "/materials/m/roughness", "between 0 and 1"),
        (with(r#""materials": {"m": {"type": "principled", "base_color": [1, 2, 0]}}"#), "/materials/m/base_color", "at most 1"),
        (with(r#""materials": {"m": {"type": "principled", "base_colour": 1}}"#), "/materials/m/base_colour", "unknown field"),
        (with(r#""materials": {"a/b": {"type": "principled", "metallic": -1}}"#), "/materials/a~1b/metallic", "between 0 and 1"),
        (with(r#""lights": [{"type": "point", "position": [0,0,0], "intensity": "bright"}]"#), "/lights/0/intensity", "colour"),
        (with(r#""lights": [{"type": "environment", "radiance": 1}, {"type": "environment", "radiance": 2}]"#), "/lights/1", "one environment"),
        (r#"{"camera": {"type": "perspective", "from": [0,0,0], "to": [0,0,0], "fov": 40}}"#.to_string(), "/camera/to", "differ"),
        (r#"{"camera": {"type": "perspective", "from": [0,0,1], "to": [0,0,0], "up": [0,0,2], "fov": 40}}"#.to_string(), "/camera/up", "parallel"),
        (r#"{"camera": {"type": "perspective", "from": [0,0,1], "to": [0,0,0], "fov": 180}}"#.to_string(), "/camera/fov", "between"),
        (r#"{"camera": {"type": "orthographic", "from": [0,0,1], "to": [0,0,0], "extent": [2, 1], "resolution": [8, 8]}}"#.to_string(), "/camera/extent", "aspect"),
        (r#"{"camera": {"type": "perspective", "from": [0,0,1], "to": [0,0,0], "fov": 40, "zoom": 2}}"#.to_string(), "/camera/zoom", "unknown field"),
        (r#"{"camera": {"type": "perspective", "from": [0,0,1e999], "to": [0,0,0], "fov": 40}}"#.to_string(), "", "out of range"),
    ];
    for (text, path, needle) in cases {
        let e = err(text);
        assert_eq!(&e.path, path, "for {text}: {e}");
        assert!(
            e.message.contains(needle),
            "for {text}: message {:?} lacks {needle:?}",
            e.message
        );
    }
}

#[test]
fn malformed_json_says_where() {
    let e = err("{\"camera\": ");
    assert_eq!(e.path, "");
    assert!(e.message.contains("EOF"), "{}", e.message);
    let e = err("{\"camera\": {]");
    assert_eq!(e.path, "");
    assert!(e.message.contains("line 1"), "{}", e.message);
}

#[test]
fn transforms_compose_in_order() {
    let v: serde_json::Value = serde_json::json!([{"scale": 2}, {"rotate": {"axis": [0, 0, 1], "angle": 90}}, {"translate": [1, 0, 0]}]);
    let m = transform::parse_transform(&v, "/t").unwrap();
    let p = m.transform_point3(glam::DVec3::new(1.0, 0.0, 0.0));
    assert!(
        (p - glam::DVec3::new(1.0, 2.0, 0.0)).length() < 1e-12,
        "{p:?}"
    );
    // Row-major matrices: the translation is the last column.
    let v: serde_json::Value = serde_json::json!([1, 0, 0, 5, 0, 1, 0, 6, 0, 0, 1, 7, 0, 0, 0, 1]);
    let m = transform::parse_transform(&v, "/t").unwrap();
    assert_eq!(
        m.transform_point3(glam::DVec3::ZERO),
        glam::DVec3::new(5.0, 6.0, 7.0)
    );
}

#[test]
fn triangle_limit_is_enforced() {
    let desc = parse_str(&with(r#""shapes": [{"type": "cube"}]"#)).unwrap();
    let e = build(
        &desc,
        &BuildLimits {
            max_triangles: 11,
            ..Default::default()
        },
    )
    .err()
    .unwrap();
    assert_eq!(e.kind, SceneErrorKind::TooLarge);
    assert!(build(
        &desc,
        &BuildLimits {
            max_triangles: 12,
            ..Default::default()
        }
    )
    .is_ok());
}

#[test]
fn mirrored_quads_keep_their_normal() {
    // A quad mirrored in x: winding flips, but the inverse-transpose normal
    // is still +z, and the built triangles must face it.
    let desc = parse_str(&with(
        r#""shapes": [{"type": "quad", "transform": [{"scale": [-1, 1, 1]}]}]"#,
    ))
    .unwrap();
    let scene = build(&desc, &BuildLimits::default()).unwrap();
    for p in scene.accel.prims() {
        if let crate::render::accel::PrimRef::Tri { p, .. } = p {
            assert!((p[1] - p[0]).cross(p[2] - p[0]).z > 0.0);
        }
    }
}

#[test]
fn materials_build_with_their_defaults() {
    use crate::render::material::{
        Bsdf, Conductor, Dielectric, Fresnel, Mirror, Principled, ALPHA_MIN,
    };
    let desc = parse_str(&with(
        r#""materials": {
            "mirror": {"type": "conductor"},
            "gold": {"type": "conductor", "metal": "gold", "roughness": 0.5, "two_sided": true},
            "ior": {"type": "conductor", "eta": [0.2, 0.4, 1.4], "k": 3, "roughness": 0.01},
            "schlick": {"type": "conductor", "specular": [0.9, 0.6, 0.3], "roughness": 0.2},
            "glass": {"type": "dielectric"},
            "water": {"type": "dielectric", "ior": 1.33},
            "gltf": {"type": "principled"},
            "paint": {"type": "principled", "base_color": [0.8, 0.1, 0.1], "metallic": 0, "roughness": 0}
        }"#,
    ))
    .unwrap();
    let scene = build(&desc, &BuildLimits::default()).unwrap();
    // Materials are stored in name order.
    let m = |name: &str| {
        let i = desc.materials.keys().position(|k| k == name).unwrap();
        scene.materials[i].bsdf
    };
    assert!(
        matches!(m("mirror"), Bsdf::Mirror(Mirror { fresnel: Fresnel::Schlick(f), two_sided: false }) if f == glam::Vec3::ONE)
    );
    assert!(
        matches!(m("gold"), Bsdf::Conductor(Conductor { fresnel: Fresnel::Complex { .. }, alpha, two_sided: true }) if alpha == 0.25)
    );
    assert!(matches!(m("ior"), Bsdf::Conductor(Conductor { alpha, .. }) if alpha == ALPHA_MIN));
    assert!(
        matches!(m("schlick"), Bsdf::Conductor(Conductor { fresnel: Fresnel::Schlick(f), .. }) if f.x == 0.9)
    );
    assert!(matches!(m("glass"), Bsdf::Dielectric(Dielectric { eta }) if eta == 1.5));
    assert!(matches!(m("water"), Bsdf::Dielectric(Dielectric { eta }) if eta == 1.33));
    // glTF's defaults: white, metallic 1, roughness 1.
    assert!(
        matches!(m("gltf"), Bsdf::Principled(Principled { base_color, metallic, alpha, two_sided: false }) if base_color == glam::Vec3::ONE && metallic == 1.0 && alpha == 1.0)
    );
    // Roughness 0 is clamped to a narrow lobe, never a delta.
    assert!(
        matches!(m("paint"), Bsdf::Principled(Principled { alpha, metallic, .. }) if alpha == ALPHA_MIN && metallic == 0.0)
    );
    assert!(!m("paint").is_delta() && m("mirror").is_delta());
}

/// The shortcut for a `type` named first gives what the full parse gives,
/// and leaves every other spelling to it.
#[test]
fn a_leading_type_is_read_as_the_full_parse_reads_it() {
    let cases = [
        (
            r#"{"type": "mesh", "positions": [[0,0,0]], "indices": []}"#,
            Some("mesh"),
        ),
        ("{\n\t\"type\"\r\n :\"sphere\" }", Some("sphere")),
        (r#"{"material": "white", "type": "mesh"}"#, None),
        (r#"{"type": "me\u0073h"}"#, None),
        (r#"{"\u0074ype": "mesh"}"#, None),
        (r#"{"type": 3}"#, None),
        (r#"[{"type": "mesh"}]"#, None),
        ("{}", None),
    ];
    for (text, leading) in cases {
        assert_eq!(leading_type(text), leading, "{text}");
        let full = serde_json::from_str::<serde_json::Value>(text)
            .unwrap()
            .get("type")
            .and_then(|t| t.as_str())
            .map(str::to_owned);
        assert_eq!(shape_type(text), full, "{text}");
    }
}
