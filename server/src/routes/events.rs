//! `GET /envs/{id}/events`: one environment's state as a live stream of server-sent events, for
//! the viewer (`/viewer`) and anyone else who wants to watch a trainer at work.
//!
//! Nothing pushes: the stream polls the environment's step and episode counters (lock-free) a
//! few tens of times per second and, when they changed, takes the environment's lock just long
//! enough to copy a snapshot (on the blocking pool). Watching does not count as using an
//! environment, so a watched environment still expires when nobody steps it. Events:
//!
//! - `frame`: a [`Frame`] (JSON), sent at once and then whenever a step, reset or state change
//!   happened (at most `fps` per second);
//! - `end`: `{"reason": "deleted" | "shutdown" | "error", "detail"?}`, the last event;
//! - comments (`: keep-alive`) every 15 s while nothing happens.

use std::convert::Infallible;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use axum::extract::State;
use axum::http::Uri;
use axum::response::sse::{Event, KeepAlive, Sse};
use axum::routing::get;
use axum::{Extension, Router};
use futures_util::stream::{self, Stream};
use serde::Serialize;
use sim::env::{StateSnapshot, StepInfo, TargetState};
use sim::model::{BodyKind, Side};

use super::{blocking, EnvId};
use crate::auth::Caller;
use crate::error::ApiError;
use crate::registry::LastStep;
use crate::AppState;

/// Frames per second when the request gives no `fps`.
pub const DEFAULT_FPS: u32 = 30;
/// Most frames per second a stream sends.
pub const MAX_FPS: u32 = 60;
/// How often an unchanged environment is re-read anyway (to see `PUT /envs/{id}/state`).
const REFRESH: Duration = Duration::from_secs(1);
/// Reconnection delay the stream asks browsers to use.
const RETRY: Duration = Duration::from_secs(2);

/// The routes of this file.
pub fn router() -> Router<AppState> {
    Router::new().route("/envs/{id}/events", get(events))
}

/// Set when the server shuts down: open streams then end, so a graceful shutdown does not wait
/// for watchers that never hang up. [`crate::serve`] installs one as an extension.
#[derive(Debug, Clone, Default)]
pub struct StreamStop(Arc<AtomicBool>);

impl StreamStop {
    /// End every stream that holds this (within one poll period).
    pub fn stop(&self) {
        self.0.store(true, Ordering::Relaxed);
    }

    fn stopped(&self) -> bool {
        self.0.load(Ordering::Relaxed)
    }
}

/// One event-stream frame: the state snapshot (numbers rounded for the screen: positions to
/// 10 um, quaternions and activations to 1e-6) with the environment's counters and what its
/// last step reported. Replay files (`server/viewer/REPLAY.md`) use the same shape.
#[derive(Debug, Clone, Serialize)]
pub struct Frame {
    /// Environment id.
    pub env: u64,
    /// Model name.
    pub model: String,
    /// Episodes started so far (1 after creation; +1 per reset).
    pub episode: u64,
    /// Steps since creation.
    pub total_steps: u64,
    /// Steps in this episode.
    pub step: u32,
    /// Simulated time since reset, s.
    pub time: f64,
    /// The simulation diverged.
    pub diverged: bool,
    /// Every body's pose.
    pub bodies: Vec<FrameBody>,
    /// The target and the target orientations (spine: L1..L5).
    pub target: TargetState,
    /// Every muscle, in action order.
    pub muscles: Vec<FrameMuscle>,
    /// Reward of the step that led here (`None` right after a reset).
    pub reward: Option<f64>,
    /// That step ended the episode by success.
    pub terminated: bool,
    /// That step cut the episode (step limit, divergence).
    pub truncated: bool,
    /// That step's info (distance, reward terms, ...).
    pub info: Option<StepInfo>,
}

/// A body in a [`Frame`].
#[derive(Debug, Clone, Serialize)]
pub struct FrameBody {
    /// Name.
    pub name: String,
    /// Fixed, dynamic or kinematic.
    pub kind: Option<BodyKind>,
    /// Origin, world, m.
    pub position: [f64; 3],
    /// Orientation (w, x, y, z).
    pub orientation: [f64; 4],
}

/// A muscle in a [`Frame`].
#[derive(Debug, Clone, Serialize)]
pub struct FrameMuscle {
    /// Name.
    pub name: String,
    /// Group.
    pub group: String,
    /// Side.
    pub side: Side,
    /// Excitation of the last step.
    pub excitation: f64,
    /// Activation.
    pub activation: f64,
    /// Tendon force, N.
    pub force: f64,
    /// World path points, m.
    pub path: Vec<[f64; 3]>,
}

fn round(x: f64, scale: f64) -> f64 {
    (x * scale).round() / scale
}

fn round3(v: [f64; 3], scale: f64) -> [f64; 3] {
    v.map(|x| round(x, scale))
}

impl Frame {
    /// The frame of a snapshot; `last` is attached only when it is the step the snapshot shows.
    pub fn new(
        env: u64,
        episode: u64,
        total_steps: u64,
        s: StateSnapshot,
        last: Option<LastStep>,
    ) -> Frame {
        let last = last.filter(|l| s.step > 0 && l.info.step == s.step);
        Frame {
            env,
            model: s.model,
            episode,
            total_steps,
            step: s.step,
            time: round(s.time, 1e9),
            diverged: s.diverged,
            bodies: s
                .bodies
                .into_iter()
                .map(|b| FrameBody {
                    name: b.name,
                    kind: b.kind,
                    position: round3(b.position, 1e5),
                    orientation: b.orientation.map(|x| round(x, 1e6)),
                })
                .collect(),
            target: s.target,
            muscles: s
                .muscles
                .into_iter()
                .map(|m| FrameMuscle {
                    name: m.name,
                    group: m.group,
                    side: m.side,
                    excitation: round(m.excitation, 1e6),
                    activation: round(m.activation, 1e6),
                    force: round(m.force, 1e3),
                    path: m.path.into_iter().map(|p| round3(p, 1e5)).collect(),
                })
                .collect(),
            reward: last.as_ref().map(|l| l.reward),
            terminated: last.as_ref().is_some_and(|l| l.terminated),
            truncated: last.as_ref().is_some_and(|l| l.truncated),
            info: last.map(|l| l.info),
        }
    }

    /// What tells two frames of one episode apart when the counters did not move.
    fn pose_key(&self) -> Vec<f64> {
        let mut k = vec![self.time];
        for b in &self.bodies {
            k.extend_from_slice(&b.position);
            k.extend_from_slice(&b.orientation);
        }
        k
    }
}

/// The `fps` query parameter, clamped to 1..=MAX_FPS.
fn fps_of(uri: &Uri) -> Result<u32, ApiError> {
    let Some(q) = uri.query() else {
        return Ok(DEFAULT_FPS);
    };
    match form_urlencoded::parse(q.as_bytes()).find(|(k, _)| k == "fps") {
        None => Ok(DEFAULT_FPS),
        Some((_, v)) => v
            .parse::<u32>()
            .map(|f| f.clamp(1, MAX_FPS))
            .map_err(|_| ApiError::bad_request(format!("fps: `{v}` is not a positive integer"))),
    }
}

struct Watch {
    state: AppState,
    id: u64,
    caller: Caller,
    tick: tokio::time::Interval,
    stop: Option<StreamStop>,
    /// (total steps, episodes) of the last frame sent.
    sent: Option<(u64, u64)>,
    sent_pose: Vec<f64>,
    /// The counters of the last frame sent without its step's info (read again once).
    retried: Option<(u64, u64)>,
    checked: Instant,
    first: bool,
    done: bool,
}

fn end_event(reason: &str, detail: Option<String>) -> Event {
    let body = serde_json::json!({ "reason": reason, "detail": detail });
    Event::default().event("end").data(body.to_string())
}

impl Watch {
    /// The next event: a frame when something changed, or the end (then `true`).
    async fn next(&mut self) -> (Event, bool) {
        loop {
            self.tick.tick().await;
            if self.stop.as_ref().is_some_and(StreamStop::stopped) {
                return (end_event("shutdown", None), true);
            }
            let registry = self.state.registry();
            let Some(slot) = registry.peek(self.id).filter(|s| s.visible_to(self.caller)) else {
                let gone = format!("environment {} is gone", self.id);
                return (end_event("deleted", Some(gone)), true);
            };
            let summary = registry.summary(&slot);
            let key = (summary.total_steps, summary.episodes);
            let refresh = self.checked.elapsed() >= REFRESH;
            if self.sent == Some(key) && !refresh {
                continue;
            }
            self.checked = Instant::now();
            let st = self.state.clone();
            let read = blocking(move || st.registry().watch(&slot)).await;
            let (snapshot, last) = match read {
                Ok(r) => r,
                Err(e) => return (end_event("error", Some(e.to_string())), true),
            };
            let frame = Frame::new(self.id, key.1, key.0, snapshot, last);
            let pose = frame.pose_key();
            if self.sent == Some(key) && pose == self.sent_pose {
                continue;
            }
            // A step's counters and info are stored just after its lock is released: a frame
            // read in between shows the step without its info. Read it again at the next tick
            // (once), so the plots get every step's reward terms.
            let incomplete = frame.step > 0 && frame.info.is_none();
            self.sent = if incomplete && self.retried != Some(key) {
                self.retried = Some(key);
                None
            } else {
                Some(key)
            };
            self.sent_pose = pose;
            let data = match serde_json::to_string(&frame) {
                Ok(d) => d,
                Err(e) => {
                    let why = format!("encoding a frame: {e}");
                    return (end_event("error", Some(why)), true);
                }
            };
            let mut event = Event::default().event("frame").data(data);
            if std::mem::take(&mut self.first) {
                event = event.retry(RETRY);
            }
            return (event, false);
        }
    }
}

/// `GET /envs/{id}/events`.
async fn events(
    State(state): State<AppState>,
    EnvId(slot): EnvId,
    caller: Caller,
    uri: Uri,
    stop: Option<Extension<StreamStop>>,
) -> Result<Sse<impl Stream<Item = Result<Event, Infallible>>>, ApiError> {
    let id = slot.id;
    drop(slot);
    let fps = fps_of(&uri)?;
    // 404 now, as a problem, rather than an empty stream (the environment is not marked used
    // when it is there: watching is not using).
    let visible = state
        .registry()
        .peek(id)
        .is_some_and(|s| s.visible_to(caller));
    if !visible {
        state.registry().get_for(id, caller)?;
    }
    let mut tick = tokio::time::interval(Duration::from_secs(1) / fps);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let watch = Watch {
        state,
        id,
        caller,
        tick,
        stop: stop.map(|Extension(s)| s),
        sent: None,
        sent_pose: Vec::new(),
        retried: None,
        checked: Instant::now(),
        first: true,
        done: false,
    };
    let stream = stream::unfold(watch, |mut w| async move {
        if w.done {
            return None;
        }
        let (event, last) = w.next().await;
        w.done = last;
        Some((Ok(event), w))
    });
    Ok(Sse::new(stream).keep_alive(KeepAlive::default()))
}
