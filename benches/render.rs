//! `cargo bench`: ray casting, BVH build and the path tracer.
//!
//! - rays/s, closest hit and shadow (any hit), on the Cornell box (36
//!   triangles) and on an icosphere of 1 310 720 triangles, with random
//!   rays: origins uniform in [-1.2, 1.2]³, directions uniform on the
//!   sphere, fixed seed (`benches/rays.rs` measures the same side by side
//!   with Embree);
//! - the BVH build of that icosphere;
//! - samples/s of the whole path tracer on the Cornell box at 256², 7
//!   bounces (max_depth 7, rr_depth 4), independent and Sobol samplers.
//!
//! Scene memory per triangle and film bytes per pixel are printed once.
//! Single-threaded ray figures are on one core; "2t" splits the rays over a
//! rayon pool of two threads.

mod common;

use common::{cornell, icosphere, mesh_scene, random_rays};
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use glam::Vec3;
use radiant::render::accel::{Accel, Prim};
use radiant::render::geometry::Ray;
use radiant::render::{
    self, Film, NoObserver, PassOptions, SamplerKind, Scene, Settings, Strategy,
};
use rayon::prelude::*;
use std::time::Duration;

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
    let st = scene.accel.stats();
    eprintln!(
        "{name}: {} triangles, hit fraction {:.3}, {} nodes, {} packs ({} in the flat list), SAH cost {:.2}",
        scene.triangle_count(),
        hits as f64 / rays.len() as f64,
        st.nodes,
        st.packs,
        st.flat_packs,
        st.sah_cost
    );
    let mut g = c.benchmark_group(format!("rays/{name}"));
    // 100 samples of the slow (1M-triangle) case would take a minute alone.
    if scene.triangle_count() > 10_000 {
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
    g.bench_with_input(BenchmarkId::new("bvh8", tris), &prims, |b, prims| {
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
