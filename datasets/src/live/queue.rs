//! The newest-frame-wins slot between a producer (capture) and a consumer (processing, control).
//!
//! The slot holds at most one item. [`LatestSlot::put`] replaces an item the consumer has not
//! taken yet (that item is dropped and counted), so [`LatestSlot::take`] always returns the
//! newest item available: a control loop slower than its camera never works on a stale frame.
//! Closing the slot says why the stream ended: [`Closed::Finished`] (end of a file; a pending
//! item is still delivered first) or [`Closed::Failed`] (the source broke; a pending item is
//! dropped, the consumer sees the failure at once).

use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::time::{Duration, Instant};

/// Why a slot was closed.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Closed {
    /// The stream ended normally (end of a file, stop asked).
    Finished,
    /// The source or a stage failed; the one-line reason.
    Failed(String),
}

/// What [`LatestSlot::take`] returns.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Take<T> {
    /// The newest item.
    Item(T),
    /// The stream ended normally and every item was taken.
    Finished,
    /// The stream failed (pending items are dropped).
    Failed(String),
}

/// Counts of a slot.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
pub struct SlotStats {
    /// Items put.
    pub put: u64,
    /// Items taken by the consumer.
    pub taken: u64,
    /// Items replaced by a newer one before being taken (or discarded by a failure).
    pub dropped: u64,
}

struct State<T> {
    item: Option<T>,
    closed: Option<Closed>,
    stats: SlotStats,
}

struct Shared<T> {
    state: Mutex<State<T>>,
    ready: Condvar,
}

/// A one-item, newest-wins hand-over between threads. Clones share the slot.
pub struct LatestSlot<T> {
    shared: Arc<Shared<T>>,
}

impl<T> Clone for LatestSlot<T> {
    fn clone(&self) -> Self {
        Self {
            shared: Arc::clone(&self.shared),
        }
    }
}

impl<T> Default for LatestSlot<T> {
    fn default() -> Self {
        Self::new()
    }
}

impl<T> LatestSlot<T> {
    /// An empty, open slot.
    pub fn new() -> Self {
        Self {
            shared: Arc::new(Shared {
                state: Mutex::new(State {
                    item: None,
                    closed: None,
                    stats: SlotStats::default(),
                }),
                ready: Condvar::new(),
            }),
        }
    }

    fn lock(&self) -> MutexGuard<'_, State<T>> {
        // A panic of another holder leaves consistent data (every update is one assignment).
        self.shared
            .state
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner())
    }

    /// Offer a new item; an item not taken yet is dropped (counted). Returns `false` (and drops
    /// `item`) when the slot is closed.
    pub fn put(&self, item: T) -> bool {
        let mut s = self.lock();
        if s.closed.is_some() {
            return false;
        }
        s.stats.put += 1;
        if s.item.replace(item).is_some() {
            s.stats.dropped += 1;
        }
        drop(s);
        self.shared.ready.notify_all();
        true
    }

    /// Close the slot (the first close wins). A failure discards the pending item.
    pub fn close(&self, why: Closed) {
        let mut s = self.lock();
        if s.closed.is_some() {
            return;
        }
        if matches!(why, Closed::Failed(_)) && s.item.take().is_some() {
            s.stats.dropped += 1;
        }
        s.closed = Some(why);
        drop(s);
        self.shared.ready.notify_all();
    }

    /// Whether the slot was closed.
    pub fn is_closed(&self) -> bool {
        self.lock().closed.is_some()
    }

    fn take_ready(s: &mut State<T>) -> Option<Take<T>> {
        if let Some(Closed::Failed(why)) = &s.closed {
            return Some(Take::Failed(why.clone()));
        }
        if let Some(item) = s.item.take() {
            s.stats.taken += 1;
            return Some(Take::Item(item));
        }
        match &s.closed {
            Some(Closed::Finished) => Some(Take::Finished),
            _ => None,
        }
    }

    /// The newest item, waiting for one; or why the stream ended.
    pub fn take(&self) -> Take<T> {
        let mut s = self.lock();
        loop {
            if let Some(t) = Self::take_ready(&mut s) {
                return t;
            }
            s = self
                .shared
                .ready
                .wait(s)
                .unwrap_or_else(|poisoned| poisoned.into_inner());
        }
    }

    /// Like [`Self::take`], giving up after `timeout` (`None`: nothing came).
    pub fn take_timeout(&self, timeout: Duration) -> Option<Take<T>> {
        let deadline = Instant::now() + timeout;
        let mut s = self.lock();
        loop {
            if let Some(t) = Self::take_ready(&mut s) {
                return Some(t);
            }
            let now = Instant::now();
            if now >= deadline {
                return None;
            }
            s = self
                .shared
                .ready
                .wait_timeout(s, deadline - now)
                .unwrap_or_else(|poisoned| poisoned.into_inner())
                .0;
        }
    }

    /// The item if one is ready, without waiting.
    pub fn try_take(&self) -> Option<Take<T>> {
        Self::take_ready(&mut self.lock())
    }

    /// The counts so far.
    pub fn stats(&self) -> SlotStats {
        self.lock().stats
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn newest_wins_and_drops_are_counted() {
        let slot = LatestSlot::new();
        assert_eq!(slot.try_take(), None);
        slot.put(1);
        slot.put(2);
        slot.put(3);
        assert_eq!(slot.take(), Take::Item(3));
        assert_eq!(
            slot.stats(),
            SlotStats {
                put: 3,
                taken: 1,
                dropped: 2
            }
        );
        slot.put(4);
        slot.close(Closed::Finished);
        assert!(!slot.put(5), "closed slots refuse items");
        assert_eq!(
            slot.take(),
            Take::Item(4),
            "finished: the pending item comes first"
        );
        assert_eq!(slot.take(), Take::Finished);
    }

    #[test]
    fn a_failure_discards_the_pending_item() {
        let slot = LatestSlot::new();
        slot.put(1);
        slot.close(Closed::Failed("camera gone".into()));
        slot.close(Closed::Finished);
        assert_eq!(slot.take(), Take::Failed("camera gone".into()));
        assert_eq!(slot.stats().dropped, 1);
        assert_eq!(
            slot.take_timeout(Duration::from_millis(1)),
            Some(Take::Failed("camera gone".into()))
        );
    }

    /// A random interleaving of puts and takes (seeded): every take returns the newest item put
    /// so far, and put = taken + dropped + pending at every step (brute-force bookkeeping).
    #[test]
    fn random_schedules_never_return_stale_items() {
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let slot = LatestSlot::new();
        let (mut newest, mut pending, mut last_taken) = (None::<u64>, false, None::<u64>);
        for k in 0..5000u64 {
            if rng.gen_bool(0.7) {
                slot.put(k);
                newest = Some(k);
                pending = true;
            } else {
                match slot.try_take() {
                    Some(Take::Item(v)) => {
                        assert_eq!(Some(v), newest, "stale item");
                        assert!(last_taken.is_none_or(|l| v > l));
                        last_taken = Some(v);
                        pending = false;
                    }
                    None => assert!(!pending),
                    other => panic!("{other:?}"),
                }
            }
            let s = slot.stats();
            assert_eq!(s.put, s.taken + s.dropped + u64::from(pending));
        }
    }
}
