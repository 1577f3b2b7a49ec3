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
    for p in &scene.accel.prims {
        if let crate::render::accel::Prim::Tri { p, .. } = p {
            assert!((p[1] - p[0]).cross(p[2] - p[0]).z > 0.0);
        }
    }
}
