//! The state a driver thread shares with the driver: a mutex whose poisoning is ignored (a
//! panicked protocol thread must not take the caller down with it; the state it guards stays
//! consistent field by field) and the wait of [`crate::robot::SteppedRobot::advance`], common to
//! the RSI and MotoROS drivers.

use std::sync::{Condvar, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use crate::error::{ControlError, Result};

/// Locks `m`, taking the guard of a poisoned mutex as it is.
pub(crate) fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

/// How a driver's `advance` waits.
pub(crate) struct AdvanceWait<'a> {
    /// Controller time to let pass, seconds (checked: finite and >= 0).
    pub dt_s: f64,
    /// The backstop: give up after `4 dt_s` plus this, seconds (controller time may run slower
    /// than the wall clock on a loaded machine, hence the factor).
    pub timeout_s: f64,
    /// Longest single wait on the condition variable (re-checks `done` at least this often).
    pub max_wait: Duration,
    /// Names the wait in the error when the backstop fires.
    pub what: &'a str,
}

impl AdvanceWait<'_> {
    /// Waits on `shared` until `done(state)` says so (`Ok(true)`), `done` fails (link errors), or
    /// the backstop fires ([`ControlError::ControllerSilent`]). `done` is called with the lock
    /// held, first before any wait and then after every notification or timeout.
    pub(crate) fn run<T>(
        &self,
        shared: &(Mutex<T>, Condvar),
        mut done: impl FnMut(&T) -> Result<bool>,
    ) -> Result<()> {
        let dt_s = self.dt_s;
        if !(dt_s.is_finite() && dt_s >= 0.0) {
            return Err(ControlError::InvalidInput {
                what: "time step dt_s".into(),
                problem: format!("{dt_s} must be finite and >= 0"),
            });
        }
        let deadline = Instant::now() + Duration::from_secs_f64(4.0 * dt_s + self.timeout_s);
        let mut g = lock(&shared.0);
        loop {
            if done(&g)? {
                return Ok(());
            }
            let now = Instant::now();
            if now >= deadline {
                return Err(ControlError::ControllerSilent {
                    what: self.what.to_string(),
                    silent_s: 4.0 * dt_s + self.timeout_s,
                });
            }
            g = shared
                .1
                .wait_timeout(g, (deadline - now).min(self.max_wait))
                .map(|r| r.0)
                .unwrap_or_else(|p| p.into_inner().0);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Arc;

    #[test]
    fn waits_for_done_fails_on_bad_steps_and_times_out() {
        let shared = Arc::new((Mutex::new(0u32), Condvar::new()));
        let s2 = Arc::clone(&shared);
        let t = std::thread::spawn(move || {
            for _ in 0..3 {
                std::thread::sleep(Duration::from_millis(2));
                *lock(&s2.0) += 1;
                s2.1.notify_all();
            }
        });
        let w = AdvanceWait {
            dt_s: 0.0,
            timeout_s: 5.0,
            max_wait: Duration::MAX,
            what: "test",
        };
        w.run(&shared, |n| Ok(*n >= 3)).unwrap();
        t.join().unwrap();
        let bad = AdvanceWait {
            dt_s: f64::NAN,
            ..w
        };
        assert!(matches!(
            bad.run(&shared, |_| Ok(true)),
            Err(ControlError::InvalidInput { .. })
        ));
        let short = AdvanceWait {
            dt_s: 0.0,
            timeout_s: 0.01,
            max_wait: Duration::from_millis(1),
            what: "test",
        };
        assert!(matches!(
            short.run(&shared, |_| Ok(false)),
            Err(ControlError::ControllerSilent { .. })
        ));
    }
}
