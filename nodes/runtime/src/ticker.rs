//! A periodic clock on a dedicated thread with absolute deadlines, for the realtime plant.
//! tokio and std timers round to about 1 ms, far too coarse for 500 Hz: the thread sleeps until
//! shortly before each deadline, then spins to it, and never accumulates drift (deadline k is
//! start + k·period, whatever happened before).

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// How long before a deadline the thread stops sleeping and spins.
const SPIN: Duration = Duration::from_micros(50);

/// A running ticker; dropping it stops the thread.
#[derive(Debug)]
pub struct Ticker {
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl Ticker {
    /// Call `on_tick(k, lateness)` at start + k·period for k = 1, 2, … until stopped or until it
    /// returns false. `lateness` is how far past its deadline tick k was delivered.
    pub fn start(period: Duration, mut on_tick: impl FnMut(u64, Duration) -> bool + Send + 'static) -> Self {
        let stop = Arc::new(AtomicBool::new(false));
        let flag = stop.clone();
        let thread = std::thread::Builder::new()
            .name("ticker".into())
            .spawn(move || {
                raise_priority();
                let start = Instant::now();
                let mut k: u64 = 0;
                while !flag.load(Ordering::Relaxed) {
                    k += 1;
                    let deadline = start + period * k as u32;
                    let now = Instant::now();
                    if deadline > now + SPIN {
                        std::thread::sleep(deadline - now - SPIN);
                    }
                    while Instant::now() < deadline {
                        std::hint::spin_loop();
                    }
                    let lateness = Instant::now() - deadline;
                    if !on_tick(k, lateness) {
                        break;
                    }
                }
            })
            .expect("cannot start the ticker thread");
        Self { stop, thread: Some(thread) }
    }

    pub fn stop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }
}

impl Drop for Ticker {
    fn drop(&mut self) {
        self.stop();
    }
}

/// Ask for realtime scheduling (SCHED_FIFO) for the calling thread: a 500 Hz clock must not wait
/// for the scheduler behind ordinary threads. Needs root or an rtprio limit; without it the thread
/// keeps the normal policy (logged once), and the lateness shows in the plant's /diagnostics.
pub fn raise_priority() {
    use thread_priority::{
        RealtimeThreadSchedulePolicy, ThreadPriority, ThreadSchedulePolicy, set_thread_priority_and_policy, thread_native_id,
    };
    let policy = ThreadSchedulePolicy::Realtime(RealtimeThreadSchedulePolicy::Fifo);
    let priority = ThreadPriority::Crossplatform(50u8.try_into().expect("50 is a valid priority"));
    if let Err(e) = set_thread_priority_and_policy(thread_native_id(), priority, policy) {
        static ONCE: std::sync::Once = std::sync::Once::new();
        ONCE.call_once(|| {
            tracing::warn!(
                "no realtime scheduling for the loop thread ({e:?}): running at normal priority. Grant it with an rtprio limit \
                 (`@realtime - rtprio 60` in /etc/security/limits.conf) or CAP_SYS_NICE (`setcap cap_sys_nice+ep furuta`); \
                 README \"Realtime on the lab PC\""
            )
        });
    }
}

/// Make the calling thread fit to run a 500 Hz loop: SCHED_FIFO (see [`raise_priority`]) and the
/// process's memory locked in RAM (`mlockall`, current and future pages), so that neither the
/// scheduler nor a page fault stalls a sample. Where the OS does not allow it (no root, no rtprio or
/// memlock limit) the loop runs anyway, with one warning saying how to grant it; its lateness then
/// shows on /diagnostics and in `furuta bench soak`.
pub fn prepare_loop_thread() {
    raise_priority();
    static LOCKED: std::sync::Once = std::sync::Once::new();
    LOCKED.call_once(|| {
        use nix::sys::mman::{MlockAllFlags, mlockall};
        match mlockall(MlockAllFlags::MCL_CURRENT | MlockAllFlags::MCL_FUTURE) {
            Ok(()) => tracing::info!("loop process memory locked (mlockall)"),
            Err(e) => tracing::warn!(
                "cannot lock the loop's memory ({e}): page faults may stall samples. Grant it with `ulimit -l unlimited` \
                 (or `memlock` in /etc/security/limits.conf) or CAP_IPC_LOCK; README \"Realtime on the lab PC\""
            ),
        }
    });
}

/// Percentile of a sample (nearest rank), for timing reports.
pub fn percentile(values: &mut [f64], p: f64) -> f64 {
    if values.is_empty() {
        return 0.0;
    }
    values.sort_by(f64::total_cmp);
    let rank = ((p / 100.0) * values.len() as f64).ceil().max(1.0) as usize - 1;
    values[rank.min(values.len() - 1)]
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Mutex;

    #[test]
    fn ticks_follow_absolute_deadlines_without_drift() {
        let times = Arc::new(Mutex::new(Vec::new()));
        let sink = times.clone();
        let start = Instant::now();
        let mut ticker = Ticker::start(Duration::from_millis(2), move |k, _| {
            sink.lock().unwrap().push(Instant::now());
            k < 100
        });
        std::thread::sleep(Duration::from_millis(400));
        ticker.stop();
        let times = times.lock().unwrap();
        assert_eq!(times.len(), 100, "stopped when the callback said so");
        // Tick k is never early: it waits for start + k·period (its timing is measured by the
        // realtime benchmark, not asserted here).
        for (k, t) in times.iter().enumerate() {
            assert!(*t - start >= Duration::from_millis(2 * (k as u64 + 1)), "tick {} early", k + 1);
        }
    }

    #[test]
    fn percentile_is_nearest_rank() {
        let mut v: Vec<f64> = (1..=100).map(f64::from).collect();
        assert_eq!(percentile(&mut v, 50.0), 50.0);
        assert_eq!(percentile(&mut v, 99.0), 99.0);
        assert_eq!(percentile(&mut v, 100.0), 100.0);
        assert_eq!(percentile(&mut [], 50.0), 0.0);
    }
}
