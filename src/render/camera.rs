//! Cameras: pinhole perspective and orthographic, with a box pixel filter
//! (each sample uniform over its pixel, as the reference renders use).

use super::geometry::Ray;
use glam::{Vec2, Vec3};

#[derive(Clone, Debug)]
pub enum Projection {
    /// `tan_half`: tangent of half the vertical field of view.
    Perspective { tan_half: f32 },
    /// Width and height of the view in world units.
    Orthographic { extent: Vec2 },
}

#[derive(Clone, Debug)]
pub struct Camera {
    pub origin: Vec3,
    /// Unit forward, right and up vectors.
    pub forward: Vec3,
    pub right: Vec3,
    pub up: Vec3,
    pub projection: Projection,
    pub width: u32,
    pub height: u32,
}

impl Camera {
    /// A camera at `from` looking at `to`. The caller has checked that the
    /// view direction is nonzero and not parallel to `up`.
    pub fn look_at(
        from: Vec3,
        to: Vec3,
        up: Vec3,
        projection: Projection,
        width: u32,
        height: u32,
    ) -> Self {
        let forward = (to - from).normalize();
        let right = forward.cross(up).normalize();
        let up = right.cross(forward);
        Camera {
            origin: from,
            forward,
            right,
            up,
            projection,
            width,
            height,
        }
    }

    /// The ray through film position `film` (pixels, origin top-left).
    #[inline]
    pub fn ray(&self, film: Vec2) -> Ray {
        let (w, h) = (self.width as f32, self.height as f32);
        // Normalized device coordinates in [-1, 1], y up.
        let nx = 2.0 * film.x / w - 1.0;
        let ny = 1.0 - 2.0 * film.y / h;
        match self.projection {
            Projection::Perspective { tan_half } => {
                let aspect = w / h;
                let d = self.forward
                    + self.right * (nx * tan_half * aspect)
                    + self.up * (ny * tan_half);
                Ray::new(self.origin, d.normalize())
            }
            Projection::Orthographic { extent } => {
                let o = self.origin
                    + self.right * (0.5 * nx * extent.x)
                    + self.up * (0.5 * ny * extent.y);
                Ray::new(o, self.forward)
            }
        }
    }

    /// The camera with another film resolution, keeping the vertical field
    /// of view (orthographic: keeping the height of the view).
    pub fn with_resolution(&self, width: u32, height: u32) -> Camera {
        let mut c = self.clone();
        if let Projection::Orthographic { extent } = &mut c.projection {
            extent.x = extent.y * width as f32 / height as f32;
        }
        c.width = width;
        c.height = height;
        c
    }
}
