//! A one-slot channel that keeps the newest value: the producer never blocks and never queues
//! stale frames; the consumer takes the newest and is told how many it missed.

use std::sync::{Condvar, Mutex};

struct Slot<T> {
    value: Option<T>,
    closed: bool,
    dropped: u64,
    put_count: u64,
    last_put_t: Option<f64>,
}

pub struct Latest<T> {
    slot: Mutex<Slot<T>>,
    ready: Condvar,
}

impl<T> Default for Latest<T> {
    fn default() -> Self {
        Self::new()
    }
}

impl<T> Latest<T> {
    pub fn new() -> Self {
        Self {
            slot: Mutex::new(Slot {
                value: None,
                closed: false,
                dropped: 0,
                put_count: 0,
                last_put_t: None,
            }),
            ready: Condvar::new(),
        }
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Slot<T>> {
        // A panicked holder cannot leave the slot inconsistent: take it as it is.
        self.slot.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Replace the value (an untaken one is dropped and counted). `t`: when it was produced.
    pub fn put(&self, t: f64, v: T) {
        let mut s = self.lock();
        if s.value.replace(v).is_some() {
            s.dropped += 1;
        }
        s.put_count += 1;
        s.last_put_t = Some(t);
        self.ready.notify_one();
    }

    /// Wait for a value; `None` once closed.
    pub fn take_blocking(&self) -> Option<T> {
        let mut s = self.lock();
        loop {
            if let Some(v) = s.value.take() {
                return Some(v);
            }
            if s.closed {
                return None;
            }
            s = self.ready.wait(s).unwrap_or_else(|e| e.into_inner());
        }
    }

    pub fn close(&self) {
        self.lock().closed = true;
        self.ready.notify_all();
    }

    pub fn is_closed(&self) -> bool {
        self.lock().closed
    }

    /// Values replaced before anyone took them.
    pub fn dropped(&self) -> u64 {
        self.lock().dropped
    }

    pub fn put_count(&self) -> u64 {
        self.lock().put_count
    }

    pub fn last_put_t(&self) -> Option<f64> {
        self.lock().last_put_t
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Arc;

    #[test]
    fn keeps_the_newest_and_counts_the_rest() {
        let l = Latest::new();
        l.put(0.0, 1);
        l.put(0.1, 2);
        l.put(0.2, 3);
        assert_eq!(l.take_blocking(), Some(3));
        assert_eq!(l.dropped(), 2);
        assert_eq!(l.last_put_t(), Some(0.2));
        let l = Arc::new(l);
        let c = l.clone();
        let h = std::thread::spawn(move || c.take_blocking());
        l.put(0.3, 4);
        assert_eq!(h.join().unwrap(), Some(4));
        l.close();
        assert_eq!(l.take_blocking(), None);
    }
}
