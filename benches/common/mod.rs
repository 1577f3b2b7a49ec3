//! What the benchmarks share: the rays and the geometry they are measured
//! on, made the same way for radiant and for the anchors (Embree) they are
//! compared with (`rays --dump` writes them out for the anchor scripts).
#![allow(dead_code)]

use glam::Vec3;
use radiant::render::geometry::Ray;
use radiant::render::Scene;
use radiant::scene::{MeshShape, SceneDesc, ShapeDesc};
use std::collections::HashMap;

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

/// A unit icosphere subdivided `levels` times: 20·4^levels triangles.
pub fn icosphere(levels: u32) -> (Vec<[f64; 3]>, Vec<[u32; 3]>) {
    let t = (1.0 + 5f64.sqrt()) / 2.0;
    let mut v: Vec<[f64; 3]> = [
        [-1.0, t, 0.0],
        [1.0, t, 0.0],
        [-1.0, -t, 0.0],
        [1.0, -t, 0.0],
        [0.0, -1.0, t],
        [0.0, 1.0, t],
        [0.0, -1.0, -t],
        [0.0, 1.0, -t],
        [t, 0.0, -1.0],
        [t, 0.0, 1.0],
        [-t, 0.0, -1.0],
        [-t, 0.0, 1.0],
    ]
    .into_iter()
    .map(norm)
    .collect();
    let mut f: Vec<[u32; 3]> = vec![
        [0, 11, 5],
        [0, 5, 1],
        [0, 1, 7],
        [0, 7, 10],
        [0, 10, 11],
        [1, 5, 9],
        [5, 11, 4],
        [11, 10, 2],
        [10, 7, 6],
        [7, 1, 8],
        [3, 9, 4],
        [3, 4, 2],
        [3, 2, 6],
        [3, 6, 8],
        [3, 8, 9],
        [4, 9, 5],
        [2, 4, 11],
        [6, 2, 10],
        [8, 6, 7],
        [9, 8, 1],
    ];
    for _ in 0..levels {
        let mut mid: HashMap<(u32, u32), u32> = HashMap::new();
        let mut next = Vec::with_capacity(f.len() * 4);
        let mut m = |a: u32, b: u32, v: &mut Vec<[f64; 3]>| {
            *mid.entry((a.min(b), a.max(b))).or_insert_with(|| {
                let (p, q) = (v[a as usize], v[b as usize]);
                v.push(norm([p[0] + q[0], p[1] + q[1], p[2] + q[2]]));
                (v.len() - 1) as u32
            })
        };
        for [a, b, c] in f {
            let ab = m(a, b, &mut v);
            let bc = m(b, c, &mut v);
            let ca = m(c, a, &mut v);
            next.extend([[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]);
        }
        f = next;
    }
    (v, f)
}

fn norm(p: [f64; 3]) -> [f64; 3] {
    let l = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
    [p[0] / l, p[1] / l, p[2] / l]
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
