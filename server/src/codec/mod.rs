//! Wire formats: JSON bodies (the default) and the raw binary batch format.

pub mod binary;
pub mod json;

use axum::http::{header, HeaderMap};

/// Media type of the binary batch format (`docs/batch-encoding.md`).
pub const BATCH_MEDIA_TYPE: &str = "application/x-artisynth-batch";

/// Actions of a batch, as decoded: JSON rows, or one flat row-major block from the binary
/// format.
#[derive(Debug, Clone)]
pub enum Actions {
    /// One row per environment.
    Rows(Vec<Vec<f64>>),
    /// `n * dim` values, row-major.
    Flat {
        /// Values.
        data: Vec<f64>,
        /// Row length.
        dim: usize,
        /// Number of rows.
        rows: usize,
    },
}

impl Actions {
    /// Number of rows.
    pub fn len(&self) -> usize {
        match self {
            Actions::Rows(r) => r.len(),
            Actions::Flat { rows, .. } => *rows,
        }
    }
    /// True when there are no rows.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// Row `i`.
    pub fn row(&self, i: usize) -> &[f64] {
        match self {
            Actions::Rows(r) => &r[i],
            Actions::Flat { data, dim, .. } => &data[i * dim..(i + 1) * dim],
        }
    }
}

/// True when the request body is in the binary batch format.
pub fn sends_binary(headers: &HeaderMap) -> bool {
    headers
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .map(|s| {
            s.split(';')
                .next()
                .unwrap_or("")
                .trim()
                .eq_ignore_ascii_case(BATCH_MEDIA_TYPE)
        })
        .unwrap_or(false)
}

/// True when the client asks for a binary batch response (`Accept` lists the batch type).
pub fn accepts_binary(headers: &HeaderMap) -> bool {
    headers
        .get_all(header::ACCEPT)
        .iter()
        .filter_map(|v| v.to_str().ok())
        .flat_map(|s| s.split(','))
        .any(|item| {
            let mut parts = item.split(';');
            let essence = parts.next().unwrap_or("").trim();
            // `q=0` means "not acceptable".
            let refused = parts.any(|p| {
                let p = p.trim();
                p.strip_prefix("q=")
                    .and_then(|q| q.trim().parse::<f32>().ok())
                    .is_some_and(|q| q == 0.0)
            });
            essence.eq_ignore_ascii_case(BATCH_MEDIA_TYPE) && !refused
        })
}
