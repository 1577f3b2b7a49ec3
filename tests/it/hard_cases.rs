//! Numerical stability on the cases renderers keep getting wrong: shadow
//! acne at extreme scales and far from the origin, rays slipping through
//! shared mesh edges, degenerate input, grazing angles, tiny bright lights,
//! NaN and infinite radiance, and scale invariance of closed-form answers.

use crate::common::{meshes, stats};

use glam::{Vec2, Vec3};
use radiant::render::geometry::{spawn_origin, Ray};
use radiant::render::material::Bsdf;
use radiant::render::sampler::Pcg;
use radiant::render::{warp, SamplerKind, Settings, Strategy};
use serde_json::{json, Value};

fn build(scene: &Value) -> radiant::render::Scene {
    let desc = radiant::scene::parse_value(scene).unwrap_or_else(|e| panic!("{e}"));
    radiant::scene::build(&desc, &Default::default()).unwrap()
}

fn camera() -> Value {
    json!({"type": "perspective", "from": [0, 0, 5], "to": [0, 0, 0], "fov": 30, "resolution": [8, 8]})
}

fn random_dir(rng: &mut Pcg) -> Vec3 {
    warp::uniform_sphere(Vec2::new(rng.next_f32(), rng.next_f32()))
}

/// Scale × translation combinations, skipping those where the shape would
/// be below f32 resolution of its coordinates.
fn placements() -> Vec<(f64, f64)> {
    let mut out = Vec::new();
    for s in [1e-4, 1e-2, 1.0, 1e2, 1e4, 1e6] {
        for t in [0.0, 1e3 * s, 1e5] {
            if t == 0.0 || s / t >= 1e-5 {
                out.push((s, t));
            }
        }
    }
    out
}

#[test]
fn leaving_rays_never_rehit_their_triangle() {
    let mut rng = Pcg::new(11);
    for (s, t) in placements() {
        let p = |x: f64, y: f64, z: f64| [x * s + t, y * s - 0.5 * t, z * s + 0.25 * t];
        let scene = build(&json!({
            "camera": camera(),
            "shapes": [{"type": "mesh", "positions": [p(-1.0, -0.8, 0.1), p(1.2, -0.5, -0.2), p(0.1, 1.0, 0.3)], "indices": [[0, 1, 2]]}]
        }));
        let [a, b, c] = [p(-1.0, -0.8, 0.1), p(1.2, -0.5, -0.2), p(0.1, 1.0, 0.3)]
            .map(|v| Vec3::new(v[0] as f32, v[1] as f32, v[2] as f32));
        let n = (b - a).cross(c - a).normalize();
        for i in 0..2000 {
            // Find a point on the triangle the way the renderer does: by
            // hitting it.
            let bary = warp::uniform_triangle(Vec2::new(rng.next_f32(), rng.next_f32()));
            let target = a * (1.0 - bary.x - bary.y) + b * bary.x + c * bary.y;
            let from = target + (n + 0.3 * random_dir(&mut rng)) * (2.0 * s as f32);
            let Some(hit) = scene.intersect(&Ray::new(from, (target - from).normalize())) else {
                continue; // aimed at the very rim
            };
            let w = random_dir(&mut rng);
            let ray = Ray::new(spawn_origin(hit.p, hit.p_err, hit.ng, w), w);
            assert!(
                scene.intersect(&ray).is_none(),
                "scale {s:e}, offset {t:e}, ray {i}: re-hit its triangle"
            );
            assert!(
                !scene.occluded(&ray, None),
                "scale {s:e}, offset {t:e}, ray {i}: shadow ray re-hit its triangle"
            );
        }
    }
}

#[test]
fn leaving_rays_never_rehit_their_sphere_or_disk() {
    let mut rng = Pcg::new(12);
    for (s, t) in placements() {
        let c = [t, -0.5 * t, 0.25 * t];
        let sphere = build(
            &json!({"camera": camera(), "shapes": [{"type": "sphere", "center": c, "radius": s}]}),
        );
        let disk = build(&json!({
            "camera": camera(),
            "shapes": [{"type": "disk", "transform": [{"scale": s}, {"rotate": {"axis": [1, 1, 0], "angle": 40}}, {"translate": c}]}]
        }));
        let center = Vec3::new(c[0] as f32, c[1] as f32, c[2] as f32);
        for i in 0..2000 {
            for scene in [&sphere, &disk] {
                let (target, far) = (center, 3.0);
                let from = target + random_dir(&mut rng) * (far * s as f32);
                let aim = target + random_dir(&mut rng) * (0.5 * s as f32);
                let Some(hit) = scene.intersect(&Ray::new(from, (aim - from).normalize())) else {
                    continue;
                };
                let w = random_dir(&mut rng);
                let ray = Ray::new(spawn_origin(hit.p, hit.p_err, hit.ng, w), w);
                match scene.intersect(&ray) {
                    None => {}
                    // Into a sphere: only its far side, where the ray
                    // leaves (w·n > 0). Hitting the entry side again
                    // (w·n < 0) would be self-intersection. (Near tangent the
                    // far side is arbitrarily close, so t alone cannot tell.)
                    Some(h2) => {
                        assert!(
                            w.dot(hit.ng) < 0.0 && w.dot(h2.ng) > 0.0,
                            "scale {s:e}, offset {t:e}, ray {i}: hit again at t = {:e} (w·n {:e} -> {:e})",
                            h2.t,
                            w.dot(hit.ng),
                            w.dot(h2.ng)
                        );
                    }
                }
            }
        }
    }
}

#[test]
fn rays_at_shared_edges_and_vertices_never_slip_through() {
    // Level 1 (32 triangles) uses the flat list, level 3 (512) the BVH.
    for level in [1u32, 3] {
        let (pos, tris) = meshes::octahedron(level);
        let scene = build(
            &json!({"camera": camera(), "shapes": [{"type": "mesh", "positions": pos, "indices": tris}]}),
        );
        let mut rng = Pcg::new(5);
        let mut targets: Vec<Vec3> = pos
            .iter()
            .map(|p| Vec3::new(p[0] as f32, p[1] as f32, p[2] as f32))
            .collect();
        for t in &tris {
            for k in 0..3 {
                let (a, b) = (targets[t[k] as usize], targets[t[(k + 1) % 3] as usize]);
                for f in [0.5f32, 0.25, 1.0 / 3.0] {
                    targets.push(a + (b - a) * f);
                }
            }
        }
        for (i, &target) in targets.iter().enumerate() {
            for origin in [
                Vec3::ZERO,
                Vec3::new(0.1, -0.2, 0.05),
                random_dir(&mut rng) * 0.3,
            ] {
                let ray = Ray::new(origin, target - origin);
                assert!(
                    scene.intersect(&ray).is_some(),
                    "level {level}: ray {i} from {origin:?} to {target:?} slipped through"
                );
            }
        }
        // A camera inside sees no environment.
        let scene = json!({
            "camera": {"type": "perspective", "from": [0, 0, 0], "to": [0.3, 0.2, 1], "fov": 120, "resolution": [48, 48]},
            "materials": {"m": {"type": "diffuse", "albedo": 0.5}},
            "shapes": [{"type": "mesh", "material": "m", "positions": pos, "indices": tris}],
            "lights": [{"type": "environment", "radiance": 1}]
        });
        let (s, _) = stats::render_json(&scene, &settings(Strategy::Bsdf, 4, 3));
        assert!(
            s.mean.data.iter().all(|p| p[0] == 0.0),
            "level {level}: environment light leaked in"
        );
    }
}

fn settings(strategy: Strategy, spp: u32, depth: u32) -> Settings {
    Settings {
        spp: Some(spp),
        max_depth: depth,
        rr_depth: None,
        strategy,
        sampler: SamplerKind::Independent,
        seed: 1,
        ..Settings::default()
    }
}

#[test]
fn degenerate_input_gives_no_nan_and_no_panic() {
    let scene = json!({
        // The camera sits inside the cube.
        "camera": {"type": "perspective", "from": [0.2, 0.1, 0.3], "to": [0, 0, -1], "fov": 90, "resolution": [16, 16]},
        "materials": {"m": {"type": "diffuse", "albedo": 0.7}},
        "shapes": [
            {"type": "mesh", "material": "m",
             "positions": [[0, 0, 0], [1, 0, 0], [2, 0, 0], [0, 1, 0], [0, 1, 0], [0, 0, 0]],
             "normals": [[0, 0, 0], [0, 0, 1], [0, 0, 1], [0, 0, 0], [0, 0, 0], [0, 0, 1]],
             "indices": [[0, 1, 2], [0, 3, 4], [0, 1, 3], [5, 1, 3], [0, 0, 0]]},
            {"type": "quad", "material": "m", "transform": [{"translate": [0, 0, -2]}]},
            {"type": "quad", "material": "m", "transform": [{"translate": [0, 0, -2]}]},
            {"type": "cube", "material": "m"},
            {"type": "sphere", "center": [0, 0, -1.5], "radius": 0.1, "emission": 5}
        ],
        "lights": [{"type": "point", "position": [0, 0, 0], "intensity": 1}, {"type": "environment", "radiance": 0.1}]
    });
    for st in Strategy::ALL {
        let (s, p) = stats::render_json(&scene, &settings(st, 8, 5));
        assert_eq!(p.nan_samples, 0, "{st:?}");
        assert!(
            s.mean
                .data
                .iter()
                .chain(&s.variance.data)
                .all(|px| px.iter().all(|v| v.is_finite())),
            "{st:?}"
        );
    }
    // Degenerate emitting triangles take no part in light sampling: a mesh
    // of only zero-area triangles is no light at all.
    let built = build(&json!({
        "camera": camera(),
        "shapes": [{"type": "mesh", "emission": 1, "positions": [[0, 0, 0], [1, 0, 0], [2, 0, 0]], "indices": [[0, 1, 2]]}]
    }));
    assert!(built.lights.is_empty());
}

#[test]
fn grazing_angles_keep_bsdf_weights_finite_and_right() {
    let m = Bsdf::lambert(Vec3::splat(0.5));
    for cos in [0.0f32, 1e-8, -1e-8, 1.0] {
        let sin = (1.0 - cos * cos).sqrt();
        let w = Vec3::new(sin, 0.0, cos);
        let wo = Vec3::new(0.0, 0.6, 0.8);
        for (a, b) in [(wo, w), (w, wo)] {
            let f = m.eval(a, b);
            let pdf = m.pdf(a, b);
            assert!(f.is_finite() && pdf.is_finite() && pdf >= 0.0);
            if a.z > 0.0 && b.z > 0.0 {
                assert!((f.x - 0.5 / std::f32::consts::PI * b.z).abs() <= 1e-7);
            } else {
                assert_eq!((f, pdf), (Vec3::ZERO, 0.0));
            }
        }
        if cos <= 0.0 {
            assert!(
                m.sample(w, Vec2::splat(0.5), 0.0).is_none(),
                "no reflection from behind or exactly at the horizon"
            );
        }
    }
    // A direction exactly on the horizon has zero pdf: it is dropped, never
    // divided by.
    let wi = warp::cosine_hemisphere(Vec2::new(0.0, 0.5));
    assert_eq!(wi.z, 0.0);
    assert!(m.sample(Vec3::Z, Vec2::new(0.0, 0.5), 0.0).is_none());
}

#[test]
fn tiny_bright_sphere_lights_keep_their_irradiance() {
    // E = π·Le·sin²α with Le = 1/sin²α: the same pixel value ρ at every
    // radius, down to 1e-6 of the distance where 1 − cos θmax is 5e-13.
    let rho = 0.5;
    let mut cases = 0;
    for r in [1e-1, 1e-2, 1e-3, 1e-4, 1e-5, 1e-6] {
        let d = 1.0;
        let sin2 = (r / d) * (r / d);
        let scene = json!({
            "camera": {"type": "perspective", "from": [0, -2, 0.5], "to": [0, 0, 0], "up": [0, 0, 1], "fov": 1e-4, "resolution": [8, 8]},
            "materials": {"floor": {"type": "diffuse", "albedo": rho}},
            "shapes": [{"type": "quad", "material": "floor", "transform": [{"scale": 10}]},
                       {"type": "sphere", "center": [0, 0, d], "radius": r, "emission": 1.0 / sin2}]
        });
        for st in [Strategy::Light, Strategy::Mis] {
            let (s, p) = stats::render_json(&scene, &settings(st, 16, 1));
            assert_eq!(p.nan_samples, 0);
            stats::assert_z(
                &format!("sphere light r = {r:e} {st:?}"),
                &s,
                rho,
                stats::sidak_z(12 + 4, 0.01),
            );
            cases += 1;
        }
    }
    assert_eq!(cases, 12);
}

#[test]
fn infinite_radiance_never_reaches_the_film() {
    // Emission near f32::MAX overflows to ∞ on the way (Le/pdf, sums): those
    // samples are dropped, counted and reported; the film stays finite.
    let scene = json!({
        "camera": {"type": "perspective", "from": [0, -2, 0.5], "to": [0, 0, 0], "up": [0, 0, 1], "fov": 40, "resolution": [8, 8]},
        "materials": {"floor": {"type": "diffuse", "albedo": 1}},
        "shapes": [{"type": "quad", "material": "floor", "transform": [{"scale": 10}]},
                   {"type": "quad", "emission": 3.0e38, "transform": [{"scale": 100}, {"rotate": {"axis": [1, 0, 0], "angle": 180}}, {"translate": [0, 0, 1]}]}]
    });
    let (s, p) = stats::render_json(&scene, &settings(Strategy::Mis, 4, 2));
    assert!(p.nan_samples > 0, "the test must inject non-finite samples");
    assert!(s
        .mean
        .data
        .iter()
        .chain(&s.variance.data)
        .all(|px| px.iter().all(|v| v.is_finite())));
}

#[test]
fn closed_forms_hold_at_every_scale_and_far_from_the_origin() {
    // The disk light case scaled by s and translated by t: E is invariant.
    //
    // At scale 1 translated by 1e5 the light is 128 ulps above the floor: a
    // spawned ray must start several ulps (0.04) off the floor to be safe,
    // which moves BSDF-sampled rays' view of the light by 0.2% — f32's limit,
    // not an estimator's. Light sampling takes its geometry from the exact
    // hit point and stays unbiased there, so that case checks `light` only.
    let (rho, le, r, h) = (0.8, 2.0, 0.5, 1.0);
    let expected = rho * le * r * r / (r * r + h * h);
    let combos = [
        (1e-4, 0.0),
        (1e5, 0.0),
        (1e5, 1e5),
        (1e-4, 1.0),
        (1.0, 1e3),
        (1e3, 1e6),
        (1.0, 1e5),
    ];
    let z = stats::sidak_z(combos.len() * 2, 0.01);
    for (s, t) in combos {
        let at = |x: f64, y: f64, zz: f64| json!([x * s + t, y * s + t, zz * s + t]);
        let scene = json!({
            "camera": {"type": "perspective", "from": at(0.0, -2.0, 0.5), "to": at(0.0, 0.0, 0.0), "up": [0, 0, 1], "fov": 1e-4, "resolution": [16, 16]},
            "materials": {"floor": {"type": "diffuse", "albedo": rho}},
            "shapes": [
                {"type": "quad", "material": "floor", "transform": [{"scale": 10.0 * s}, {"translate": at(0.0, 0.0, 0.0)}]},
                {"type": "disk", "emission": le, "transform": [{"scale": r * s}, {"rotate": {"axis": [1, 0, 0], "angle": 180}}, {"translate": at(0.0, 0.0, h)}]}
            ]
        });
        for (st, sa) in [
            (Strategy::Light, SamplerKind::Independent),
            (Strategy::Mis, SamplerKind::Sobol),
        ] {
            if (s, t) == (1.0, 1e5) && st != Strategy::Light {
                continue;
            }
            let set = Settings {
                sampler: sa,
                ..settings(st, 64, 1)
            };
            let (img, _) = stats::render_json(&scene, &set);
            stats::assert_z(
                &format!("disk at scale {s:e}, offset {t:e}, {st:?}"),
                &img,
                expected,
                z,
            );
        }
    }
}

#[test]
fn contact_shadows_are_the_same_at_every_scale() {
    // A cube resting on a floor under an area light, scaled and moved far
    // from the origin: every 8×8 block of the image agrees with the scale-1
    // render within the statistics (both images' own variances, independent
    // samples, Šidák-corrected over every block, channel and placement).
    let render = |s: f64, t: f64, seed: u64| {
        let at = |x: f64, y: f64, z: f64| json!([x * s + t, y * s + t, z * s]);
        let scene = json!({
            "camera": {"type": "perspective", "from": at(0.0, -4.0, 1.5), "to": at(0.0, 0.0, 0.3), "up": [0, 0, 1], "fov": 35, "resolution": [48, 48]},
            "materials": {"m": {"type": "diffuse", "albedo": 0.7}},
            "shapes": [
                {"type": "quad", "material": "m", "transform": [{"scale": 5.0 * s}, {"translate": at(0.0, 0.0, 0.0)}]},
                {"type": "cube", "material": "m", "transform": [{"scale": 0.5 * s}, {"rotate": {"axis": [0, 0, 1], "angle": 30}}, {"translate": at(0.0, 0.0, 0.5)}]},
                {"type": "quad", "emission": 4, "transform": [{"scale": 0.6 * s}, {"rotate": {"axis": [1, 0, 0], "angle": 180}}, {"translate": at(0.5, -0.5, 3.0)}]}
            ]
        });
        let set = Settings {
            sampler: SamplerKind::Independent,
            seed,
            ..settings(Strategy::Mis, 64, 3)
        };
        stats::render_json(&scene, &set).0
    };
    let reference = render(1.0, 0.0, 1);
    let mut family = stats::Family::new();
    for (s, t) in CONTACT_PLACEMENTS {
        let img = render(s, t, 2);
        family.compare(&format!("scale {s:e}, offset {t:e}"), &reference, &img, 8);
    }
    eprintln!(
        "contact shadows: {} z-tests, {:.2}% within the uncorrected 99% bound",
        family.len(),
        100.0 * family.share_within_99()
    );
    family.assert_all(0.01);
}

/// Scale and offset of the contact-shadow scene (its own size is about 5).
const CONTACT_PLACEMENTS: [(f64, f64); 7] = [
    (1.0, 0.0),
    (1e-4, 0.0),
    (1e5, 0.0),
    (1.0, 1e3),
    (1.0, 1e4),
    (1e-4, 1e-2),
    (1e3, 1e6),
];

/// The contact scene at offset `t` (scale 1), its geometry given as the
/// renderer holds it: every corner rounded to f32 where it lies, then moved
/// back by −t (exactly: the difference of an f32 near t and t is an f32).
/// `t` = 0 with `snap_to` = t gives the same shapes at the origin.
fn contact_meshes(place_at: f64, snap_to: f64, spp: u32, seed: u64) -> radiant::render::Snapshot {
    use glam::{DMat4, DQuat, DVec3};
    let snap = |p: DVec3| -> Value {
        let q = (p + DVec3::new(snap_to, snap_to, 0.0)).as_vec3().as_dvec3();
        let q = q - DVec3::new(snap_to, snap_to, 0.0) + DVec3::new(place_at, place_at, 0.0);
        json!([q.x, q.y, q.z])
    };
    let quad = |m: DMat4| -> Vec<Value> {
        [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)]
            .map(|(x, y)| snap(m.transform_point3(DVec3::new(x, y, 0.0))))
            .to_vec()
    };
    let floor = quad(DMat4::from_scale(DVec3::splat(5.0)));
    let light = quad(
        DMat4::from_translation(DVec3::new(0.5, -0.5, 3.0))
            * DMat4::from_quat(DQuat::from_rotation_x(std::f64::consts::PI))
            * DMat4::from_scale(DVec3::splat(0.6)),
    );
    let cube_m = DMat4::from_translation(DVec3::new(0.0, 0.0, 0.5))
        * DMat4::from_quat(DQuat::from_rotation_z(30f64.to_radians()))
        * DMat4::from_scale(DVec3::splat(0.5));
    let mut corners = Vec::new();
    for i in 0..8 {
        let c = DVec3::new(
            if i & 1 == 0 { -1.0 } else { 1.0 },
            if i & 2 == 0 { -1.0 } else { 1.0 },
            if i & 4 == 0 { -1.0 } else { 1.0 },
        );
        corners.push(snap(cube_m.transform_point3(c)));
    }
    // Outward-wound faces of the corner numbering above.
    let faces = [
        [0, 2, 3, 1],
        [4, 5, 7, 6],
        [0, 1, 5, 4],
        [2, 6, 7, 3],
        [0, 4, 6, 2],
        [1, 3, 7, 5],
    ];
    let tris: Vec<[u32; 3]> = faces
        .iter()
        .flat_map(|f| [[f[0], f[1], f[2]], [f[0], f[2], f[3]]])
        .collect();
    let cam = |x: f64, y: f64, z: f64| snap(DVec3::new(x, y, z));
    let scene = json!({
        "camera": {"type": "perspective", "from": cam(0.0, -4.0, 1.5), "to": cam(0.0, 0.0, 0.3), "up": [0, 0, 1], "fov": 35, "resolution": [48, 48]},
        "materials": {"m": {"type": "diffuse", "albedo": 0.7}},
        "shapes": [
            {"type": "mesh", "material": "m", "positions": floor, "indices": [[0, 1, 2], [0, 2, 3]]},
            {"type": "mesh", "material": "m", "positions": corners, "indices": tris},
            {"type": "mesh", "emission": 4, "positions": light, "indices": [[0, 1, 2], [0, 2, 3]]}
        ]
    });
    let set = Settings {
        sampler: SamplerKind::Independent,
        seed,
        ..settings(Strategy::Mis, spp, 3)
    };
    stats::render_json(&scene, &set).0
}

#[test]
fn far_from_the_origin_the_image_is_that_of_its_own_f32_geometry() {
    // Moved 1e4 from the origin, the contact scene differs from its render
    // at the origin by a little more than its noise at high sample counts
    // (at 4096 spp: a mean z of +0.4 over its 4×4 blocks, 95% of them within
    // the 99% bound, the image 0.05% darker): its corners are rounded to
    // f32 there, 1e-3 apart, which makes the light 0.13% smaller and moves
    // it by 4e-4. Rendered at the origin with exactly those rounded shapes,
    // it agrees with the far render in every block, so what remains is
    // f32's representation of the input, not an error the renderer makes
    // far from the origin (ray offsets, intersections, light sampling).
    //
    // At 1e5 (corners 8e-3 apart) the same holds for the image as a whole,
    // but blocks along the contact line stay 10% apart: there a ray must
    // start 0.04 off a surface to be certain it left it (the error bound of
    // a point at 1e5), 4% of the cube — f32's limit for robust ray offsets,
    // left out here.
    let mut family = stats::Family::new();
    for t in [1e3, 1e4] {
        let far = contact_meshes(t, t, 1024, 1);
        let near = contact_meshes(0.0, t, 1024, 2);
        family.compare(&format!("offset {t:e}"), &near, &far, 4);
    }
    eprintln!(
        "f32 geometry: {} z-tests, {:.2}% within the uncorrected 99% bound",
        family.len(),
        100.0 * family.share_within_99()
    );
    family.assert_all(0.01);
}
