//! The raw little-endian batch format (`application/x-artisynth-batch`, version 1), as specified
//! in `docs/batch-encoding.md`. Decoding checks every length before reading; malformed input is
//! an [`ApiError`], never a panic.

use bytes::{BufMut, Bytes, BytesMut};
use serde::Serialize;
use sim::env::{ResetInfo, StepInfo};

use super::Actions;
use crate::error::ApiError;
use crate::registry::BatchItem;

/// Magic of a step request.
pub const REQUEST_MAGIC: &[u8; 4] = b"ASB1";
/// Magic of a response.
pub const RESPONSE_MAGIC: &[u8; 4] = b"ASR1";
/// Request flag: autoreset.
pub const FLAG_AUTORESET: u32 = 1;
/// Columns of the `infos` block, in order.
pub const INFO_FIELDS: [&str; 10] = [
    "distance", "phi_u", "phi_d", "phi_r", "bonus", "success", "step", "time", "clipped",
    "diverged",
];

/// A decoded `POST /batch/step` body.
#[derive(Debug, Clone)]
pub struct StepRequest {
    /// Environment ids.
    pub ids: Vec<u64>,
    /// `n x d` actions (as f64).
    pub actions: Actions,
    /// Flag bit 0.
    pub autoreset: bool,
}

fn u32_at(b: &[u8], at: usize) -> u32 {
    // Callers have checked the length.
    u32::from_le_bytes([b[at], b[at + 1], b[at + 2], b[at + 3]])
}

/// Decode a step request (see the module docs for the layout).
pub fn decode_step(body: &[u8]) -> Result<StepRequest, ApiError> {
    if body.len() < 16 {
        return Err(ApiError::bad_request(format!(
            "binary batch: {} bytes is shorter than the 16-byte header",
            body.len()
        )));
    }
    if &body[0..4] != REQUEST_MAGIC {
        return Err(ApiError::bad_request(
            "binary batch: wrong magic (expected `ASB1`)",
        ));
    }
    let n = u32_at(body, 4) as u128;
    let d = u32_at(body, 8) as u128;
    let flags = u32_at(body, 12);
    if flags & !FLAG_AUTORESET != 0 {
        return Err(ApiError::unprocessable(
            "flags",
            format!(
                "binary batch: reserved flag bits set (flags = {flags:#x}; only bit 0 is defined)"
            ),
        ));
    }
    // In u128 nothing here can overflow.
    let expected = 16 + 8 * n + 4 * n * d;
    if body.len() as u128 != expected {
        return Err(ApiError::bad_request(format!(
            "binary batch: n = {n}, d = {d} needs exactly {expected} bytes, got {}",
            body.len()
        )));
    }
    let (n, d) = (n as usize, d as usize);
    let ids = body[16..16 + 8 * n]
        .chunks_exact(8)
        .map(|c| u64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]]))
        .collect();
    let data = body[16 + 8 * n..]
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]) as f64)
        .collect();
    Ok(StepRequest {
        ids,
        actions: Actions::Flat {
            data,
            dim: d,
            rows: n,
        },
        autoreset: flags & FLAG_AUTORESET != 0,
    })
}

/// Encode a step request (for clients and tests).
pub fn encode_step_request(ids: &[u64], actions: &[f32], dim: usize, autoreset: bool) -> Bytes {
    let mut b = BytesMut::with_capacity(16 + 8 * ids.len() + 4 * actions.len());
    b.put_slice(REQUEST_MAGIC);
    b.put_u32_le(ids.len() as u32);
    b.put_u32_le(dim as u32);
    b.put_u32_le(if autoreset { FLAG_AUTORESET } else { 0 });
    ids.iter().for_each(|id| b.put_u64_le(*id));
    actions.iter().for_each(|a| b.put_f32_le(*a));
    b.freeze()
}

/// The response's JSON header.
#[derive(Debug, Serialize)]
struct Header<'a> {
    n: usize,
    obs_dim: usize,
    info_fields: &'a [&'a str],
    #[serde(rename = "final")]
    finals: &'a [usize],
}

fn step_info_row(i: &StepInfo) -> [f64; 10] {
    let b = |x: bool| if x { 1.0 } else { 0.0 };
    [
        i.distance,
        i.phi_u,
        i.phi_d,
        i.phi_r,
        i.bonus,
        b(i.success),
        i.step as f64,
        i.time,
        i.clipped as f64,
        b(i.diverged()),
    ]
}

fn reset_info_row(i: &ResetInfo) -> [f64; 10] {
    let mut row = [0.0; 10];
    row[0] = i.distance;
    row
}

/// One row of a response.
struct Row<'a> {
    observation: &'a [f32],
    reward: f64,
    terminated: bool,
    truncated: bool,
    info: [f64; 10],
    /// The ended episode's last observation and info (autoreset).
    last: Option<(&'a [f32], [f64; 10])>,
}

fn encode(rows: &[Row<'_>]) -> Result<Bytes, ApiError> {
    let n = rows.len();
    let k = rows.first().map(|r| r.observation.len()).unwrap_or(0);
    if let Some(i) = rows.iter().position(|r| r.observation.len() != k) {
        return Err(ApiError::unprocessable(
            "ids",
            format!(
                "a binary response needs one observation size: ids[0] has {k}, ids[{i}] has {}",
                rows[i].observation.len()
            ),
        ));
    }
    let finals: Vec<usize> = (0..n).filter(|i| rows[*i].last.is_some()).collect();
    let m = finals.len();
    let f = INFO_FIELDS.len();
    let header = serde_json::to_vec(&Header {
        n,
        obs_dim: k,
        info_fields: &INFO_FIELDS,
        finals: &finals,
    })
    .map_err(|e| ApiError::internal(format!("binary header: {e}")))?;
    let h = (header.len() + 8).next_multiple_of(8) - 8;
    let body = 8 + h + 4 * n * k + 8 * n + 2 * n;
    let padded = body.next_multiple_of(8);
    let total = padded + 8 * n * f + 4 * m * k + 8 * m * f;
    let mut b = BytesMut::with_capacity(total);
    b.put_slice(RESPONSE_MAGIC);
    b.put_u32_le(h as u32);
    b.put_slice(&header);
    b.put_bytes(b' ', h - header.len());
    rows.iter()
        .for_each(|r| r.observation.iter().for_each(|x| b.put_f32_le(*x)));
    rows.iter().for_each(|r| b.put_f64_le(r.reward));
    rows.iter().for_each(|r| b.put_u8(r.terminated as u8));
    rows.iter().for_each(|r| b.put_u8(r.truncated as u8));
    b.put_bytes(0, padded - body);
    rows.iter()
        .for_each(|r| r.info.iter().for_each(|x| b.put_f64_le(*x)));
    for r in rows {
        if let Some((obs, _)) = &r.last {
            obs.iter().for_each(|x| b.put_f32_le(*x));
        }
    }
    for r in rows {
        if let Some((_, info)) = &r.last {
            info.iter().for_each(|x| b.put_f64_le(*x));
        }
    }
    debug_assert_eq!(b.len(), total);
    Ok(b.freeze())
}

/// Encode the results of a batch step.
pub fn encode_step_response(items: &[BatchItem]) -> Result<Bytes, ApiError> {
    let rows: Vec<Row<'_>> = items
        .iter()
        .map(|it| {
            let t = &it.transition;
            match &it.reset {
                None => Row {
                    observation: &t.observation,
                    reward: t.reward,
                    terminated: t.terminated,
                    truncated: t.truncated,
                    info: step_info_row(&t.info),
                    last: None,
                },
                Some((obs, info)) => Row {
                    observation: obs,
                    reward: t.reward,
                    terminated: t.terminated,
                    truncated: t.truncated,
                    info: reset_info_row(info),
                    last: Some((&t.observation, step_info_row(&t.info))),
                },
            }
        })
        .collect();
    encode(&rows)
}

/// Encode the results of a batch reset.
pub fn encode_reset_response(items: &[(Vec<f32>, ResetInfo)]) -> Result<Bytes, ApiError> {
    let rows: Vec<Row<'_>> = items
        .iter()
        .map(|(obs, info)| Row {
            observation: obs,
            reward: 0.0,
            terminated: false,
            truncated: false,
            info: reset_info_row(info),
            last: None,
        })
        .collect();
    encode(&rows)
}

/// A decoded response (for clients and tests).
#[derive(Debug, Clone, PartialEq)]
pub struct Response {
    /// Rows.
    pub n: usize,
    /// Observation size.
    pub obs_dim: usize,
    /// Names of the info columns.
    pub info_fields: Vec<String>,
    /// Positions whose episode ended and was reset.
    pub finals: Vec<usize>,
    /// `n * obs_dim`.
    pub observations: Vec<f32>,
    /// `n`.
    pub rewards: Vec<f64>,
    /// `n`.
    pub terminated: Vec<bool>,
    /// `n`.
    pub truncated: Vec<bool>,
    /// `n * info_fields.len()`.
    pub infos: Vec<f64>,
    /// `finals.len() * obs_dim`.
    pub final_observations: Vec<f32>,
    /// `finals.len() * info_fields.len()`.
    pub final_infos: Vec<f64>,
}

/// Decode a response; `None` when it is malformed.
pub fn decode_response(b: &[u8]) -> Option<Response> {
    #[derive(serde::Deserialize)]
    struct H {
        n: usize,
        obs_dim: usize,
        info_fields: Vec<String>,
        #[serde(rename = "final")]
        finals: Vec<usize>,
    }
    if b.len() < 8 || &b[0..4] != RESPONSE_MAGIC {
        return None;
    }
    let h = u32_at(b, 4) as usize;
    let head: H = serde_json::from_slice(b.get(8..8 + h)?).ok()?;
    let (n, k, f, m) = (
        head.n,
        head.obs_dim,
        head.info_fields.len(),
        head.finals.len(),
    );
    let mut at = 8 + h;
    let mut take = |len: usize| -> Option<&[u8]> {
        let s = b.get(at..at + len)?;
        at += len;
        Some(s)
    };
    let f32s = |s: &[u8]| -> Vec<f32> {
        s.chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect()
    };
    let f64s = |s: &[u8]| -> Vec<f64> {
        s.chunks_exact(8)
            .map(|c| f64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]]))
            .collect()
    };
    let observations = f32s(take(4 * n * k)?);
    let rewards = f64s(take(8 * n)?);
    let terminated = take(n)?.iter().map(|x| *x != 0).collect();
    let truncated = take(n)?.iter().map(|x| *x != 0).collect();
    let pad = (8 + h + 4 * n * k + 10 * n).next_multiple_of(8) - (8 + h + 4 * n * k + 10 * n);
    take(pad)?;
    let infos = f64s(take(8 * n * f)?);
    let final_observations = f32s(take(4 * m * k)?);
    let final_infos = f64s(take(8 * m * f)?);
    if at != b.len() {
        return None;
    }
    Some(Response {
        n,
        obs_dim: k,
        info_fields: head.info_fields,
        finals: head.finals,
        observations,
        rewards,
        terminated,
        truncated,
        infos,
        final_observations,
        final_infos,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use axum::http::StatusCode;

    #[test]
    fn request_round_trip() {
        let body = encode_step_request(&[3, 9], &[0.0, 0.5, 1.0, 0.25], 2, true);
        let r = decode_step(&body).expect("valid");
        assert_eq!(r.ids, vec![3, 9]);
        assert!(r.autoreset);
        assert_eq!(r.actions.row(1), &[1.0, 0.25]);
    }

    #[test]
    fn malformed_requests_are_errors_not_panics() {
        let good = encode_step_request(&[1], &[0.5; 6], 6, false).to_vec();
        assert_eq!(
            decode_step(&good[..10]).expect_err("short").status(),
            StatusCode::BAD_REQUEST
        );
        let mut bad = good.clone();
        bad[0] = b'X';
        assert_eq!(
            decode_step(&bad).expect_err("magic").status(),
            StatusCode::BAD_REQUEST
        );
        let mut bad = good.clone();
        bad[12] = 2;
        let e = decode_step(&bad).expect_err("flags");
        assert_eq!(e.status(), StatusCode::UNPROCESSABLE_ENTITY);
        assert_eq!(e.field(), Some("flags"));
        let mut bad = good.clone();
        bad.push(0);
        assert_eq!(
            decode_step(&bad).expect_err("long").status(),
            StatusCode::BAD_REQUEST
        );
        // Huge n and d must not allocate or overflow.
        let mut bad = good.clone();
        bad[4..8].copy_from_slice(&u32::MAX.to_le_bytes());
        bad[8..12].copy_from_slice(&u32::MAX.to_le_bytes());
        assert_eq!(
            decode_step(&bad).expect_err("huge").status(),
            StatusCode::BAD_REQUEST
        );
    }

    #[test]
    fn every_prefix_of_a_request_is_handled() {
        let good = encode_step_request(&[1, 2], &[0.5; 12], 6, true).to_vec();
        for len in 0..good.len() {
            assert!(decode_step(&good[..len]).is_err());
        }
    }

    #[test]
    fn response_layout_is_aligned_and_decodes() {
        let resets = vec![
            (
                vec![1.0f32, 2.0, 3.0],
                ResetInfo {
                    seed: None,
                    target: sim::env::Target::Point { position: [0.0; 3] },
                    distance: 0.5,
                    unit: sim::env::DistanceUnit::Metres,
                    holdable: None,
                },
            );
            3
        ];
        let b = encode_reset_response(&resets).expect("same size");
        let h = u32::from_le_bytes([b[4], b[5], b[6], b[7]]) as usize;
        assert_eq!((8 + h) % 8, 0);
        let r = decode_response(&b).expect("decodes");
        assert_eq!(r.n, 3);
        assert_eq!(r.obs_dim, 3);
        assert_eq!(r.observations[3..6], [1.0, 2.0, 3.0]);
        assert_eq!(r.infos[10], 0.5);
        assert!(r.finals.is_empty());
    }
}
