//! Request metrics and their Prometheus text rendering (hand-written: a few counters and one
//! histogram family do not need a metrics framework).

use std::collections::BTreeMap;
use std::fmt::Write;
use std::sync::atomic::Ordering;
use std::time::Instant;

use axum::extract::{MatchedPath, Request, State};
use axum::middleware::Next;
use axum::response::Response;
use parking_lot::Mutex;

use crate::registry::Stats;
use crate::AppState;

/// Upper bounds of the latency histogram buckets, seconds.
pub const BUCKETS: [f64; 14] = [
    0.0001, 0.00025, 0.0005, 0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 5.0,
];

#[derive(Debug, Default, Clone)]
struct Histogram {
    /// Count per bucket (not cumulative); the last entry is +Inf.
    counts: [u64; BUCKETS.len() + 1],
    sum: f64,
    count: u64,
}

impl Histogram {
    fn observe(&mut self, seconds: f64) {
        let i = BUCKETS
            .iter()
            .position(|b| seconds <= *b)
            .unwrap_or(BUCKETS.len());
        self.counts[i] += 1;
        self.sum += seconds;
        self.count += 1;
    }
}

/// Requests by (method, route, status) and latencies by (method, route).
#[derive(Debug, Default)]
pub struct Metrics {
    inner: Mutex<Inner>,
}

#[derive(Debug, Default)]
struct Inner {
    requests: BTreeMap<(String, String, u16), u64>,
    latency: BTreeMap<(String, String), Histogram>,
}

fn escape(s: &str) -> String {
    s.replace('\\', "\\\\")
        .replace('"', "\\\"")
        .replace('\n', "\\n")
}

impl Metrics {
    /// Record one request. `route` is the matched route template (`/envs/{id}/step`), never the
    /// raw path, so the label set stays small.
    pub fn record(&self, method: &str, route: &str, status: u16, seconds: f64) {
        let mut g = self.inner.lock();
        *g.requests
            .entry((method.to_string(), route.to_string(), status))
            .or_insert(0) += 1;
        g.latency
            .entry((method.to_string(), route.to_string()))
            .or_default()
            .observe(seconds);
    }

    /// The Prometheus text exposition (version 0.0.4).
    pub fn render(&self, stats: &Stats, live_envs: usize) -> String {
        let mut out = String::new();
        let g = self.inner.lock();
        // Writing to a String cannot fail.
        let _ = writeln!(
            out,
            "# HELP artisynth_http_requests_total HTTP requests by method, route and status."
        );
        let _ = writeln!(out, "# TYPE artisynth_http_requests_total counter");
        for ((m, r, s), n) in &g.requests {
            let _ = writeln!(
                out,
                "artisynth_http_requests_total{{method=\"{}\",route=\"{}\",status=\"{s}\"}} {n}",
                escape(m),
                escape(r)
            );
        }
        let _ = writeln!(
            out,
            "# HELP artisynth_http_request_duration_seconds HTTP request latency by method and route."
        );
        let _ = writeln!(
            out,
            "# TYPE artisynth_http_request_duration_seconds histogram"
        );
        for ((m, r), h) in &g.latency {
            let labels = format!("method=\"{}\",route=\"{}\"", escape(m), escape(r));
            let mut cumulative = 0;
            for (i, b) in BUCKETS.iter().enumerate() {
                cumulative += h.counts[i];
                let _ = writeln!(
                    out,
                    "artisynth_http_request_duration_seconds_bucket{{{labels},le=\"{b}\"}} {cumulative}"
                );
            }
            let _ = writeln!(
                out,
                "artisynth_http_request_duration_seconds_bucket{{{labels},le=\"+Inf\"}} {}",
                h.count
            );
            let _ = writeln!(
                out,
                "artisynth_http_request_duration_seconds_sum{{{labels}}} {}",
                h.sum
            );
            let _ = writeln!(
                out,
                "artisynth_http_request_duration_seconds_count{{{labels}}} {}",
                h.count
            );
        }
        drop(g);
        let counters = [
            (
                "artisynth_env_steps_total",
                "Environment steps taken.",
                &stats.steps,
            ),
            (
                "artisynth_env_resets_total",
                "Environment resets (explicit, batch and autoreset).",
                &stats.resets,
            ),
            (
                "artisynth_env_diverged_steps_total",
                "Steps that reported a diverged simulation.",
                &stats.diverged_steps,
            ),
            (
                "artisynth_envs_created_total",
                "Environments created.",
                &stats.created,
            ),
            (
                "artisynth_envs_deleted_total",
                "Environments deleted by clients.",
                &stats.deleted,
            ),
            (
                "artisynth_envs_expired_total",
                "Environments removed by the idle timeout.",
                &stats.expired,
            ),
            (
                "artisynth_env_faults_total",
                "Panics caught in environment code (each ends its episode; a reset recovers).",
                &stats.faults,
            ),
            (
                "artisynth_envs_dropped_total",
                "Environments dropped because a reset could not recover them from a fault.",
                &stats.panics,
            ),
            (
                "artisynth_env_reset_draws_prepared_total",
                "Reset target draws made ahead, between batch requests, for the coming resets.",
                &stats.prepared_draws,
            ),
            (
                "artisynth_env_steps_completed_between_total",
                "Batch steps whose muscles' forward stage was done between batch requests.",
                &stats.completed_steps,
            ),
        ];
        for (name, help, v) in counters {
            let _ = writeln!(out, "# HELP {name} {help}");
            let _ = writeln!(out, "# TYPE {name} counter");
            let _ = writeln!(out, "{name} {}", v.load(Ordering::Relaxed));
        }
        let _ = writeln!(out, "# HELP artisynth_envs_live Environments hosted now.");
        let _ = writeln!(out, "# TYPE artisynth_envs_live gauge");
        let _ = writeln!(out, "artisynth_envs_live {live_envs}");
        if let Some(rss) = crate::memory::resident_bytes() {
            let _ = writeln!(
                out,
                "# HELP artisynth_process_resident_memory_bytes Resident memory of the server."
            );
            let _ = writeln!(out, "# TYPE artisynth_process_resident_memory_bytes gauge");
            let _ = writeln!(out, "artisynth_process_resident_memory_bytes {rss}");
        }
        out
    }
}

/// Middleware: time every request and count it by route and status.
pub async fn track(State(state): State<AppState>, req: Request, next: Next) -> Response {
    let start = Instant::now();
    let method = req.method().as_str().to_string();
    let route = req
        .extensions()
        .get::<MatchedPath>()
        .map(|p| p.as_str().to_string())
        .unwrap_or_else(|| "unmatched".to_string());
    let response = next.run(req).await;
    state.metrics().record(
        &method,
        &route,
        response.status().as_u16(),
        start.elapsed().as_secs_f64(),
    );
    response
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn renders_counters_and_cumulative_buckets() {
        let m = Metrics::default();
        m.record("POST", "/envs/{id}/step", 200, 0.0003);
        m.record("POST", "/envs/{id}/step", 200, 0.002);
        m.record("POST", "/envs/{id}/step", 422, 0.00001);
        let stats = Stats::default();
        stats.steps.fetch_add(2, Ordering::Relaxed);
        let text = m.render(&stats, 5);
        assert!(text.contains(
            "artisynth_http_requests_total{method=\"POST\",route=\"/envs/{id}/step\",status=\"200\"} 2"
        ));
        assert!(text.contains("le=\"0.0001\"} 1"), "{text}");
        assert!(text.contains("le=\"0.0025\"} 3"), "{text}");
        assert!(text.contains("le=\"+Inf\"} 3"));
        assert!(text.contains("artisynth_env_steps_total 2"));
        assert!(text.contains("artisynth_envs_live 5"));
    }
}
