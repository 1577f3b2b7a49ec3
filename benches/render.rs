//! `cargo bench`: ray casting, BVH build and the path tracer.
//!
//! - rays/s, closest hit and shadow (any hit), on the Cornell box (36
//!   triangles: the flat SIMD list) and on an icosphere of 1 310 720
//!   triangles (obvhs CWBVH), with random rays drawn as in
//!   the Embree anchor (benches/anchors/): origins uniform in the bounding box
//!   [-1, 1]³ scaled 1.2, directions uniform on the sphere, fixed seed;
//! - the BVH build of that icosphere;
//! - samples/s of the whole path tracer on the Cornell box at 256², 7
//!   bounces (max_depth 7, rr_depth 4), independent and Sobol samplers.
//!
//! Scene memory per triangle and film bytes per pixel are printed once.
//! Single-threaded ray figures are on one core; "2t" splits the rays over a
//! rayon pool of two threads.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use glam::Vec3;
use radiant::render::accel::{Accel, Prim};
use radiant::render::geometry::Ray;
use radiant::render::{
    self, Film, NoObserver, PassOptions, SamplerKind, Scene, Settings, Strategy,
};
use radiant::scene::{MeshShape, SceneDesc, ShapeDesc};
use rayon::prelude::*;
use std::collections::HashMap;
use std::time::Duration;

/// SplitMix64: a fixed, dependency-free stream of uniform numbers.
struct Rng(u64);
impl Rng {
    fn next_f64(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^= z >> 31;
        (z >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// Origins uniform in [-1.2, 1.2]³, directions uniform on the unit sphere.
fn random_rays(n: usize, seed: u64) -> Vec<Ray> {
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
fn icosphere(levels: u32) -> (Vec<[f64; 3]>, Vec<[u32; 3]>) {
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

fn mesh_scene(positions: Vec<[f64; 3]>, indices: Vec<[u32; 3]>) -> Scene {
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

fn cornell() -> Scene {
    radiant::scene::load_str(
        radiant::scene::bundled("cornell-box").unwrap(),
        &Default::default(),
    )
    .unwrap()
}

const RAYS: usize = 200_000;

fn rays_bench(c: &mut Criterion, name: &str, scene: &Scene, rays: &[Ray]) {
    let pool2 = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .unwrap();
    let hits = rays
        .iter()
        .filter(|r| scene.accel.intersect(r).is_some())
        .count();
    eprintln!(
        "{name}: {} triangles, hit fraction {:.3}, flat list: {}",
        scene.triangle_count(),
        hits as f64 / rays.len() as f64,
        scene.accel.is_flat()
    );
    let mut g = c.benchmark_group(format!("rays/{name}"));
    // 100 samples of the slow (1M-triangle) case would take a minute alone.
    if !scene.accel.is_flat() {
        g.sample_size(20);
    }
    g.throughput(Throughput::Elements(rays.len() as u64));
    g.bench_function("closest/1t", |b| {
        b.iter(|| {
            rays.iter()
                .filter(|r| scene.accel.intersect(r).is_some())
                .count()
        })
    });
    g.bench_function("shadow/1t", |b| {
        b.iter(|| {
            rays.iter()
                .filter(|r| scene.accel.occluded(r, None))
                .count()
        })
    });
    g.bench_function("closest/2t", |b| {
        b.iter(|| {
            pool2.install(|| {
                rays.par_chunks(4096)
                    .map(|c| {
                        c.iter()
                            .filter(|r| scene.accel.intersect(r).is_some())
                            .count()
                    })
                    .sum::<usize>()
            })
        })
    });
    g.bench_function("shadow/2t", |b| {
        b.iter(|| {
            pool2.install(|| {
                rays.par_chunks(4096)
                    .map(|c| c.iter().filter(|r| scene.accel.occluded(r, None)).count())
                    .sum::<usize>()
            })
        })
    });
    g.finish();
}

fn benches(c: &mut Criterion) {
    let rays = random_rays(RAYS, 20251213);
    // The Cornell box.
    let cbox = cornell();
    rays_bench(c, "cornell-box", &cbox, &rays);

    // The 1.31 M-triangle icosphere.
    let (pos, idx) = icosphere(8);
    let tris = idx.len();
    let prims: Vec<Prim> = idx
        .iter()
        .enumerate()
        .map(|(i, t)| Prim::Tri {
            p: t.map(|k| {
                let p = pos[k as usize];
                Vec3::new(p[0] as f32, p[1] as f32, p[2] as f32)
            }),
            tri: i as u32,
        })
        .collect();
    let mut g = c.benchmark_group("build");
    g.sample_size(10);
    g.throughput(Throughput::Elements(tris as u64));
    g.bench_with_input(BenchmarkId::new("cwbvh", tris), &prims, |b, prims| {
        b.iter_batched(
            || prims.clone(),
            |p| Accel::build(p, vec![], vec![]),
            criterion::BatchSize::LargeInput,
        )
    });
    g.finish();
    let ico = mesh_scene(pos, idx);
    eprintln!(
        "icosphere: {} triangles, scene memory {:.1} MB = {:.1} bytes/triangle (accel {:.1} bytes/triangle)",
        ico.triangle_count(),
        ico.memory_bytes() as f64 / 1e6,
        ico.memory_bytes() as f64 / ico.triangle_count() as f64,
        ico.accel.memory_bytes() as f64 / ico.triangle_count() as f64
    );
    let film = Film::new(256, 256);
    let film_bytes =
        std::mem::size_of_val(&film.pixels[..]) + std::mem::size_of_val(&film.chunk_spp[..]);
    eprintln!(
        "film: {:.2} bytes/pixel (256×256)",
        film_bytes as f64 / (256.0 * 256.0)
    );
    // What one convergence-series point costs: a snapshot and its error.
    let mut film = film;
    for (i, a) in film.pixels.iter_mut().enumerate() {
        a.add(Vec3::splat(i as f32 * 1e-5));
        a.add(Vec3::splat(0.5));
    }
    film.set_spp(2);
    c.bench_function("snapshot+error/256x256", |b| {
        b.iter(|| film.snapshot().error().mse)
    });
    rays_bench(c, "icosphere-1.31M", &ico, &rays);
    drop(ico);

    // The path tracer on the Cornell box, 7 bounces.
    let spp = 4;
    let mut g = c.benchmark_group("path/cornell-box-256-7b");
    g.sample_size(10);
    g.throughput(Throughput::Elements(256 * 256 * spp as u64));
    for sampler in [SamplerKind::Independent, SamplerKind::Sobol] {
        let settings = Settings {
            spp: Some(spp),
            max_depth: 7,
            rr_depth: Some(4),
            strategy: Strategy::Mis,
            sampler,
            seed: 1,
            ..Settings::default()
        };
        g.bench_function(sampler.name(), |b| {
            b.iter(|| {
                render::render(&cbox, &settings, &PassOptions::default(), &mut NoObserver)
                    .progress
                    .paths
            })
        });
    }
    g.finish();
}

criterion_group! {
    name = all;
    config = Criterion::default()
        .warm_up_time(Duration::from_millis(800))
        .measurement_time(Duration::from_secs(3));
    targets = benches
}
criterion_main!(all);
