//! Locks that survive a panic. Every agent shares state between a serving loop and driver or
//! stream threads behind a `Mutex`; a thread that panicked while holding it (a driver bug, a
//! failed assertion) poisons it. The state behind it is still the last consistent one (each
//! writer updates it in one assignment), and an agent that stopped serving because of a poisoned
//! lock would leave a rig unanswered, so acr takes the guard regardless. One place for that rule.

use std::sync::{Condvar, Mutex, MutexGuard};
use std::time::Duration;

/// Locks `m`, taking the guard even if another thread panicked while holding it.
pub fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

/// Waits on `changed` for at most `timeout`, as [`Condvar::wait_timeout`], returning the guard
/// even if another thread panicked while holding the lock.
pub fn wait_timeout<'a, T>(changed: &Condvar, guard: MutexGuard<'a, T>, timeout: Duration) -> MutexGuard<'a, T> {
    changed.wait_timeout(guard, timeout).unwrap_or_else(|p| p.into_inner()).0
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Arc;

    #[test]
    fn a_lock_poisoned_by_a_panic_still_gives_the_last_value() {
        let m = Arc::new(Mutex::new(1));
        let m2 = Arc::clone(&m);
        let panicked = std::thread::spawn(move || {
            let mut g = m2.lock().expect("first lock");
            *g = 2;
            panic!("a driver bug");
        })
        .join();
        assert!(panicked.is_err());
        assert!(m.is_poisoned(), "the panic poisons the plain lock");
        assert_eq!(*lock(&m), 2);
        let c = Condvar::new();
        assert_eq!(*wait_timeout(&c, lock(&m), Duration::from_millis(1)), 2);
    }
}
