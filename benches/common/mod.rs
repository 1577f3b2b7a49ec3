//! What the benchmarks share: the rays and the geometry they are measured
//! on, made the same way for radiant and for the anchors (Embree) they are
//! compared with (`rays --dump` writes them out for the anchor scripts).
#![allow(dead_code)]

use glam::Vec3;
use radiant::render::geometry::Ray;
use radiant::render::Scene;
use radiant::scene::{MeshShape, SceneDesc, ShapeDesc};

#[path = "../../tests/it/common/meshes.rs"]
mod meshes;
pub use meshes::icosphere;

/// SplitMix64: a fixed, dependency-free stream of uniform numbers.
pub struct Rng(pub u64);
impl Rng {
    pub fn next_f64(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^= z >> 31;
        (z >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// Origins uniform in [-1.2, 1.2]³, directions uniform on the unit sphere.
pub fn random_rays(n: usize, seed: u64) -> Vec<Ray> {
    let mut rng = Rng(seed);
    (0..n)
        .map(|_| {
            let mut u = [0.0f64; 5];
            u.iter_mut().for_each(|x| *x = rng.next_f64());
            let o = Vec3::new(
                (-1.2 + 2.4 * u[0]) as f32,
                (-1.2 + 2.4 * u[1]) as f32,
                (-1.2 + 2.4 * u[2]) as f32,
            );
            let z = 1.0 - 2.0 * u[3];
            let phi = 2.0 * std::f64::consts::PI * u[4];
            let r = (1.0 - z * z).max(0.0).sqrt();
            let d = Vec3::new((r * phi.cos()) as f32, (r * phi.sin()) as f32, z as f32);
            Ray::new(o, d)
        })
        .collect()
}

pub fn mesh_scene(positions: Vec<[f64; 3]>, indices: Vec<[u32; 3]>) -> Scene {
    let camera = serde_json::from_value(serde_json::json!({
        "type": "perspective", "from": [0, 0, 3], "to": [0, 0, 0], "fov": 40, "resolution": [64, 64]
    }))
    .unwrap();
    let mut materials = std::collections::BTreeMap::new();
    materials.insert(
        "grey".to_string(),
        serde_json::from_value(serde_json::json!({"type": "diffuse", "albedo": 0.5})).unwrap(),
    );
    let desc = SceneDesc {
        camera,
        materials,
        shapes: vec![ShapeDesc::Mesh(MeshShape {
            material: Some("grey".into()),
            emission: None,
            positions,
            indices,
            normals: None,
            transform: None,
        })],
        lights: vec![],
    };
    radiant::scene::build(&desc, &Default::default()).unwrap()
}

pub fn cornell() -> Scene {
    radiant::scene::load_str(
        radiant::scene::bundled("cornell-box").unwrap(),
        &Default::default(),
    )
    .unwrap()
}

/// Rays of a pinhole camera at (0, 0, 3) looking at the origin, vertical
/// field of view 40°, one through the centre of each pixel of an n×n image:
/// coherent primary rays.
pub fn camera_rays(n: u32) -> Vec<Ray> {
    let o = Vec3::new(0.0, 0.0, 3.0);
    let tan = (20f32).to_radians().tan();
    let mut out = Vec::with_capacity((n * n) as usize);
    for y in 0..n {
        for x in 0..n {
            let u = (2.0 * (x as f32 + 0.5) / n as f32 - 1.0) * tan;
            let v = (1.0 - 2.0 * (y as f32 + 0.5) / n as f32) * tan;
            out.push(Ray::new(o, Vec3::new(u, v, -1.0).normalize()));
        }
    }
    out
}
