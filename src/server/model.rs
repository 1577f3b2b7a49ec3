//! What the API sends and stores: job states, the job view, progress.

use super::reference::ReferenceSpec;
use crate::render::{ErrorEstimate, Progress, Settings};
use serde::{Deserialize, Serialize};
use uuid::Uuid;

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Status {
    Queued,
    Running,
    Completed,
    Failed,
    Canceled,
}

impl Status {
    pub const ALL: [Status; 5] = [
        Status::Queued,
        Status::Running,
        Status::Completed,
        Status::Failed,
        Status::Canceled,
    ];

    pub fn as_str(self) -> &'static str {
        match self {
            Status::Queued => "queued",
            Status::Running => "running",
            Status::Completed => "completed",
            Status::Failed => "failed",
            Status::Canceled => "canceled",
        }
    }

    pub fn parse(s: &str) -> Option<Status> {
        Status::ALL.into_iter().find(|st| st.as_str() == s)
    }

    pub fn is_terminal(self) -> bool {
        matches!(self, Status::Completed | Status::Failed | Status::Canceled)
    }
}

/// Where a job's render is.
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct ProgressView {
    /// Samples per pixel done.
    pub spp: u32,
    /// Samples per pixel asked for (null: the time limit ends the render).
    pub spp_target: Option<u32>,
    /// 0 to 1.
    pub fraction: f64,
    /// Seconds of rendering so far.
    pub elapsed_s: f64,
    /// Seconds left, estimated from the rate so far (null before the first
    /// pass).
    pub eta_s: Option<f64>,
    /// Camera samples (paths) per second.
    pub samples_per_s: f64,
    pub passes: u32,
    pub paths: u64,
    pub rays: u64,
    /// Samples whose radiance was NaN or infinite: dropped from the image
    /// (counted as zero) and reported here.
    #[serde(default)]
    pub nan_samples: u64,
}

impl ProgressView {
    pub fn queued(settings: &Settings) -> Self {
        ProgressView {
            spp_target: settings.target_spp(),
            ..Default::default()
        }
    }

    pub fn from_render(p: &Progress, settings: &Settings) -> Self {
        let mut fraction: f64 = 0.0;
        let mut eta: Option<f64> = None;
        if let Some(t) = p.spp_target.filter(|t| *t > 0) {
            fraction = p.spp as f64 / t as f64;
            if p.spp > 0 {
                let per_spp = p.seconds / p.spp as f64;
                eta = Some(per_spp * (t.saturating_sub(p.spp)) as f64);
            }
        }
        if let Some(limit) = settings.time_limit_s {
            fraction = fraction.max(p.seconds / limit);
            let left = (limit - p.seconds).max(0.0);
            eta = Some(eta.map_or(left, |e| e.min(left)));
        }
        ProgressView {
            spp: p.spp,
            spp_target: p.spp_target,
            fraction: fraction.clamp(0.0, 1.0),
            elapsed_s: p.seconds,
            eta_s: eta,
            samples_per_s: p.samples_per_s,
            passes: p.passes,
            paths: p.paths,
            rays: p.rays,
            nan_samples: p.nan_samples,
        }
    }
}

/// The film's estimate of its own error (null below 2 spp).
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq)]
pub struct ErrorView {
    pub mse: f64,
    pub rmse: f64,
    pub rel_mse: f64,
}

impl ErrorView {
    pub fn from_estimate(e: ErrorEstimate) -> Option<Self> {
        (e.mse.is_finite() && e.rmse.is_finite() && e.rel_mse.is_finite()).then_some(ErrorView {
            mse: e.mse,
            rmse: e.rmse,
            rel_mse: e.rel_mse,
        })
    }
}

/// Why a job failed.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct JobFailure {
    pub code: String,
    pub message: String,
}

#[derive(Clone, Debug, Serialize)]
pub struct Links {
    #[serde(rename = "self")]
    pub this: String,
    pub image_png: String,
    pub image_exr: String,
    pub frames: String,
    pub events: String,
    pub report: String,
    pub report_svg: String,
}

impl Links {
    pub fn of(id: Uuid) -> Self {
        let base = format!("/v1/jobs/{id}");
        Links {
            image_png: format!("{base}/image.png"),
            image_exr: format!("{base}/image.exr"),
            frames: format!("{base}/frames"),
            events: format!("{base}/events"),
            report: format!("{base}/report"),
            report_svg: format!("{base}/report.svg"),
            this: base,
        }
    }
}

/// A job as the API shows it.
#[derive(Clone, Debug, Serialize)]
pub struct JobView {
    pub id: Uuid,
    pub status: Status,
    pub priority: i32,
    /// The bundled scene's name, or null for an inline scene.
    pub scene: Option<String>,
    /// `[width, height]` of the image.
    pub resolution: [u32; 2],
    /// The settings with every default filled in.
    pub settings: Settings,
    pub created_at: String,
    pub started_at: Option<String>,
    pub finished_at: Option<String>,
    pub progress: ProgressView,
    pub error_estimate: Option<ErrorView>,
    pub warnings: Vec<String>,
    pub error: Option<JobFailure>,
    /// Frames published so far (in this run of the job).
    pub frames: u64,
    /// How many times the job was started (more than 1 after a restart).
    pub attempts: u32,
    /// Whether an image can be fetched now.
    pub has_image: bool,
    /// What the true error is measured against, if anything.
    pub reference: Option<ReferenceSpec>,
    pub links: Links,
}

impl JobView {
    /// A job as it is queued, before anything has run.
    pub fn queued(job: &super::store::NewJob) -> JobView {
        JobView {
            id: job.id,
            status: Status::Queued,
            priority: job.priority,
            scene: job.scene_name.clone(),
            resolution: job.resolution,
            settings: job.settings.clone(),
            created_at: rfc3339(job.created_at),
            started_at: None,
            finished_at: None,
            progress: ProgressView::queued(&job.settings),
            error_estimate: None,
            warnings: Vec::new(),
            error: None,
            frames: 0,
            attempts: 0,
            has_image: false,
            reference: job.reference.clone(),
            links: Links::of(job.id),
        }
    }
}

/// Milliseconds since the Unix epoch, now.
pub fn now_ms() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_millis() as i64)
}

/// RFC 3339 (UTC, milliseconds) of a Unix time in milliseconds.
pub fn rfc3339(ms: i64) -> String {
    let secs = ms.div_euclid(1000);
    let milli = ms.rem_euclid(1000);
    let days = secs.div_euclid(86_400);
    let sod = secs.rem_euclid(86_400);
    // Days to civil date (H. Hinnant's algorithm).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!(
        "{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}.{milli:03}Z",
        sod / 3600,
        sod % 3600 / 60,
        sod % 60
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rfc3339_of_known_instants() {
        assert_eq!(rfc3339(0), "1970-01-01T00:00:00.000Z");
        assert_eq!(rfc3339(951_782_400_123), "2000-02-29T00:00:00.123Z");
        assert_eq!(rfc3339(1_735_689_599_999), "2024-12-31T23:59:59.999Z");
    }

    #[test]
    fn eta_uses_the_rate_and_the_time_limit() {
        let s = Settings {
            spp: Some(100),
            time_limit_s: Some(10.0),
            ..Settings::default()
        };
        let p = Progress {
            spp: 10,
            spp_target: Some(100),
            seconds: 2.0,
            ..Progress::default()
        };
        let v = ProgressView::from_render(&p, &s);
        assert!((v.fraction - 0.2).abs() < 1e-12);
        assert_eq!(v.eta_s, Some(8.0)); // 18 s by rate, 8 s by the limit
    }
}
