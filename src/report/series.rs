//! Convergence series: the error of a render after every pass, against the
//! time spent, so estimators can be compared by efficiency
//! ε = 1 / (relMSE · seconds) rather than by variance alone.
//!
//! Every point carries the error the render estimates for itself — the mean
//! over pixels and channels of the variance of each pixel's mean
//! ([`crate::render::Snapshot::error`]) — and, when a reference image is
//! given, the true error against it ([`super::true_error`]).
//!
//! The estimated MSE assumes each pixel's samples are independent. That
//! holds for the `independent` sampler; for `stratified` and the
//! quasi-Monte Carlo samplers the samples are negatively correlated and the
//! sample variance overstates the error of the mean (often by a lot on
//! smooth integrands), so compare those by their true error.

use super::{true_error, TrueError};
use crate::render::{
    ControlVariate, ErrorEstimate, Film, Image, Observer, Progress, SamplerKind, Snapshot, Strategy,
};
use serde::{Deserialize, Deserializer, Serialize};
use std::time::Instant;

/// The error of the image after one pass.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct SeriesPoint {
    /// Render time so far, without the time this series spent taking its
    /// own snapshots (see [`Series::overhead_s`]).
    pub seconds: f64,
    pub spp: u32,
    /// Camera samples per second over the render so far.
    pub samples_per_s: f64,
    /// MSE estimated from the per-pixel variance of the mean (NaN below 2
    /// spp; JSON null).
    #[serde(deserialize_with = "nan_if_null")]
    pub est_mse: f64,
    /// Relative MSE estimated the same way: mean of var / (mean² + 0.01).
    #[serde(deserialize_with = "nan_if_null")]
    pub est_rel_mse: f64,
    /// Against the reference, when there is one.
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub true_error: Option<TrueError>,
    /// 1 / (relMSE · seconds), with the relMSE named by
    /// [`Series::efficiency_basis`] (NaN, JSON null, when that is unknown).
    #[serde(deserialize_with = "nan_if_null")]
    pub efficiency: f64,
}

/// JSON has no NaN: serde_json writes it as null, and this reads it back.
fn nan_if_null<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

impl SeriesPoint {
    /// The relMSE efficiency is computed from: the true one when known.
    pub fn rel_mse(&self) -> f64 {
        self.true_error.map_or(self.est_rel_mse, |e| e.rel_mse)
    }
    /// The RMSE to plot: the true one when known, else the estimated one.
    pub fn rmse(&self) -> f64 {
        self.true_error.map_or(self.est_mse.sqrt(), |e| e.rmse)
    }
}

/// Which relMSE the efficiency uses.
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum EfficiencyBasis {
    /// The relMSE against the reference image.
    TrueRelMse,
    /// The relMSE estimated from the per-pixel variance (no reference).
    EstimatedRelMse,
}

/// The name of a strategy with a control variate: `mis`, `mis+cv`.
pub fn estimator(strategy: Strategy, cv: ControlVariate) -> String {
    match cv {
        ControlVariate::None => strategy.name().to_string(),
        ControlVariate::Direct => format!("{}+cv", strategy.name()),
    }
}

/// One render's convergence: a point per pass.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Series {
    pub strategy: Strategy,
    pub sampler: SamplerKind,
    /// With `direct`, a row of its own beside the plain strategy.
    #[serde(default)]
    pub control_variate: ControlVariate,
    pub efficiency_basis: EfficiencyBasis,
    pub points: Vec<SeriesPoint>,
    /// Total seconds spent taking snapshots and computing errors (excluded
    /// from the points' `seconds`).
    pub overhead_s: f64,
}

impl Series {
    /// "strategy/sampler", "strategy+cv/sampler" with the control variate.
    pub fn label(&self) -> String {
        format!(
            "{}/{}",
            estimator(self.strategy, self.control_variate),
            self.sampler.name()
        )
    }
    pub fn last(&self) -> Option<&SeriesPoint> {
        self.points.last()
    }
}

/// An [`Observer`] that records a [`SeriesPoint`] after every pass.
///
/// Each point costs one [`Film::snapshot`] (O(pixels): about a millisecond
/// at 256², see `docs/` and the README) plus one pass over the reference.
/// That time is measured and subtracted from the render time of the points,
/// so the overhead does not count against the estimator; it still delays the
/// render's own wall clock (and so a time limit) by the same amount.
pub struct SeriesObserver<'a> {
    pub series: Series,
    reference: Option<&'a Image>,
}

impl<'a> SeriesObserver<'a> {
    pub fn new(strategy: Strategy, sampler: SamplerKind, reference: Option<&'a Image>) -> Self {
        SeriesObserver {
            series: Series {
                strategy,
                sampler,
                control_variate: ControlVariate::None,
                efficiency_basis: if reference.is_some() {
                    EfficiencyBasis::TrueRelMse
                } else {
                    EfficiencyBasis::EstimatedRelMse
                },
                points: Vec::new(),
                overhead_s: 0.0,
            },
            reference,
        }
    }

    pub fn into_series(self) -> Series {
        self.series
    }
}

/// The point for `film` after `seconds` of rendering.
pub fn point(
    progress: &Progress,
    seconds: f64,
    film: &Film,
    reference: Option<&Image>,
) -> SeriesPoint {
    point_of(progress, seconds, &film.snapshot(), reference)
}

/// The point for a snapshot already taken after `seconds` of rendering.
pub fn point_of(
    progress: &Progress,
    seconds: f64,
    snap: &Snapshot,
    reference: Option<&Image>,
) -> SeriesPoint {
    let est: ErrorEstimate = snap.error();
    let true_error = reference.and_then(|r| true_error(&snap.mean, r));
    let rel = true_error.map_or(est.rel_mse, |e| e.rel_mse);
    SeriesPoint {
        seconds,
        spp: progress.spp,
        samples_per_s: progress.samples_per_s,
        est_mse: est.mse,
        est_rel_mse: est.rel_mse,
        true_error,
        efficiency: efficiency(rel, seconds),
    }
}

/// 1 / (relMSE · seconds); NaN when either is not positive and finite.
pub fn efficiency(rel_mse: f64, seconds: f64) -> f64 {
    let d = rel_mse * seconds;
    if d.is_finite() && d > 0.0 {
        1.0 / d
    } else {
        f64::NAN
    }
}

impl Observer for SeriesObserver<'_> {
    fn on_pass(&mut self, progress: &Progress, film: &Film) {
        let t0 = Instant::now();
        // The snapshots of earlier passes ran inside the render's clock.
        let seconds = (progress.seconds - self.series.overhead_s).max(1e-9);
        let mut p = point(progress, seconds, film, self.reference);
        p.samples_per_s = progress.paths as f64 / seconds;
        self.series.points.push(p);
        self.series.overhead_s += t0.elapsed().as_secs_f64();
    }
}
