//! Rays, shading frames and robust ray spawning.
//!
//! Spawned rays start from a point pushed off the surface along the geometric
//! normal by a few ULPs of its coordinates (Wächter & Binder, "A Fast and
//! Robust Method for Avoiding Self-Intersection", Ray Tracing Gems ch. 6), so
//! no fixed epsilon is needed at any scene scale or distance from the origin.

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

/// Offsets `p` along the geometric normal `ng` (pointing to the side the new
/// ray leaves on) by an amount that scales with the magnitude of `p`'s
/// coordinates: integer ULP steps far from the origin, a tiny absolute step
/// near it.
#[inline]
pub fn offset_ray_origin(p: Vec3, ng: Vec3) -> Vec3 {
    const ORIGIN: f32 = 1.0 / 32.0;
    const FLOAT_SCALE: f32 = 1.0 / 65536.0;
    const INT_SCALE: f32 = 256.0;
    let of_i = (ng * INT_SCALE).to_array().map(|v| v as i32);
    let pa = p.to_array();
    let mut out = [0.0f32; 3];
    for k in 0..3 {
        let bits = pa[k].to_bits() as i32;
        let step = if pa[k] < 0.0 { -of_i[k] } else { of_i[k] };
        let p_i = f32::from_bits(bits.wrapping_add(step) as u32);
        out[k] = if pa[k].abs() < ORIGIN {
            pa[k] + FLOAT_SCALE * ng.to_array()[k]
        } else {
            p_i
        };
    }
    Vec3::from_array(out)
}

/// Offset origin for a ray from `p` (geometric normal `ng`) towards `w`.
#[inline]
pub fn spawn_origin(p: Vec3, ng: Vec3, w: Vec3) -> Vec3 {
    if w.dot(ng) >= 0.0 {
        offset_ray_origin(p, ng)
    } else {
        offset_ray_origin(p, -ng)
    }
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
    fn offset_moves_to_the_normal_side_at_every_scale() {
        for scale in [1e-4f32, 1.0, 1e5, 1e6] {
            let p = Vec3::new(0.7, -0.3, 0.2) * scale;
            let n = Vec3::new(0.0, 0.0, 1.0);
            let q = offset_ray_origin(p, n);
            assert!(q.z > p.z, "scale {scale}: {q:?} vs {p:?}");
            let q = offset_ray_origin(p, -n);
            assert!(q.z < p.z, "scale {scale}");
        }
    }
}
