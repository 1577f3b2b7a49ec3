//! The progressive loop: passes of samples over the whole film, each sized
//! to take about [`PassOptions::pass_seconds`], the observer told after
//! each, until the sample count, the time limit or the observer ends it.

use super::tile::Kernel;
use super::{Film, Observer, Output, PassOptions, Progress, Settings};
use std::time::Instant;

pub(super) fn run(
    kernel: &Kernel,
    settings: &Settings,
    options: &PassOptions,
    observer: &mut dyn Observer,
) -> Output {
    let target = settings.target_spp();
    let mut film = Film::new(kernel.camera.width, kernel.camera.height);
    let start = Instant::now();
    let mut progress = Progress {
        spp_target: target,
        ..Progress::default()
    };
    let (mut rays, mut shadow, mut nan) = (0u64, 0u64, 0u64);
    let mut pass_spp = 1u32;
    let mut cancelled = false;
    loop {
        let remaining = target.map(|t| t - film.spp);
        if remaining == Some(0) {
            break;
        }
        let n = remaining.map_or(pass_spp, |r| pass_spp.min(r));
        let pass_start = Instant::now();
        let s0 = film.spp;
        let totals = kernel.pass(&mut film, s0, n, &*observer);
        rays += totals.rays;
        shadow += totals.shadow_rays;
        nan += totals.nan;
        if totals.cancelled {
            // Chunks finished before the cancel keep their extra samples;
            // the per-chunk counts say so.
            cancelled = true;
            break;
        }
        film.spp += n;
        let elapsed = start.elapsed().as_secs_f64();
        progress.spp = film.spp;
        progress.passes += 1;
        progress.seconds = elapsed;
        progress.paths = film.spp as u64 * film.pixels.len() as u64;
        progress.samples_per_s = progress.paths as f64 / elapsed.max(1e-9);
        progress.rays = rays + shadow;
        progress.shadow_rays = shadow;
        progress.nan_samples = nan;
        observer.on_pass(&progress, &film);
        if observer.cancelled() {
            // A stop is told from an end by what ended the render: the
            // sample count reached (or the time limit spent) is an end,
            // whenever the observer asks to stop.
            let spp_done = target.is_some_and(|t| film.spp >= t);
            let time_done = settings
                .time_limit_s
                .is_some_and(|limit| start.elapsed().as_secs_f64() >= limit);
            cancelled = !(spp_done || time_done);
            break;
        }
        // Size the next pass to take about pass_seconds, growing at most 2×,
        // and never past the time limit.
        let pass_time = pass_start.elapsed().as_secs_f64().max(1e-6);
        let per_spp = pass_time / n as f64;
        let mut next = (options.pass_seconds / per_spp)
            .floor()
            .clamp(1.0, 2.0 * n as f64);
        if let Some(limit) = settings.time_limit_s {
            let left = limit - elapsed;
            if left <= 0.0 || left < 0.5 * per_spp {
                break;
            }
            next = next.min((left / per_spp).floor().max(1.0));
        }
        pass_spp = next as u32;
    }
    Output {
        film,
        progress,
        cancelled,
        lanes: kernel.lanes(),
    }
}
