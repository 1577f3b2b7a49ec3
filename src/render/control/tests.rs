//! The closed forms against quadrature of their defining integral,
//! ∫ cos⁺θ_x cos θ_y / d² dA over the emitter, to 1e-5 relative; and the
//! setting parsed by name, with the others that share its parser.

use super::{sphere, triangle};
use glam::DVec3;
use std::f64::consts::PI;

/// The degree-5, seven-point rule on a triangle (barycentric points and
/// weights summing to one).
const RULE: [(f64, f64, f64); 7] = {
    const A1: f64 = 0.059_715_871_789_770;
    const B1: f64 = 0.470_142_064_105_115;
    const W1: f64 = 0.132_394_152_788_506;
    const A2: f64 = 0.797_426_985_353_087;
    const B2: f64 = 0.101_286_507_323_456;
    const W2: f64 = 0.125_939_180_544_827;
    [
        (1.0 / 3.0, 1.0 / 3.0, 0.225),
        (A1, B1, W1),
        (B1, A1, W1),
        (B1, B1, W1),
        (A2, B2, W2),
        (B2, A2, W2),
        (B2, B2, W2),
    ]
};

/// The integrand at emitter point `y` with emitter normal `ny`, seen from
/// `p` with normal `n`, over the part of the emitter already clipped to
/// p's upper hemisphere.
fn integrand(p: DVec3, n: DVec3, y: DVec3, ny: DVec3) -> f64 {
    let d = y - p;
    let dist2 = d.length_squared();
    let dist = dist2.sqrt();
    let cos_x = (n.dot(d) / dist).max(0.0);
    let cos_y = (-ny.dot(d) / dist).max(0.0);
    cos_x * cos_y / dist2
}

fn rule(t: &[DVec3; 3], f: &impl Fn(DVec3) -> f64) -> f64 {
    let area = 0.5 * (t[1] - t[0]).cross(t[2] - t[0]).length();
    area * RULE
        .iter()
        .map(|&(a, b, w)| w * f(t[0] * a + t[1] * b + t[2] * (1.0 - a - b)))
        .sum::<f64>()
}

/// Adaptive quadrature: a triangle is split into four until the rule on
/// the children agrees with the rule on the parent.
fn adaptive(t: &[DVec3; 3], f: &impl Fn(DVec3) -> f64, whole: f64, tol: f64, depth: u32) -> f64 {
    let m = [
        (t[0] + t[1]) * 0.5,
        (t[1] + t[2]) * 0.5,
        (t[2] + t[0]) * 0.5,
    ];
    let kids = [
        [t[0], m[0], m[2]],
        [m[0], t[1], m[1]],
        [m[2], m[1], t[2]],
        [m[0], m[1], m[2]],
    ];
    let parts: Vec<f64> = kids.iter().map(|k| rule(k, f)).collect();
    let sum: f64 = parts.iter().sum();
    if (sum - whole).abs() <= tol || depth >= 12 {
        return sum;
    }
    kids.iter()
        .zip(&parts)
        .map(|(k, &w)| adaptive(k, f, w, tol / 4.0, depth + 1))
        .sum()
}

/// The projected solid angle by quadrature over the emitter's area: the
/// triangle is first cut by the plane of p's horizon (in the emitter's own
/// plane, not in directions as the closed form does) and the kept polygon
/// fanned into triangles.
fn quadrature(p: DVec3, n: DVec3, tri: &[DVec3; 3]) -> f64 {
    let ny = (tri[1] - tri[0]).cross(tri[2] - tri[0]).normalize();
    let above = |y: DVec3| n.dot(y - p);
    let mut kept = Vec::new();
    for i in 0..3 {
        let (a, b) = (tri[i], tri[(i + 1) % 3]);
        if above(a) >= 0.0 {
            kept.push(a);
        }
        if (above(a) >= 0.0) != (above(b) >= 0.0) {
            kept.push(a + (b - a) * (above(a) / (above(a) - above(b))));
        }
    }
    let f = |y: DVec3| integrand(p, n, y, ny);
    (1..kept.len().saturating_sub(1))
        .map(|i| {
            let t = [kept[0], kept[i], kept[i + 1]];
            let whole = rule(&t, &f);
            adaptive(&t, &f, whole, 1e-12 * whole.abs().max(1e-300), 0)
        })
        .sum()
}

fn close(label: &str, got: f64, want: f64) {
    let rel = (got - want).abs() / want.abs().max(1e-300);
    assert!(
        rel <= 1e-5,
        "{label}: closed form {got:e}, quadrature {want:e} (relative error {rel:e})"
    );
}

fn v(x: f64, y: f64, z: f64) -> DVec3 {
    DVec3::new(x, y, z)
}

/// A triangle in the plane z = h facing down (towards the origin).
fn ceiling(h: f64) -> [DVec3; 3] {
    [v(-0.4, -0.3, h), v(0.1, 0.5, h), v(0.6, -0.2, h)]
}

#[test]
fn a_triangle_in_front() {
    let t = ceiling(1.0);
    for (p, n) in [
        (v(0.0, 0.0, 0.0), DVec3::Z),
        (v(0.3, -0.2, 0.4), DVec3::Z),
        (v(-1.0, 2.0, -0.5), v(0.3, -0.4, 1.0).normalize()),
    ] {
        let got = triangle(p, n, &t);
        assert!(got > 0.0);
        close(&format!("p {p}, n {n}"), got, quadrature(p, n, &t));
    }
}

#[test]
fn a_triangle_seen_at_grazing_angles() {
    let t = ceiling(1.0);
    // From far to the side, the light 2° above the point's horizon...
    let p = v(-20.0, 0.0, 1.0 - 20.0 * 2f64.to_radians().tan());
    close(
        "low light",
        triangle(p, DVec3::Z, &t),
        quadrature(p, DVec3::Z, &t),
    );
    // ...and the light seen nearly edge-on, 1° off its own plane.
    let p = v(-20.0, 0.1, 1.0 - 20.0 * 1f64.to_radians().tan());
    let n = v(1.0, 0.0, 0.2).normalize();
    close("edge-on light", triangle(p, n, &t), quadrature(p, n, &t));
}

#[test]
fn a_triangle_straddling_the_horizon_is_clipped() {
    let t = ceiling(1.0);
    // Normals tilted so that the horizon plane cuts the triangle: one
    // vertex below it, then two.
    for n in [
        v(-1.0, 0.0, 0.2).normalize(),
        v(1.0, 0.3, 0.1).normalize(),
        v(0.0, 1.0, 0.05).normalize(),
    ] {
        let p = v(0.0, 0.0, 0.0);
        let below = t.iter().filter(|&&y| n.dot(y - p) < 0.0).count();
        assert!(below == 1 || below == 2, "n {n} cuts the triangle");
        let got = triangle(p, n, &t);
        close(&format!("n {n}"), got, quadrature(p, n, &t));
        assert!(
            got > 0.0,
            "n {n}: part of the triangle is above the horizon"
        );
    }
    // Wholly below the horizon: nothing.
    assert_eq!(triangle(v(0.0, 0.0, 0.0), -DVec3::Z, &t), 0.0);
}

#[test]
fn on_the_lights_plane_or_behind_it_there_is_no_light() {
    let t = ceiling(1.0);
    assert_eq!(triangle(v(3.0, 0.0, 1.0), -DVec3::X, &t), 0.0);
    assert_eq!(triangle(v(0.1, 0.0, 1.0), DVec3::Z, &t), 0.0);
    assert_eq!(triangle(v(0.0, 0.0, 2.0), -DVec3::Z, &t), 0.0);
    assert_eq!(triangle(v(5.0, 1.0, 1.5), -DVec3::Z, &t), 0.0);
}

/// The classical closed form for a rectangle: the point below the centre of
/// a 2a × 2b rectangle at height h sees four corner rectangles, each with
/// form factor (1/2π)[x/√(1+x²) atan(y/√(1+x²)) + y/√(1+y²) atan(x/√(1+y²))]
/// for x = a/h, y = b/h, and Ω⊥ = π · the form factor.
#[test]
fn a_quad_of_two_triangles_matches_the_rectangle_formula() {
    let (a, b, h) = (0.7, 0.3, 1.3);
    let c = [v(-a, -b, h), v(a, -b, h), v(a, b, h), v(-a, b, h)];
    // Wound to face down, like an emitting quad facing the floor.
    let tris = [[c[0], c[2], c[1]], [c[0], c[3], c[2]]];
    let got: f64 = tris
        .iter()
        .map(|t| triangle(DVec3::ZERO, DVec3::Z, t))
        .sum();
    let (x, y) = (a / h, b / h);
    let ff = (x / (1.0 + x * x).sqrt() * (y / (1.0 + x * x).sqrt()).atan()
        + y / (1.0 + y * y).sqrt() * (x / (1.0 + y * y).sqrt()).atan())
        / (2.0 * PI);
    close("rectangle", got, 4.0 * PI * ff);
}

#[test]
fn tiny_and_far_lights_keep_their_precision() {
    // A light 1e-4 across seen from 10 away, and the whole scene 1e5 from
    // the origin: Lambert's formula cancels terms ~1e-5 to leave ~1e-10.
    for offset in [DVec3::ZERO, v(1e5, -3e4, 2e4)] {
        let t = [v(0.0, 0.0, 10.0), v(1e-4, 0.0, 10.0), v(0.0, 1e-4, 10.0)].map(|y| y + offset);
        let t = [t[0], t[2], t[1]]; // facing down
        let p = v(0.3, -0.2, 0.0) + offset;
        close(
            &format!("tiny light at {offset}"),
            triangle(p, DVec3::Z, &t),
            quadrature(p, DVec3::Z, &t),
        );
    }
}

/// The sphere's form against quadrature over the cone it subtends, in the
/// cone's own polar coordinates, by composite Simpson in both.
#[test]
fn a_sphere_above_the_horizon() {
    let (c, r) = (v(0.4, -0.3, 2.0), 0.5);
    for n in [DVec3::Z, v(0.2, 0.1, 1.0).normalize()] {
        let p = DVec3::ZERO;
        let got = sphere(p, n, c, r).expect("wholly above the horizon");
        let axis = (c - p).normalize();
        let sin_a = r / (c - p).length();
        let alpha = sin_a.asin();
        let (t1, t2) = if axis.x.abs() < 0.9 {
            let t1 = axis.cross(DVec3::X).normalize();
            (t1, axis.cross(t1))
        } else {
            let t1 = axis.cross(DVec3::Y).normalize();
            (t1, axis.cross(t1))
        };
        let m = 400;
        let simpson = |k: usize| match k {
            0 => 1.0,
            k if k == m => 1.0,
            k if k % 2 == 1 => 4.0,
            _ => 2.0,
        };
        let mut sum = 0.0;
        for i in 0..=m {
            let th = alpha * i as f64 / m as f64;
            for j in 0..=m {
                let ph = 2.0 * PI * j as f64 / m as f64;
                let w = axis * th.cos() + (t1 * ph.cos() + t2 * ph.sin()) * th.sin();
                sum += simpson(i) * simpson(j) * n.dot(w).max(0.0) * th.sin();
            }
        }
        let want = sum * (alpha / m as f64 / 3.0) * (2.0 * PI / m as f64 / 3.0);
        close(&format!("sphere, n {n}"), got, want);
    }
    // Across the horizon there is no closed form here; below it, nothing.
    assert_eq!(sphere(DVec3::ZERO, DVec3::X, c, r), None);
    assert_eq!(sphere(DVec3::ZERO, -DVec3::Z, c, r), Some(0.0));
}

#[test]
fn settings_parse_by_name_and_a_wrong_name_lists_them() {
    use crate::render::{ControlVariate, SamplerKind, Strategy};
    assert_eq!(
        "direct".parse::<ControlVariate>(),
        Ok(ControlVariate::Direct)
    );
    assert_eq!("mis".parse::<Strategy>(), Ok(Strategy::Mis));
    assert_eq!(
        "cv".parse::<ControlVariate>().unwrap_err(),
        "unknown control variate \"cv\" (expected none or direct)"
    );
    assert_eq!(
        "magic".parse::<Strategy>().unwrap_err(),
        "unknown strategy \"magic\" (expected uniform, cosine, bsdf, light or mis)"
    );
    assert_eq!(
        "x".parse::<SamplerKind>().unwrap_err(),
        "unknown sampler \"x\" (expected independent, stratified, halton, hammersley or sobol)"
    );
}
