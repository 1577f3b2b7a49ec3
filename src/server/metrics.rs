//! Counters for `/metrics` (Prometheus text format).

use std::collections::HashMap;
use std::fmt::Write;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Mutex;
use uuid::Uuid;

#[derive(Default)]
pub struct Metrics {
    pub samples_total: AtomicU64,
    pub frames_published: AtomicU64,
    /// Frames sent to clients: stream parts and image downloads.
    pub frames_served: AtomicU64,
    pub stream_clients: AtomicU64,
    pub jobs_submitted: AtomicU64,
    pub jobs_rejected: AtomicU64,
    /// The current rate of each running job.
    pub running_samples_per_s: Mutex<HashMap<Uuid, f64>>,
}

impl Metrics {
    pub fn render(&self, by_status: &[(String, i64)]) -> String {
        let mut out = String::new();
        let get = |s: &str| {
            by_status
                .iter()
                .find(|(k, _)| k == s)
                .map_or(0, |(_, n)| *n)
        };
        let _ = writeln!(out, "# HELP radiant_jobs Jobs in the store by state.");
        let _ = writeln!(out, "# TYPE radiant_jobs gauge");
        for s in super::Status::ALL {
            let _ = writeln!(
                out,
                "radiant_jobs{{state=\"{}\"}} {}",
                s.as_str(),
                get(s.as_str())
            );
        }
        let _ = writeln!(out, "# HELP radiant_queue_length Jobs waiting to run.");
        let _ = writeln!(out, "# TYPE radiant_queue_length gauge");
        let _ = writeln!(out, "radiant_queue_length {}", get("queued"));
        let rate: f64 = self
            .running_samples_per_s
            .lock()
            .map(|m| m.values().fold(0.0, |a, b| a + b))
            .unwrap_or(0.0);
        let gauges = [
            (
                "radiant_samples_per_second",
                "Camera samples per second of the running jobs.",
                format!("{rate}"),
            ),
            (
                "radiant_stream_clients",
                "Open /frames and /events streams.",
                self.stream_clients.load(Ordering::Relaxed).to_string(),
            ),
        ];
        for (name, help, v) in gauges {
            let _ = writeln!(out, "# HELP {name} {help}\n# TYPE {name} gauge\n{name} {v}");
        }
        let counters = [
            (
                "radiant_samples_total",
                "Camera samples rendered.",
                &self.samples_total,
            ),
            (
                "radiant_frames_published_total",
                "Progressive frames encoded.",
                &self.frames_published,
            ),
            (
                "radiant_frames_served_total",
                "Frames sent to clients (stream parts and image downloads).",
                &self.frames_served,
            ),
            (
                "radiant_jobs_submitted_total",
                "Jobs accepted.",
                &self.jobs_submitted,
            ),
            (
                "radiant_jobs_rejected_total",
                "Job submissions refused (bad input, limits, full queue).",
                &self.jobs_rejected,
            ),
        ];
        for (name, help, c) in counters {
            let _ = writeln!(
                out,
                "# HELP {name} {help}\n# TYPE {name} counter\n{name} {}",
                c.load(Ordering::Relaxed)
            );
        }
        out
    }
}
