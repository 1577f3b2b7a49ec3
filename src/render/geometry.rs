//! Rays, shading frames and robust ray spawning.
//!
//! Every surface point carries a conservative bound on the floating-point
//! error of its computation (pbrt-v4's approach, Pharr et al. ch. 6.8). A
//! spawned ray starts from the point pushed along the geometric normal just
//! past that bound and rounded away from the surface, so it can never start
//! on the wrong side. The bound scales with the coordinates that produced the
//! point, so the offset is right at every scene scale and distance from the
//! origin — no fixed epsilon, no fixed "near the origin" threshold.

use glam::Vec3;

/// A ray `o + t·d` for `t` in `(0, t_max)`. `d` need not be normalized.
#[derive(Clone, Copy, Debug)]
pub struct Ray {
    pub o: Vec3,
    pub d: Vec3,
    pub t_max: f32,
}

impl Ray {
    pub fn new(o: Vec3, d: Vec3) -> Self {
        Ray {
            o,
            d,
            t_max: f32::INFINITY,
        }
    }
    pub fn at(&self, t: f32) -> Vec3 {
        self.o + self.d * t
    }
}

/// An orthonormal frame around a normal `n` (Duff et al. 2017, branchless).
#[derive(Clone, Copy, Debug)]
pub struct Frame {
    pub s: Vec3,
    pub t: Vec3,
    pub n: Vec3,
}

impl Frame {
    pub fn new(n: Vec3) -> Self {
        let sign = 1.0f32.copysign(n.z);
        let a = -1.0 / (sign + n.z);
        let b = n.x * n.y * a;
        let s = Vec3::new(1.0 + sign * n.x * n.x * a, sign * b, -sign * n.x);
        let t = Vec3::new(b, sign + n.y * n.y * a, -n.y);
        Frame { s, t, n }
    }
    pub fn to_world(&self, v: Vec3) -> Vec3 {
        self.s * v.x + self.t * v.y + self.n * v.z
    }
    pub fn to_local(&self, v: Vec3) -> Vec3 {
        Vec3::new(v.dot(self.s), v.dot(self.t), v.dot(self.n))
    }
}

/// γ(n) = n·u/(1 − n·u), u = 2⁻²⁴: the bound on the relative error of n
/// chained f32 operations (Higham).
#[inline]
pub const fn gamma(n: i32) -> f32 {
    let u = f32::EPSILON * 0.5;
    (n as f32 * u) / (1.0 - n as f32 * u)
}

/// The next float above `v` (towards +∞).
#[inline]
pub fn next_up(v: f32) -> f32 {
    if v.is_infinite() && v > 0.0 {
        return v;
    }
    let v = if v == -0.0 { 0.0 } else { v };
    let bits = v.to_bits();
    f32::from_bits(if v >= 0.0 { bits + 1 } else { bits - 1 })
}

/// The next float below `v` (towards −∞).
#[inline]
pub fn next_down(v: f32) -> f32 {
    -next_up(-v)
}

/// Spawn origin for a ray from `p` (absolute error bound `p_err` per
/// component, geometric normal `n`) leaving towards `w`. Always inlined: it
/// runs twice per bounce, and out of line its arguments go through memory.
#[inline(always)]
pub fn spawn_origin(p: Vec3, p_err: Vec3, n: Vec3, w: Vec3) -> Vec3 {
    let d = n.abs().dot(p_err);
    let mut offset = n * d;
    if w.dot(n) < 0.0 {
        offset = -offset;
    }
    let po = p + offset;
    // Round away from p, so the offset survives the addition's rounding.
    let round = |q: f32, o: f32| {
        if o > 0.0 {
            next_up(q)
        } else if o < 0.0 {
            next_down(q)
        } else {
            q
        }
    };
    Vec3::new(
        round(po.x, offset.x),
        round(po.y, offset.y),
        round(po.z, offset.z),
    )
}

/// Error bound of b0·p0 + b1·p1 + b2·p2 (a point from barycentrics).
#[inline]
pub fn barycentric_error(p: &[Vec3; 3], b0: f32, b1: f32, b2: f32) -> Vec3 {
    ((p[0] * b0).abs() + (p[1] * b1).abs() + (p[2] * b2).abs()) * gamma(7)
}

/// Error bound of an affine transform of `local` (pbrt's transform error).
#[inline]
pub fn affine_error(m: &glam::Affine3A, local: Vec3) -> Vec3 {
    let a = m.matrix3;
    let t: Vec3 = m.translation.into();
    let (c0, c1, c2): (Vec3, Vec3, Vec3) = (a.x_axis.into(), a.y_axis.into(), a.z_axis.into());
    ((c0 * local.x).abs() + (c1 * local.y).abs() + (c2 * local.z).abs() + t.abs()) * gamma(3)
}

/// Maximum component.
#[inline]
pub fn max_comp(v: Vec3) -> f32 {
    v.x.max(v.y).max(v.z)
}

/// Rec. 709 luminance of a linear RGB value.
#[inline]
pub fn luminance(c: Vec3) -> f32 {
    0.2126 * c.x + 0.7152 * c.y + 0.0722 * c.z
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frame_is_orthonormal() {
        for n in [
            Vec3::Z,
            -Vec3::Z,
            Vec3::X,
            Vec3::new(0.3, -0.5, 0.8).normalize(),
        ] {
            let f = Frame::new(n);
            assert!((f.s.length() - 1.0).abs() < 1e-6);
            assert!((f.t.length() - 1.0).abs() < 1e-6);
            assert!(f.s.dot(f.t).abs() < 1e-6 && f.s.dot(n).abs() < 1e-6);
            let v = Vec3::new(0.2, 0.4, 0.7);
            assert!((f.to_local(f.to_world(v)) - v).length() < 1e-6);
        }
    }

    #[test]
    fn spawn_moves_to_the_side_of_w_at_every_scale() {
        for scale in [1e-4f32, 1.0, 1e5, 1e6] {
            let p = Vec3::new(0.7, -0.3, 0.2) * scale;
            let err = p.abs() * gamma(7);
            let n = Vec3::new(0.0, 0.0, 1.0);
            let q = spawn_origin(p, err, n, n);
            assert!(q.z > p.z + err.z, "scale {scale}: {q:?} vs {p:?}");
            let q = spawn_origin(p, err, n, -n);
            assert!(q.z < p.z - err.z, "scale {scale}");
            // The offset is a few ulps of the point, not a fixed distance.
            assert!(
                (q.z - p.z).abs() < 1e-5 * scale,
                "scale {scale}: {}",
                q.z - p.z
            );
        }
    }

    #[test]
    fn next_float() {
        assert!(next_up(1.0) > 1.0 && next_down(1.0) < 1.0);
        assert!(next_up(0.0) > 0.0 && next_down(0.0) < 0.0);
        assert!(next_up(-1.0) > -1.0);
    }
}
