//! Error metrics of an image against a reference ([`true_error`]),
//! convergence series (error after every pass against time), their SVG
//! plot, and the ranking of estimators by efficiency ([`ranking`]). Pure
//! computation: `radiant compare` is in [`crate::cli::compare`], `POST
//! /v1/comparisons` in the server.

pub mod ranking;
pub mod series;
pub mod svg;

pub use series::{EfficiencyBasis, Series, SeriesObserver, SeriesPoint};

use crate::render::Image;
use serde::{Deserialize, Serialize};

/// Errors of an image against a reference of the same size.
#[derive(Clone, Copy, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct TrueError {
    pub rmse: f64,
    /// Mean of (x − ref)² / (ref² + 0.01).
    pub rel_mse: f64,
    pub mae: f64,
}

/// The error of `img` against `reference` over all pixels and the three
/// channels. Returns None if the sizes differ.
pub fn true_error(img: &Image, reference: &Image) -> Option<TrueError> {
    if img.width != reference.width || img.height != reference.height {
        return None;
    }
    let (mut se, mut rel, mut ae) = (0.0f64, 0.0f64, 0.0f64);
    for (a, b) in img.data.iter().zip(&reference.data) {
        for k in 0..3 {
            let d = a[k] as f64 - b[k] as f64;
            se += d * d;
            rel += d * d / ((b[k] as f64).powi(2) + 0.01);
            ae += d.abs();
        }
    }
    let n = (img.data.len() * 3) as f64;
    Some(TrueError {
        rmse: (se / n).sqrt(),
        rel_mse: rel / n,
        mae: ae / n,
    })
}
