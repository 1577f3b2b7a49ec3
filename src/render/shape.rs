//! The exact shapes: triangles (every quad, cube and mesh becomes these),
//! spheres and disks. Each intersects a ray and can be sampled by area.

use super::geometry::Ray;
use glam::{Affine3A, Vec2, Vec3};

/// Per-ray constants of the watertight ray/triangle test (Woop, Benthin and
/// Wald, "Watertight Ray/Triangle Intersection", JCGT 2013): the ray is
/// sheared so that it points down +z, and edges are tested in 2D with the
/// same arithmetic for the two triangles that share them, so no ray slips
/// through a shared edge or vertex.
#[derive(Clone, Copy, Debug)]
pub struct TriRay {
    pub(crate) o: Vec3,
    /// The axes that become x, y and z of the sheared space.
    pub(crate) k: [usize; 3],
    /// Shear (x, y) and scale (z) constants.
    pub(crate) s: Vec3,
}

impl TriRay {
    #[inline]
    pub fn new(ray: &Ray) -> Self {
        // The axis of the largest |d| (the last of tied axes), picked
        // without branches: a random direction's would miss a third of
        // the time.
        let a = ray.d.abs();
        let x_over_y = a.x > a.y;
        let x_wins = x_over_y && a.x > a.z;
        let y_wins = !x_over_y && a.y > a.z;
        let kz = (!x_wins as usize) * (2 - y_wins as usize);
        let d = ray.d.to_array();
        let dz = d[kz];
        // x and y follow z cyclically, swapped where d points down z (the
        // winding is kept).
        let (next, after) = ([1, 2, 0][kz], [2, 0, 1][kz]);
        let neg = dz < 0.0;
        let (kx, ky) = (
            if neg { after } else { next },
            if neg { next } else { after },
        );
        TriRay {
            o: ray.o,
            k: [kx, ky, kz],
            s: Vec3::new(d[kx] / dz, d[ky] / dz, 1.0 / dz),
        }
    }

    /// A vertex relative to the origin, sheared: (x, y). Each coordinate is
    /// one fused multiply-add, in every test of a triangle (`TriPack::test`
    /// and the packet loop's compute the same), so a vertex shared by two
    /// triangles lands on the same point for both.
    #[inline(always)]
    pub(crate) fn shear(&self, a: Vec3) -> (f32, f32) {
        let [kx, ky, kz] = self.k;
        (
            (-self.s.x).mul_add(a[kz], a[kx]),
            (-self.s.y).mul_add(a[kz], a[ky]),
        )
    }

    /// Returns (t, b1, b2) for a hit with 0 < t < t_max, barycentrics of p1
    /// and p2.
    #[inline(always)]
    pub fn intersect(&self, p: &[Vec3; 3], t_max: f32) -> Option<(f32, f32, f32)> {
        let kz = self.k[2];
        let a = p[0] - self.o;
        let b = p[1] - self.o;
        let c = p[2] - self.o;
        let (ax, ay) = self.shear(a);
        let (bx, by) = self.shear(b);
        let (cx, cy) = self.shear(c);
        let mut u = cx * by - cy * bx;
        let mut v = ax * cy - ay * cx;
        let mut w = bx * ay - by * ax;
        if u == 0.0 || v == 0.0 || w == 0.0 {
            // Exactly on an edge in f32: decide in f64, as the paper does.
            let (ax, ay, bx, by, cx, cy) = (
                ax as f64, ay as f64, bx as f64, by as f64, cx as f64, cy as f64,
            );
            u = (cx * by - cy * bx) as f32;
            v = (ax * cy - ay * cx) as f32;
            w = (bx * ay - by * ax) as f32;
        }
        if (u < 0.0 || v < 0.0 || w < 0.0) && (u > 0.0 || v > 0.0 || w > 0.0) {
            return None;
        }
        let det = u + v + w;
        if det == 0.0 {
            return None;
        }
        let (az, bz, cz) = (self.s.z * a[kz], self.s.z * b[kz], self.s.z * c[kz]);
        // t = t_scaled / det, compared as t·|det| (no division for a miss).
        let t_scaled = u * az + v * bz + w * cz;
        let dt_det = delta_t_det(
            ax.abs().max(bx.abs()).max(cx.abs()),
            ay.abs().max(by.abs()).max(cy.abs()),
            az.abs().max(bz.abs()).max(cz.abs()),
            u.abs().max(v.abs()).max(w.abs()),
        );
        let t_det = if det < 0.0 { -t_scaled } else { t_scaled };
        if !(t_det > dt_det && t_det < t_max * det.abs()) {
            return None;
        }
        Some((t_scaled / det, v / det, w / det))
    }
}

/// pbrt-v4's conservative bound on the error of a watertight triangle
/// test's t, from the largest sheared coordinates and edge functions: a hit
/// closer than it may be the surface the ray left (Pharr et al. 6.8.7).
/// Returned times |det| (the sum of the edge functions), as the tests
/// compare t·|det|: a ray that misses costs no division.
#[inline(always)]
pub fn delta_t_det<T>(max_x: T, max_y: T, max_z: T, max_e: T) -> T
where
    T: Copy + std::ops::Add<Output = T> + std::ops::Mul<Output = T> + From<f32>,
{
    use super::geometry::gamma;
    let g = |n: i32| T::from(gamma(n));
    let delta_z = g(3) * max_z;
    let delta_x = g(5) * (max_x + max_z);
    let delta_y = g(5) * (max_y + max_z);
    let delta_e = T::from(2.0) * (g(2) * max_x * max_y + delta_y * max_x + delta_x * max_y);
    T::from(3.0) * (g(3) * max_e * max_z + delta_e * max_z + delta_z * max_e)
}

/// A sphere; `flip` makes its inside the front.
#[derive(Clone, Copy, Debug)]
pub struct Sphere {
    pub center: Vec3,
    pub radius: f32,
    pub flip: bool,
}

impl Sphere {
    /// The nearest hit with 0 < t < t_max.
    #[inline]
    pub fn intersect(&self, ray: &Ray) -> Option<f32> {
        // Numerically careful form (Haines et al., "Precision Improvements
        // for Ray/Sphere Intersection", Ray Tracing Gems ch. 7).
        let f = ray.o - self.center;
        let a = ray.d.length_squared();
        let bh = f.dot(ray.d);
        let r2 = self.radius * self.radius;
        let l = f - (bh / a) * ray.d;
        let disc = a * (r2 - l.length_squared());
        if disc < 0.0 {
            return None;
        }
        let c = f.length_squared() - r2;
        let q = -(bh + disc.sqrt().copysign(bh));
        let (mut t0, mut t1) = (c / q, q / a);
        if t0 > t1 {
            std::mem::swap(&mut t0, &mut t1);
        }
        if t0 > 0.0 && t0 < ray.t_max {
            Some(t0)
        } else if t1 > 0.0 && t1 < ray.t_max {
            Some(t1)
        } else {
            None
        }
    }

    /// Outward normal (before flipping) at a point near the surface, and the
    /// point projected back onto the surface.
    #[inline]
    pub fn surface(&self, p: Vec3) -> (Vec3, Vec3) {
        let n = (p - self.center).normalize_or(Vec3::Z);
        (self.center + n * self.radius, n)
    }

    pub fn area(&self) -> f32 {
        4.0 * std::f32::consts::PI * self.radius * self.radius
    }
}

/// The unit disk in z = 0 under an affine transform (an ellipse in general).
#[derive(Clone, Copy, Debug)]
pub struct Disk {
    pub to_world: Affine3A,
    pub to_local: Affine3A,
    /// World-space normal (inverse transpose of +z), unit length.
    pub n: Vec3,
    pub area: f32,
}

impl Disk {
    pub fn new(to_world: Affine3A) -> Self {
        let to_local = to_world.inverse();
        let m = to_world.matrix3;
        let n = (to_local.matrix3.transpose() * glam::Vec3A::Z).normalize();
        let area = std::f32::consts::PI * m.x_axis.cross(m.y_axis).length();
        Disk {
            to_world,
            to_local,
            n: n.into(),
            area,
        }
    }

    #[inline]
    pub fn intersect(&self, ray: &Ray) -> Option<f32> {
        // Relative to the centre first: far from the origin, M⁻¹·o would
        // cancel two large numbers; o − c is exact for a nearby ray.
        let o = self
            .to_local
            .transform_vector3(ray.o - Vec3::from(self.to_world.translation));
        let d = self.to_local.transform_vector3(ray.d);
        if d.z == 0.0 {
            return None;
        }
        let t = -o.z / d.z;
        if !(t > 0.0 && t < ray.t_max) {
            return None;
        }
        let x = o.x + t * d.x;
        let y = o.y + t * d.y;
        (x * x + y * y <= 1.0).then_some(t)
    }

    /// A point on the disk from a point of the unit disk.
    #[inline]
    pub fn point(&self, uv: Vec2) -> Vec3 {
        self.to_world.transform_point3(Vec3::new(uv.x, uv.y, 0.0))
    }

    /// The hit point recomputed on the disk's plane, and its local point
    /// (z = 0).
    #[inline]
    pub fn project(&self, p: Vec3) -> (Vec3, Vec3) {
        let l = self
            .to_local
            .transform_vector3(p - Vec3::from(self.to_world.translation));
        let local = Vec3::new(l.x, l.y, 0.0);
        (self.to_world.transform_point3(local), local)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn watertight_at_shared_edges_and_vertices() {
        // The unit square as a fan of four triangles around its centre: rays
        // aimed exactly at the centre (a vertex all four share) and at
        // points of the shared edges from it to the corners must hit one of
        // them. (A ray aimed at the square's outer boundary may graze past
        // it by a rounding: no other triangle is there to catch it.)
        let c = Vec3::new(0.5, 0.5, 0.0);
        let p = [
            Vec3::new(0.0, 0.0, 0.0),
            Vec3::new(1.0, 0.0, 0.0),
            Vec3::new(1.0, 1.0, 0.0),
            Vec3::new(0.0, 1.0, 0.0),
        ];
        let fan: Vec<[Vec3; 3]> = (0..4).map(|i| [c, p[i], p[(i + 1) % 4]]).collect();
        let mut rng = crate::render::sampler::Pcg::new(3);
        for i in 0..20_000 {
            let target = if i < 100 {
                c
            } else {
                let s = rng.next_f32() * 0.99;
                c + s * (p[i % 4] - c)
            };
            let o = Vec3::new(rng.next_f32() * 4.0 - 2.0, rng.next_f32() * 4.0 - 2.0, 3.0);
            let ray = Ray::new(o, target - o);
            let tr = TriRay::new(&ray);
            let hit = fan.iter().any(|t| tr.intersect(t, f32::INFINITY).is_some());
            assert!(hit, "ray through {target:?} from {o:?} slipped through");
        }
    }

    /// The shear's z is the axis of the largest |d|, the last of tied
    /// axes (as the nested ifs it replaced chose), and (x, y, z) keep their
    /// cyclic order where d points up z and are swapped where it points
    /// down: ties, zeros and signs, every case.
    #[test]
    fn the_shear_takes_the_largest_axis_and_keeps_the_winding() {
        let values = [0.0f32, -0.0, 0.5, -0.5, 1.0, -1.0, 2.0];
        for x in values {
            for y in values {
                for z in values {
                    let a = Vec3::new(x, y, z).abs();
                    let kz = match () {
                        _ if a.x > a.y && a.x > a.z => 0,
                        _ if a.x > a.y => 2,
                        _ if a.y > a.z => 1,
                        _ => 2,
                    };
                    let ray = Ray {
                        o: Vec3::ZERO,
                        d: Vec3::new(x, y, z),
                        t_max: f32::INFINITY,
                    };
                    let k = TriRay::new(&ray).k;
                    let cyclic = [(kz + 1) % 3, (kz + 2) % 3, kz];
                    let want = if [x, y, z][kz] < 0.0 {
                        [cyclic[1], cyclic[0], kz]
                    } else {
                        cyclic
                    };
                    assert_eq!(k, want, "d ({x}, {y}, {z})");
                }
            }
        }
    }

    #[test]
    fn triangle_barycentrics() {
        let p = [Vec3::ZERO, Vec3::X, Vec3::Y];
        let ray = Ray::new(Vec3::new(0.25, 0.5, 1.0), -Vec3::Z);
        let (t, b1, b2) = TriRay::new(&ray).intersect(&p, f32::INFINITY).unwrap();
        assert!((t - 1.0).abs() < 1e-6 && (b1 - 0.25).abs() < 1e-6 && (b2 - 0.5).abs() < 1e-6);
        // Behind the origin and beyond t_max are misses.
        assert!(
            TriRay::new(&Ray::new(Vec3::new(0.25, 0.25, -1.0), -Vec3::Z))
                .intersect(&p, 10.0)
                .is_none()
        );
        assert!(TriRay::new(&ray).intersect(&p, 0.5).is_none());
    }

    #[test]
    fn sphere_hits_inside_and_outside() {
        let s = Sphere {
            center: Vec3::new(1.0, 2.0, 3.0),
            radius: 0.5,
            flip: false,
        };
        let t = s
            .intersect(&Ray::new(Vec3::new(1.0, 2.0, 10.0), -Vec3::Z))
            .unwrap();
        assert!((t - 6.5).abs() < 1e-5);
        let t = s.intersect(&Ray::new(s.center, Vec3::X)).unwrap();
        assert!((t - 0.5).abs() < 1e-6);
        assert!(s
            .intersect(&Ray::new(Vec3::new(1.0, 2.0, 10.0), Vec3::Z))
            .is_none());
    }

    #[test]
    fn disk_area_and_hits() {
        let m = Affine3A::from_scale_rotation_translation(
            Vec3::new(2.0, 3.0, 1.0),
            glam::Quat::IDENTITY,
            Vec3::new(0.0, 0.0, 1.0),
        );
        let d = Disk::new(m);
        assert!((d.area - 6.0 * std::f32::consts::PI).abs() < 1e-4);
        assert!((d.n - Vec3::Z).length() < 1e-6);
        assert!(d
            .intersect(&Ray::new(Vec3::new(1.9, 0.0, 5.0), -Vec3::Z))
            .is_some());
        assert!(d
            .intersect(&Ray::new(Vec3::new(2.1, 0.0, 5.0), -Vec3::Z))
            .is_none());
    }
}
