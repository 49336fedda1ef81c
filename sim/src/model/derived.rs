//! What is derived from an `Arc<Model>` once and shared by every caller that asks for it with the
//! same model (and key) while one copy is alive: the scaled model of a strength
//! (`strength::shared_with_strength`) and the model's layout (`crate::layout::Layout::shared`).

use std::sync::{Arc, Mutex, Weak};

use super::Model;

/// A cache of values derived from a model and a key `K`, holding both the model and the values
/// weakly (it keeps nothing alive). A model is named by its address, which is unique while it is
/// alive: entries of dropped models are removed before every look-up.
pub(crate) struct DerivedCache<K, V> {
    entries: Mutex<Vec<Entry<K, V>>>,
}

/// A model, the key, and the value derived from them.
type Entry<K, V> = (Weak<Model>, K, Weak<V>);

impl<K: PartialEq, V> DerivedCache<K, V> {
    /// An empty cache (for a `static`).
    pub(crate) const fn new() -> Self {
        Self {
            entries: Mutex::new(Vec::new()),
        }
    }

    /// The value for `model` and `key`: the live one if there is one, else `make()`'s, kept.
    pub(crate) fn get_or_make(
        &self,
        model: &Arc<Model>,
        key: K,
        make: impl FnOnce() -> V,
    ) -> Arc<V> {
        let mut entries = self.entries.lock().unwrap_or_else(|p| p.into_inner());
        entries.retain(|(m, _, v)| m.strong_count() > 0 && v.strong_count() > 0);
        let found = (entries.iter())
            .find(|(m, k, _)| m.as_ptr() == Arc::as_ptr(model) && *k == key)
            .and_then(|(_, _, v)| v.upgrade());
        if let Some(value) = found {
            return value;
        }
        let value = Arc::new(make());
        entries.push((Arc::downgrade(model), key, Arc::downgrade(&value)));
        value
    }
}
