//! Idle expiry: environments unused for longer than the timeout are removed, and their ids
//! remembered (bounded) so that their owner is told "expired" rather than "no such".

use std::collections::{HashMap, VecDeque};
use std::sync::atomic::Ordering;
use std::sync::TryLockError;
use std::time::Duration;

use super::{Registry, Slot};
use crate::auth::Caller;
use crate::error::ApiError;

/// How many expired ids are remembered (to answer "expired" rather than "no such").
pub(super) const EXPIRED_MEMORY: usize = 65_536;

/// Remembered expired ids (with their owners), oldest first, bounded.
#[derive(Debug, Default)]
pub(super) struct Expired {
    order: VecDeque<u64>,
    owners: HashMap<u64, Caller>,
}

impl Expired {
    fn insert(&mut self, id: u64, owner: Caller) {
        if self.owners.insert(id, owner).is_none() {
            self.order.push_back(id);
            while self.order.len() > EXPIRED_MEMORY {
                if let Some(old) = self.order.pop_front() {
                    self.owners.remove(&old);
                }
            }
        }
    }
}

impl Registry {
    /// The 404 for an id that names no live environment: "expired" (with the timeout) when it
    /// expired and `caller` owned it (or no caller is given), else the plain 404.
    pub(super) fn missing(&self, id: u64, caller: Option<Caller>) -> ApiError {
        let expired_owner = self.expired.lock().owners.get(&id).copied();
        let says_expired = match (expired_owner, caller) {
            (Some(owner), Some(c)) => owner == c,
            (Some(_), None) => true,
            (None, _) => false,
        };
        if says_expired {
            let after = self
                .idle_timeout
                .map(|t| format!(" after {} s without use", t.as_secs_f64()))
                .unwrap_or_default();
            ApiError::NotFound {
                detail: format!("environment {id} expired{after}"),
                field: None,
            }
        } else {
            ApiError::no_env(id)
        }
    }

    /// Remove every environment unused for longer than `timeout` (busy ones are kept); returns
    /// their ids, which are remembered so a later call says "expired".
    pub fn expire_idle(&self, timeout: Duration) -> Vec<u64> {
        let limit = timeout.as_millis() as u64;
        let idle = |s: &Slot, now: u64| {
            now.saturating_sub(s.last_used_ms.load(Ordering::Relaxed)) >= limit
        };
        let now = self.now_ms();
        let candidates: Vec<u64> = self
            .envs
            .read()
            .values()
            .filter(|s| idle(s, now))
            .map(|s| s.id)
            .collect();
        if candidates.is_empty() {
            return candidates;
        }
        let mut removed = Vec::new();
        let mut map = self.envs.write();
        let now = self.now_ms();
        for id in candidates {
            let Some(slot) = map.get(&id) else { continue };
            let busy = matches!(slot.env.try_lock(), Err(TryLockError::WouldBlock));
            if idle(slot, now) && !busy {
                removed.push((id, slot.owner));
                map.remove(&id);
            }
        }
        drop(map);
        let mut expired = self.expired.lock();
        let removed: Vec<u64> = removed
            .into_iter()
            .map(|(id, owner)| {
                expired.insert(id, owner);
                id
            })
            .collect();
        for id in &removed {
            self.stats.expired.fetch_add(1, Ordering::Relaxed);
            tracing::info!(id, "environment expired (idle timeout)");
        }
        removed
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn idle_envs_expire_and_say_so() {
        let reg = Registry::new(8, Some(Duration::from_secs(5)));
        let a = reg.create("point2point", None, None).expect("create");
        assert!(reg.expire_idle(Duration::from_secs(3600)).is_empty());
        assert_eq!(reg.expire_idle(Duration::ZERO), vec![a.id]);
        let e = reg.get(a.id).expect_err("expired");
        assert!(e.to_string().contains("expired"), "{e}");
        let e = reg.get(99).expect_err("never existed");
        assert!(!e.to_string().contains("expired"), "{e}");
    }

    #[test]
    fn expired_memory_is_bounded() {
        let mut e = Expired::default();
        for id in 0..(EXPIRED_MEMORY as u64 + 10) {
            e.insert(id, Caller::ANONYMOUS);
        }
        assert_eq!(e.order.len(), EXPIRED_MEMORY);
        assert_eq!(e.owners.len(), EXPIRED_MEMORY);
        assert!(!e.owners.contains_key(&0));
        assert!(e.owners.contains_key(&(EXPIRED_MEMORY as u64 + 9)));
    }
}
