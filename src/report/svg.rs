//! A hand-written SVG plot of error against time on log–log axes, one line
//! per series, with a 1/√t slope for comparison (the rate of any unbiased
//! Monte Carlo estimator at a fixed cost per sample).

use super::series::Series;
use crate::render::{ControlVariate, Strategy};
use std::fmt::Write;

const W: f64 = 860.0;
const H: f64 = 540.0;
const LEFT: f64 = 70.0;
const RIGHT: f64 = 220.0;
const TOP: f64 = 40.0;
const BOTTOM: f64 = 50.0;

/// One colour per strategy, in [`crate::render::Strategy::ALL`] order.
const COLORS: [&str; 5] = ["#d62728", "#ff7f0e", "#2ca02c", "#1f77b4", "#9467bd"];
/// The colours of light and mis with the direct control variate.
const CV_COLORS: [&str; 2] = ["#17becf", "#e377c2"];

/// The colour of a series: its strategy's, or its own with a control
/// variate.
fn color(s: &Series) -> &'static str {
    match (s.control_variate, s.strategy) {
        (ControlVariate::Direct, Strategy::Mis) => CV_COLORS[1],
        (ControlVariate::Direct, _) => CV_COLORS[0],
        _ => COLORS[s.strategy as usize % 5],
    }
}
/// One dash pattern per sampler, in [`crate::render::SamplerKind::ALL`] order.
const DASHES: [&str; 5] = ["", "6 3", "2 2", "8 3 2 3", "1 0"];
const WIDTHS: [f64; 5] = [1.6, 1.6, 1.6, 1.6, 2.6];

fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}

/// Log-scale axis from `lo` to `hi` (both > 0), padded to whole decades
/// when the range is wide, else by a few percent.
struct LogAxis {
    lo: f64,
    hi: f64,
}

impl LogAxis {
    fn new(lo: f64, hi: f64) -> Self {
        let (mut l, mut h) = (lo.log10(), hi.log10());
        if h - l < 1e-9 {
            l -= 0.5;
            h += 0.5;
        }
        let pad = 0.05 * (h - l);
        LogAxis {
            lo: l - pad,
            hi: h + pad,
        }
    }
    /// Fraction along the axis of value `v`.
    fn frac(&self, v: f64) -> f64 {
        (v.log10() - self.lo) / (self.hi - self.lo)
    }
    /// Tick values: 1, 2, 5 × 10^k when few decades, else 10^k.
    fn ticks(&self) -> Vec<f64> {
        let mults: &[f64] = if self.hi - self.lo < 2.5 {
            &[1.0, 2.0, 5.0]
        } else {
            &[1.0]
        };
        let mut out = Vec::new();
        for k in (self.lo.floor() as i32)..=(self.hi.ceil() as i32) {
            for m in mults {
                let v = m * 10f64.powi(k);
                let l = v.log10();
                if l >= self.lo && l <= self.hi {
                    out.push(v);
                }
            }
        }
        out
    }
}

fn fmt_tick(v: f64) -> String {
    if (1e-3..1e4).contains(&v) {
        let s = format!("{v:.3}");
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        format!("{v:.0e}")
    }
}

/// The plot: RMSE (true when the series have a reference, else estimated)
/// against render seconds. Series without a positive finite point are left
/// out of the axes and drawn in the legend only.
pub fn plot(series: &[Series], title: &str) -> String {
    let pts: Vec<Vec<(f64, f64)>> = series
        .iter()
        .map(|s| {
            s.points
                .iter()
                .map(|p| (p.seconds, p.rmse()))
                .filter(|(t, e)| t.is_finite() && *t > 0.0 && e.is_finite() && *e > 0.0)
                .collect()
        })
        .collect();
    let all: Vec<(f64, f64)> = pts.iter().flatten().copied().collect();
    let true_error = series
        .iter()
        .any(|s| s.points.iter().any(|p| p.true_error.is_some()));
    let mut svg = String::new();
    let _ = write!(
        svg,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{W}" height="{H}" viewBox="0 0 {W} {H}" font-family="sans-serif" font-size="12">
<rect width="100%" height="100%" fill="white"/>
<text x="{}" y="22" text-anchor="middle" font-size="15">{}</text>
"#,
        LEFT + (W - LEFT - RIGHT) / 2.0,
        esc(title)
    );
    if all.is_empty() {
        svg.push_str("<text x=\"100\" y=\"100\">no data</text>\n</svg>\n");
        return svg;
    }
    let fold = |f: fn(f64, f64) -> f64, init: f64, get: fn(&(f64, f64)) -> f64| {
        all.iter().map(get).fold(init, f)
    };
    let xa = LogAxis::new(
        fold(f64::min, f64::INFINITY, |p| p.0),
        fold(f64::max, 0.0, |p| p.0),
    );
    let ya = LogAxis::new(
        fold(f64::min, f64::INFINITY, |p| p.1),
        fold(f64::max, 0.0, |p| p.1),
    );
    let (pw, ph) = (W - LEFT - RIGHT, H - TOP - BOTTOM);
    let x = |v: f64| LEFT + xa.frac(v) * pw;
    let y = |v: f64| TOP + (1.0 - ya.frac(v)) * ph;
    // Grid and ticks.
    for t in xa.ticks() {
        let px = x(t);
        let _ = writeln!(
            svg,
            r##"<line x1="{px:.1}" y1="{TOP}" x2="{px:.1}" y2="{:.1}" stroke="#e4e4e4"/><text x="{px:.1}" y="{:.1}" text-anchor="middle">{}</text>"##,
            TOP + ph,
            TOP + ph + 16.0,
            fmt_tick(t)
        );
    }
    for t in ya.ticks() {
        let py = y(t);
        let _ = writeln!(
            svg,
            r##"<line x1="{LEFT}" y1="{py:.1}" x2="{:.1}" y2="{py:.1}" stroke="#e4e4e4"/><text x="{:.1}" y="{:.1}" text-anchor="end">{}</text>"##,
            LEFT + pw,
            LEFT - 6.0,
            py + 4.0,
            fmt_tick(t)
        );
    }
    let _ = writeln!(
        svg,
        r##"<rect x="{LEFT}" y="{TOP}" width="{pw}" height="{ph}" fill="none" stroke="#444"/>
<text x="{:.1}" y="{:.1}" text-anchor="middle">render time (s, log)</text>
<text transform="translate(16 {:.1}) rotate(-90)" text-anchor="middle">{} (log)</text>"##,
        LEFT + pw / 2.0,
        H - 10.0,
        TOP + ph / 2.0,
        if true_error {
            "RMSE against the reference"
        } else {
            "estimated RMSE (per-pixel variance)"
        }
    );
    let _ = writeln!(
        svg,
        r#"<clipPath id="plot"><rect x="{LEFT}" y="{TOP}" width="{pw}" height="{ph}"/></clipPath>"#
    );
    // The 1/√t slope through the last point of the series with the lowest
    // final error.
    if let Some(&(t0, e0)) = pts
        .iter()
        .filter_map(|p| p.last())
        .min_by(|a, b| a.1.total_cmp(&b.1))
    {
        let (ta, tb) = (10f64.powf(xa.lo), 10f64.powf(xa.hi));
        let e = |t: f64| e0 * (t0 / t).sqrt();
        let _ = writeln!(
            svg,
            r##"<g clip-path="url(#plot)"><line x1="{:.1}" y1="{:.1}" x2="{:.1}" y2="{:.1}" stroke="#888" stroke-width="1" stroke-dasharray="4 4"/></g>"##,
            x(ta),
            y(e(ta)),
            x(tb),
            y(e(tb))
        );
    }
    // The series.
    for (s, p) in series.iter().zip(&pts) {
        let ki = s.sampler as usize;
        if p.is_empty() {
            continue;
        }
        let path: Vec<String> = p
            .iter()
            .map(|&(t, e)| format!("{:.1},{:.1}", x(t), y(e)))
            .collect();
        let _ = writeln!(
            svg,
            r#"<polyline clip-path="url(#plot)" fill="none" stroke="{}" stroke-width="{}" stroke-dasharray="{}" points="{}"><title>{}</title></polyline>"#,
            color(s),
            WIDTHS[ki % 5],
            DASHES[ki % 5],
            path.join(" "),
            esc(&s.label())
        );
    }
    // Legend.
    let lx = LEFT + pw + 14.0;
    let mut ly = TOP + 8.0;
    let _ = writeln!(
        svg,
        r##"<line x1="{lx}" y1="{ly}" x2="{}" y2="{ly}" stroke="#888" stroke-dasharray="4 4"/><text x="{}" y="{}">∝ 1/√t</text>"##,
        lx + 28.0,
        lx + 34.0,
        ly + 4.0
    );
    ly += 18.0;
    for s in series {
        let ki = s.sampler as usize;
        let _ = writeln!(
            svg,
            r#"<line x1="{lx}" y1="{ly}" x2="{}" y2="{ly}" stroke="{}" stroke-width="{}" stroke-dasharray="{}"/><text x="{}" y="{}">{}</text>"#,
            lx + 28.0,
            color(s),
            WIDTHS[ki % 5],
            DASHES[ki % 5],
            lx + 34.0,
            ly + 4.0,
            esc(&s.label())
        );
        ly += 16.0;
    }
    svg.push_str("</svg>\n");
    svg
}
