//! `cargo bench --bench rays`: rays per second through radiant's BVH, and its
//! build, on the geometry the Embree anchor is measured on — a 1.31 M-triangle
//! icosphere (random rays: origins uniform in [-1.2, 1.2]³, directions
//! uniform on the sphere; camera rays: a 1024² pinhole image from (0, 0, 3))
//! and the Cornell box (random rays). Closest hit and shadow (any hit), one
//! and two threads; best of `--repeat` runs (default 5). Next to each
//! rate, what the query tests per ray (nodes, leaves and packs of eight
//! triangles, counted in an untimed pass): the tree's quality apart from
//! the machine's speed.
//!
//! `-- --levels N` subdivides the icosphere N times (20·4^N triangles;
//! default 8). `-- --dump DIR` also writes the triangles and rays as little-endian f32
//! (`NAME.tris`: 9 per triangle; `NAME.rays`: origin and direction, 6 per
//! ray) for `benches/anchors/embree_rays.py`, which runs Embree 4 on exactly
//! the same input. `-- --only icosphere|cornell-box` builds one scene;
//! `--case NAME`, `--query closest|shadow` and `--threads 1|2` keep the
//! measurements that match. One JSON line per measurement goes to stdout.

mod common;

use common::{camera_rays, cornell, icosphere, random_rays};
use glam::Vec3;
use radiant::render::accel::{Accel, Prim, Visits};
use radiant::render::geometry::Ray;
use rayon::prelude::*;
use std::io::Write;
use std::time::Instant;

fn best_of(repeat: usize, mut f: impl FnMut() -> usize) -> (f64, usize) {
    let mut best = f64::INFINITY;
    let mut out = 0;
    for _ in 0..repeat {
        let t = Instant::now();
        out = f();
        best = best.min(t.elapsed().as_secs_f64());
    }
    (best, out)
}

/// Which measurements run: `--case`, `--query` and `--threads` each keep
/// only the measurements that match (all when absent).
struct Filter {
    case: Option<String>,
    query: Option<String>,
    threads: Option<usize>,
}

impl Filter {
    fn keeps(&self, case: &str, query: &str, threads: usize) -> bool {
        self.case.as_deref().is_none_or(|c| c == case)
            && self.query.as_deref().is_none_or(|q| q == query)
            && self.threads.is_none_or(|t| t == threads)
    }
}

fn measure(
    name: &str,
    accel: &Accel,
    rays: &[Ray],
    repeat: usize,
    pool2: &rayon::ThreadPool,
    filter: &Filter,
) {
    let closest = |rs: &[Ray]| rs.iter().filter(|r| accel.intersect(r).is_some()).count();
    let shadow = |rs: &[Ray]| rs.iter().filter(|r| accel.occluded(r, None)).count();
    type Query<'a> = &'a (dyn Fn(&[Ray]) -> usize + Sync);
    let queries: [(&str, Query); 2] = [("closest", &closest), ("shadow", &shadow)];
    for (query, f) in queries {
        // What the query tests per ray, counted in an untimed pass.
        let mut v = Visits::default();
        for r in rays {
            match query {
                "closest" => _ = accel.intersect_counted(r, &mut v),
                _ => _ = accel.occluded_counted(r, None, &mut v),
            }
        }
        let per_ray = |n: u64| n as f64 / rays.len() as f64;
        let visits = format!(
            "\"nodes_per_ray\": {:.2}, \"leaves_per_ray\": {:.2}, \"packs_per_ray\": {:.2}",
            per_ray(v.nodes),
            per_ray(v.leaves),
            per_ray(v.packs)
        );
        for threads in [1, 2] {
            if !filter.keeps(name, query, threads) {
                continue;
            }
            let (secs, hits) = if threads == 1 {
                best_of(repeat, || f(rays))
            } else {
                best_of(repeat, || {
                    pool2.install(|| rays.par_chunks(4096).map(f).sum::<usize>())
                })
            };
            println!(
                "{{\"renderer\": \"radiant\", \"case\": \"{name}\", \"query\": \"{query}\", \"threads\": {threads}, \"rays\": {}, \"hits\": {hits}, \"seconds\": {secs:.6}, \"mrays_per_s\": {:.3}, {visits}}}",
                rays.len(),
                rays.len() as f64 / secs / 1e6
            );
        }
    }
}

fn dump(dir: &std::path::Path, name: &str, tris: &[[Vec3; 3]], rays: &[Ray]) {
    std::fs::create_dir_all(dir).unwrap();
    let mut f =
        std::io::BufWriter::new(std::fs::File::create(dir.join(format!("{name}.tris"))).unwrap());
    for t in tris {
        for v in t {
            for c in v.to_array() {
                f.write_all(&c.to_le_bytes()).unwrap();
            }
        }
    }
    let mut f =
        std::io::BufWriter::new(std::fs::File::create(dir.join(format!("{name}.rays"))).unwrap());
    for r in rays {
        for c in r.o.to_array().into_iter().chain(r.d.to_array()) {
            f.write_all(&c.to_le_bytes()).unwrap();
        }
    }
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let arg = |flag: &str| {
        args.iter()
            .position(|a| a == flag)
            .and_then(|i| args.get(i + 1))
            .cloned()
    };
    let repeat: usize = arg("--repeat").map_or(5, |s| s.parse().unwrap());
    let dump_dir = arg("--dump").map(std::path::PathBuf::from);
    let only = arg("--only");
    let levels: u32 = arg("--levels").map_or(8, |s| s.parse().unwrap());
    let filter = Filter {
        case: arg("--case"),
        query: arg("--query"),
        threads: arg("--threads").map(|s| s.parse().unwrap()),
    };
    let pool2 = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .unwrap();

    let random = random_rays(1_000_000, 20251213);
    let camera = camera_rays(1024);

    if only.as_deref().is_none_or(|o| o == "icosphere") {
        let (pos, idx) = icosphere(levels);
        let tris: Vec<[Vec3; 3]> = idx
            .iter()
            .map(|t| {
                t.map(|k| {
                    let p = pos[k as usize];
                    Vec3::new(p[0] as f32, p[1] as f32, p[2] as f32)
                })
            })
            .collect();
        let prims = || -> Vec<Prim> {
            tris.iter()
                .enumerate()
                .map(|(i, p)| Prim::Tri {
                    p: *p,
                    tri: i as u32,
                })
                .collect()
        };
        // The build on two threads, as a renderer would run it.
        let mut built = None;
        let (secs, _) = best_of(repeat.min(3), || {
            let p = prims();
            let a = pool2.install(|| Accel::build(p, vec![], vec![]));
            let n = a.len();
            built = Some(a);
            n
        });
        let accel = built.unwrap();

        let st = accel.stats();
        println!(
            "{{\"renderer\": \"radiant\", \"case\": \"icosphere\", \"query\": \"build\", \"threads\": 2, \"triangles\": {}, \"seconds\": {secs:.6}, \"nodes\": {}, \"packs\": {}, \"sah_cost\": {:.3}, \"accel_bytes_per_triangle\": {:.1}}}",
            tris.len(),
            st.nodes,
            st.packs,
            st.sah_cost,
            accel.memory_bytes() as f64 / tris.len() as f64
        );
        if let Some(d) = &dump_dir {
            dump(d, "icosphere-random", &tris, &random);
            dump(d, "icosphere-camera", &tris, &camera);
        }
        measure("icosphere-random", &accel, &random, repeat, &pool2, &filter);
        measure("icosphere-camera", &accel, &camera, repeat, &pool2, &filter);
    }
    if only.as_deref().is_none_or(|o| o == "cornell-box") {
        let scene = cornell();
        let tris: Vec<[Vec3; 3]> = scene
            .accel
            .prims()
            .filter_map(|p| match p {
                radiant::render::accel::PrimRef::Tri { p, .. } => Some(p),
                _ => None,
            })
            .collect();
        if let Some(d) = &dump_dir {
            dump(d, "cornell-box-random", &tris, &random);
        }
        measure(
            "cornell-box-random",
            &scene.accel,
            &random,
            repeat,
            &pool2,
            &filter,
        );
    }
}
