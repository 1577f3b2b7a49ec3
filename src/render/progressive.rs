//! The progressive loop: passes of samples over the film, the observer told
//! after each, until the sample count, the time limit, the target error or
//! the observer ends it.
//!
//! Without a target error, passes are sized to take about
//! [`PassOptions::pass_seconds`]; where they fall does not change the image
//! (every sample is a function of seed, pixel, index and dimension).
//!
//! With a `target_error` the render is checked against it at *checkpoints*
//! whose sample counts are planned from the film alone — the estimated
//! relMSE and its measured decay with spp — never from timing, so the image a
//! target-error render stops at is the same at any thread count. Between
//! checkpoints, passes are still sized by time for live frames.
//!
//! With `adaptive`, after [`ADAPTIVE_BASE`] samples of every pixel each
//! checkpoint allocates the next pass chunk by chunk (a chunk's
//! [`CHUNK`](super::CHUNK) pixels share a count): chunk `c` with relative
//! variance per sample `S_c` (see [`Film::chunk_rel_variance`]) and `m_c`
//! pixels is given the count `n_c = λ·√(S_c / m_c)`, which minimizes
//! Σ S_c / n_c — the image's relMSE — for its cost, λ chosen so that the
//! image reaches the target. `S_c` is floored at [`ADAPTIVE_FLOOR`] of the
//! mean chunk's, so a chunk whose samples happen to agree is not starved:
//! deciding on a tile-level variance (128 pixels × 3 channels) with a floor
//! keeps the bias of stopping on a noisy estimate small, and the tests
//! measure it against a reference. Each chunk continues its own sample
//! indices, so a QMC sampler's points stay the first of each pixel's
//! sequence. A QMC render's estimate comes from two randomizations (see
//! [`Film::diff`]); its allocation plans on the chunks' iid variances scaled
//! to that estimate ([`allocation_variance`]). Until every pixel has the
//! base count an adaptive render is checked like a uniform one.

use super::tile::{Kernel, PassTotals};
use super::{Film, Observer, Output, PassOptions, Progress, Settings};
use std::time::Instant;

/// Samples of every pixel before adaptive allocation starts: below the
/// first uniform checkpoint, so that a target a uniform render meets there
/// is met with fewer samples (a chunk's variance comes from 128 pixels ×
/// 3 channels × 3 degrees of freedom even at 4). A target far off takes
/// the same samples to 16 spp either way, since a chunk's count at most
/// doubles per pass.
pub const ADAPTIVE_BASE: u32 = 4;

/// A chunk's relative variance is taken as at least this fraction of the
/// mean chunk's when allocating.
pub const ADAPTIVE_FLOOR: f64 = 1.0 / 32.0;

/// The first checkpoint of a target-error render, in spp.
const FIRST_CHECK: u32 = 8;

/// A checkpoint moves the next one at least this fraction of the samples
/// on (so the last steps are not single samples).
const MIN_STEP: f64 = 1.0 / 16.0;

/// The estimated relMSE at the checkpoints so far.
#[derive(Default)]
struct Convergence {
    /// (spp on average, seconds, estimated relMSE).
    points: Vec<(f64, f64, f64)>,
}

impl Convergence {
    /// The measured decay exponent of relMSE ∝ x^(−a) over the last two
    /// checkpoints, by spp (`by_time` false) or by seconds; 1 (Monte Carlo's
    /// rate) until there are two.
    fn rate(&self, by_time: bool) -> f64 {
        let [.., (s1, t1, e1), (s2, t2, e2)] = self.points[..] else {
            return 1.0;
        };
        let (x1, x2) = if by_time { (t1, t2) } else { (s1, s2) };
        let a = (e1 / e2).ln() / (x2 / x1).ln();
        if a.is_finite() {
            a.clamp(0.5, 3.0)
        } else {
            1.0
        }
    }
}

pub(super) fn run(
    kernel: &Kernel,
    settings: &Settings,
    options: &PassOptions,
    observer: &mut dyn Observer,
) -> Output {
    let cap = settings.target_spp();
    let goal = settings.target_error.map(|e| e * e);
    let adaptive = settings.adaptive && goal.is_some();
    let mut film = kernel.film();
    let pixels = film.pixels.len() as f64;
    let start = Instant::now();
    let mut progress = Progress {
        spp_target: cap,
        target_error: settings.target_error,
        target_met: goal.map(|_| false),
        ..Progress::default()
    };
    let mut conv = Convergence::default();
    let (mut rays, mut shadow, mut nan) = (0u64, 0u64, 0u64);
    let mut pass_spp = 1u32;
    let mut cancelled = false;
    // The spp of the next checkpoint (uniform passes), or None for none.
    // Adaptive renders check uniformly too until every pixel has the base
    // count (a target the base already meets stops there).
    let first = if adaptive {
        FIRST_CHECK.min(ADAPTIVE_BASE)
    } else {
        FIRST_CHECK
    };
    let mut check_at: Option<u32> = match (goal, cap) {
        (Some(_), Some(c)) => Some(first.min(c)),
        (Some(_), None) => Some(first),
        (None, c) => c,
    };
    // An adaptive pass planned at the last checkpoint.
    let mut alloc: Option<Vec<u32>> = None;
    loop {
        let pass_start = Instant::now();
        let (totals, samples): (PassTotals, u64) = match alloc.take() {
            Some(a) => {
                let before = film.total_samples();
                let t = kernel.pass_alloc(&mut film, &a, &*observer);
                (t, film.total_samples() - before)
            }
            None => {
                let end = check_at.unwrap_or(u32::MAX);
                if film.spp >= end {
                    break;
                }
                let n = pass_spp.min(end - film.spp);
                let s0 = film.spp;
                let t = kernel.pass(&mut film, s0, n, &*observer);
                (t, n as u64 * film.pixels.len() as u64)
            }
        };
        rays += totals.rays;
        shadow += totals.shadow_rays;
        nan += totals.nan;
        if totals.cancelled {
            // Chunks finished before the cancel keep their extra samples;
            // the per-chunk counts say so.
            film.settle_spp();
            cancelled = true;
            break;
        }
        film.settle_spp();
        let elapsed = start.elapsed().as_secs_f64();
        let total = film.total_samples();
        progress.spp = film.spp;
        progress.mean_spp = total as f64 / pixels;
        progress.passes += 1;
        progress.seconds = elapsed;
        progress.paths = total;
        progress.samples_per_s = total as f64 / elapsed.max(1e-9);
        progress.rays = rays + shadow;
        progress.shadow_rays = shadow;
        progress.nan_samples = nan;

        // A checkpoint: measure, stop at the target, plan the next step.
        let at_check = goal.is_some()
            && ((adaptive && film.spp >= ADAPTIVE_BASE) || check_at.is_some_and(|c| film.spp >= c));
        let mut finished = cap.is_some_and(|c| film.spp >= c);
        if let (Some(goal), true) = (goal, at_check) {
            let rel = film.estimated_rel_mse();
            conv.points.push((progress.mean_spp, elapsed, rel));
            progress.error = rel.is_finite().then(|| rel.sqrt());
            let met = rel <= goal;
            progress.target_met = Some(met);
            progress.eta_s = if met {
                Some(0.0)
            } else {
                eta(&conv, goal, &progress, cap, settings.time_limit_s)
            };
            if met {
                finished = true;
            } else if adaptive && film.spp >= ADAPTIVE_BASE {
                alloc = plan_alloc(&film, goal, cap);
                finished = finished || alloc.is_none();
            } else {
                let next = next_check(&conv, &film, goal, cap);
                check_at = Some(if adaptive {
                    next.min(ADAPTIVE_BASE)
                } else {
                    next
                });
            }
        }
        observer.on_pass(&progress, &film);
        if finished {
            break;
        }
        if observer.cancelled() {
            // A stop is told from an end by what ended the render: the
            // sample count reached (or the time limit spent) is an end,
            // whenever the observer asks to stop.
            let time_done = settings
                .time_limit_s
                .is_some_and(|limit| start.elapsed().as_secs_f64() >= limit);
            cancelled = !time_done;
            break;
        }
        // Size the next uniform pass to take about pass_seconds, growing at
        // most 2×, and never past the time limit.
        let pass_time = pass_start.elapsed().as_secs_f64().max(1e-6);
        let per_sample = pass_time / samples.max(1) as f64;
        let per_spp = per_sample * pixels;
        let n = (samples as f64 / pixels).max(1.0);
        let mut next = (options.pass_seconds / per_spp)
            .floor()
            .clamp(1.0, 2.0 * n.ceil());
        if let Some(limit) = settings.time_limit_s {
            let left = limit - elapsed;
            if left <= 0.0 || left < 0.5 * per_spp {
                break;
            }
            next = next.min((left / per_spp).floor().max(1.0));
            // An adaptive pass is cut to the time left (a time limit makes
            // the image depend on the machine's speed anyway).
            if let Some(a) = &mut alloc {
                let want: u64 = a
                    .iter()
                    .enumerate()
                    .map(|(c, &k)| k as u64 * film.chunk_len(c) as u64)
                    .sum();
                let scale = left / (want as f64 * per_sample);
                if scale < 1.0 {
                    a.iter_mut()
                        .for_each(|k| *k = (*k as f64 * scale).floor() as u32);
                    if a.iter().all(|&k| k == 0) {
                        break;
                    }
                }
            }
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

/// The spp of the next checkpoint of a uniform target-error render: where
/// the relMSE, decaying at the rate measured by spp, reaches `goal`; at
/// least [`MIN_STEP`] further, at most twice as far, never past `cap`.
fn next_check(conv: &Convergence, film: &Film, goal: f64, cap: Option<u32>) -> u32 {
    let (_, _, rel) = *conv.points.last().expect("a checkpoint was recorded");
    let spp = film.spp as f64;
    let need = if rel.is_finite() {
        spp * (rel / goal).powf(1.0 / conv.rate(false))
    } else {
        2.0 * spp
    };
    let lo = spp + (spp * MIN_STEP).ceil().max(1.0);
    let next = need.ceil().clamp(lo, 2.0 * spp.max(1.0)) as u32;
    cap.map_or(next, |c| next.min(c))
}

/// The next adaptive pass: samples to add to each chunk so that, by the
/// relative variances measured so far, the image reaches `goal`. None when
/// every chunk that needs samples is at the cap.
fn plan_alloc(film: &Film, goal: f64, cap: Option<u32>) -> Option<Vec<u32>> {
    let s = allocation_variance(film);
    let chunks = s.len();
    let len: Vec<f64> = (0..chunks).map(|c| film.chunk_len(c) as f64).collect();
    let have: Vec<f64> = film.chunk_spp.iter().map(|&n| n as f64).collect();
    let finite: Vec<f64> = s.iter().copied().filter(|v| v.is_finite()).collect();
    let mean = finite.iter().sum::<f64>() / finite.len().max(1) as f64;
    let floor = ADAPTIVE_FLOOR * mean;
    let s: Vec<f64> = s
        .iter()
        .map(|&v| if v.is_finite() { v.max(floor) } else { mean })
        .collect();
    // relMSE = Σ S_c / n_c / (3·pixels) at the goal. Chunks already past
    // their share keep their count and their part of the error; λ is solved
    // over the rest (a few rounds settle which are which).
    let budget = goal * 3.0 * film.pixels.len() as f64;
    let mut fixed = vec![false; chunks];
    let mut want = have.clone();
    for _ in 0..4 {
        let spent: f64 = (0..chunks)
            .filter(|&c| fixed[c])
            .map(|c| s[c] / have[c])
            .sum();
        let free: f64 = (0..chunks)
            .filter(|&c| !fixed[c])
            .map(|c| (s[c] * len[c]).sqrt())
            .sum();
        let left = budget - spent;
        if left <= 0.0 || free <= 0.0 {
            break;
        }
        let lambda = free / left;
        let mut changed = false;
        for c in 0..chunks {
            if fixed[c] {
                continue;
            }
            let n = lambda * (s[c] / len[c]).sqrt();
            if n <= have[c] {
                fixed[c] = true;
                changed = true;
            }
            want[c] = n.max(have[c]);
        }
        if !changed {
            break;
        }
    }
    let limit = cap.unwrap_or(u32::MAX);
    let mut alloc: Vec<u32> = (0..chunks)
        .map(|c| {
            let n = film.chunk_spp[c];
            let deficit = (want[c] - have[c]).ceil();
            if deficit <= 0.0 {
                return 0;
            }
            // At most doubling in one pass (the variances are measured
            // again before the next), at least a sixteenth.
            let step = deficit
                .min(have[c])
                .max((have[c] * MIN_STEP).ceil())
                .max(1.0) as u32;
            step.min(limit.saturating_sub(n))
        })
        .collect();
    if alloc.iter().all(|&k| k == 0) {
        // Rounding left nothing to do though the estimate is above the
        // goal: a sixteenth more everywhere there is room.
        for (k, &n) in alloc.iter_mut().zip(&film.chunk_spp) {
            let step = ((n as f64 * MIN_STEP).ceil() as u32).max(1);
            *k = step.min(limit.saturating_sub(n));
        }
    }
    alloc.iter().any(|&k| k > 0).then_some(alloc)
}

/// The chunks' relative variances per sample that allocation plans with.
/// For a grouped film (a QMC render, whose error is estimated from the
/// spread of two randomizations, one degree of freedom a pixel) they are
/// the chunks' iid variances — from n − 1 degrees of freedom a pixel —
/// scaled by the image's measured ratio of the grouped estimate to the iid
/// one: deciding where samples go on the estimate the render then stops on
/// would stop early exactly the chunks whose estimate happens to be low,
/// and leave the image's estimate low (measured on `small-light`: a true
/// error 17–21% above the target). The iid variances are precise and
/// nearly independent of the groups' spread, and the ratio puts them on the
/// scale of the true error.
fn allocation_variance(film: &Film) -> Vec<f64> {
    if !film.is_grouped() {
        return film.chunk_rel_variance();
    }
    let grouped = film.chunk_rel_variance();
    let iid = film.chunk_rel_variance_iid();
    let share = |s: &[f64]| -> f64 {
        s.iter()
            .zip(&film.chunk_spp)
            .filter(|(v, _)| v.is_finite())
            .map(|(v, &n)| v / n as f64)
            .sum()
    };
    let ratio = share(&grouped) / share(&iid);
    if !(ratio.is_finite() && ratio > 0.0) {
        return grouped;
    }
    iid.into_iter().map(|v| v * ratio).collect()
}

/// Seconds to the target: the relMSE decays as t^(−a) at the rate measured
/// by time, so the goal is reached at t·(relMSE/goal)^(1/a); no later than
/// the cap in spp or the time limit allows.
fn eta(
    conv: &Convergence,
    goal: f64,
    p: &Progress,
    cap: Option<u32>,
    limit: Option<f64>,
) -> Option<f64> {
    let &(_, t, rel) = conv.points.last()?;
    if !(rel.is_finite() && t > 0.0) {
        return None;
    }
    let mut eta = t * (rel / goal).powf(1.0 / conv.rate(true)) - t;
    if let Some(c) = cap.filter(|_| p.mean_spp > 0.0) {
        let per_spp = p.seconds / p.mean_spp;
        eta = eta.min(per_spp * (c as f64 - p.mean_spp).max(0.0));
    }
    if let Some(l) = limit {
        eta = eta.min((l - p.seconds).max(0.0));
    }
    Some(eta.max(0.0))
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::Vec3;

    /// A film of `chunks` full chunks, every pixel of chunk c with samples
    /// ±σ_c around 1 (so a relative variance known in closed form).
    fn film(sigmas: &[f64], spp: u32) -> Film {
        let w = super::super::CHUNK as u32;
        let mut f = Film::new(w, sigmas.len() as u32);
        for (i, a) in f.pixels.iter_mut().enumerate() {
            let sg = sigmas[i / w as usize] as f32;
            for s in 0..spp {
                let v = if s % 2 == 0 { 1.0 + sg } else { 1.0 - sg };
                a.add(Vec3::splat(v));
            }
        }
        f.set_spp(spp);
        f
    }

    #[test]
    fn progressive_allocation_follows_the_square_root_of_the_variance() {
        // Chunks of relative std 0.4, 0.1 and 0.2: n ∝ σ, so the counts
        // wanted are in the ratio 4 : 1 : 2 and together just reach the goal.
        let sigmas = [0.4, 0.1, 0.2];
        let f = film(&sigmas, 16);
        let s = f.chunk_rel_variance();
        let n = 16.0f64;
        for (c, sg) in sigmas.iter().enumerate() {
            // Unbiased variance of ±σ samples: σ²·n/(n−1), over (1 + 0.01).
            let expect = 128.0 * 3.0 * sg * sg * n / (n - 1.0) / 1.01;
            assert!(
                (s[c] - expect).abs() < 1e-6 * expect,
                "{} vs {expect}",
                s[c]
            );
        }
        let goal = f.estimated_rel_mse() / 16.0;
        // The first pass at most doubles; ask for no cap.
        let a = plan_alloc(&f, goal, None).expect("work to do");
        assert_eq!(a.len(), 3);
        assert!(a[0] >= a[2] && a[2] >= a[1], "{a:?}");
        // Without the doubling limit the counts would be λ·σ_c: check λ.
        let total: f64 = s.iter().map(|v| (v * 128.0).sqrt()).sum();
        let lambda = total / (goal * 3.0 * f.pixels.len() as f64);
        let want0 = lambda * (s[0] / 128.0).sqrt();
        assert!(
            want0 > 32.0,
            "the noisiest chunk wants more than a doubling"
        );
        assert_eq!(a[0], 16);
    }

    #[test]
    fn progressive_allocation_respects_the_cap_and_ends_there() {
        let f = film(&[0.4, 0.1], 16);
        let goal = f.estimated_rel_mse() / 100.0;
        let a = plan_alloc(&f, goal, Some(20)).expect("room under the cap");
        assert!(a.iter().all(|&k| k <= 4), "{a:?}");
        let at_cap = film(&[0.4, 0.1], 20);
        assert!(plan_alloc(&at_cap, goal, Some(20)).is_none());
    }

    #[test]
    fn progressive_checkpoints_aim_at_the_goal() {
        let f = film(&[0.3], 64);
        let mut conv = Convergence::default();
        let rel = f.estimated_rel_mse();
        conv.points.push((64.0, 1.0, rel));
        // At Monte Carlo's rate, a 4× lower relMSE takes 4× the samples,
        // cut to a doubling per checkpoint.
        assert_eq!(next_check(&conv, &f, rel / 4.0, None), 128);
        assert_eq!(next_check(&conv, &f, rel / 1.5, None), 96);
        // Close to the goal, at least a sixteenth more.
        assert_eq!(next_check(&conv, &f, rel / 1.01, None), 68);
        assert_eq!(next_check(&conv, &f, rel / 4.0, Some(100)), 100);
    }
}
