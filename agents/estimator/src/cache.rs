//! A bounded, thread-safe cache of registered references ([`Reference`]: features, k-d trees,
//! guided-matching pyramid) keyed by the reference hash, evicting the least recently used entry
//! when full. Estimator workers share it behind one `Arc`.

use acr_protocol::sync::lock;
use std::collections::HashMap;
use std::sync::{Arc, Mutex, MutexGuard};

use crate::reference::Reference;

#[derive(Debug)]
struct Entry {
    last_used: u64,
    reference: Arc<Reference>,
}

#[derive(Debug, Default)]
struct Inner {
    clock: u64,
    entries: HashMap<String, Entry>,
}

/// LRU cache of `Arc<Reference>` holding at most `capacity` references.
#[derive(Debug)]
pub struct ReferenceCache {
    capacity: usize,
    inner: Mutex<Inner>,
}

impl ReferenceCache {
    /// A cache for `capacity` references (at least one).
    pub fn new(capacity: usize) -> Self {
        ReferenceCache { capacity: capacity.max(1), inner: Mutex::new(Inner::default()) }
    }

    /// How many references the cache holds at most.
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    // A panic while holding the lock cannot leave the map inconsistent (every update is a single
    // insert or remove), so a poisoned lock is still safe to use.
    fn lock(&self) -> MutexGuard<'_, Inner> {
        lock(&self.inner)
    }

    /// The reference `hash`, marking it most recently used.
    pub fn get(&self, hash: &str) -> Option<Arc<Reference>> {
        let mut inner = self.lock();
        inner.clock += 1;
        let now = inner.clock;
        inner.entries.get_mut(hash).map(|e| {
            e.last_used = now;
            Arc::clone(&e.reference)
        })
    }

    /// Inserts (or replaces) a reference under its own hash, evicting the least recently used
    /// entry if the cache is full. Returns the hash evicted, if any.
    pub fn insert(&self, reference: Arc<Reference>) -> Option<String> {
        let mut inner = self.lock();
        inner.clock += 1;
        let now = inner.clock;
        let mut evicted = None;
        if !inner.entries.contains_key(&reference.hash) && inner.entries.len() >= self.capacity {
            let oldest = inner.entries.iter().min_by_key(|(_, e)| e.last_used).map(|(k, _)| k.clone());
            if let Some(key) = oldest {
                inner.entries.remove(&key);
                evicted = Some(key);
            }
        }
        inner.entries.insert(reference.hash.clone(), Entry { last_used: now, reference });
        evicted
    }

    /// How many references the cache holds.
    pub fn len(&self) -> usize {
        self.lock().entries.len()
    }

    /// Whether the cache holds no reference.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}
