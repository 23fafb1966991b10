//! The real-time loop: the guided closed loop on the wall clock at 50 Hz.
//!
//! The library loop ([`ClosedLoop::step`]) never reads a clock; this module paces it.
//! Deadlines are absolute, `t_k = t_0 + k · dt`, so an early or late wake-up does not shift
//! the ones after it. Each period the thread sleeps until `spin` (0.5 ms by default) before
//! the deadline — `thread::sleep` on Linux wakes 50-100 µs late when idle and later under
//! load — and then spins on the clock up to the deadline. A deadline missed by more than
//! one period (the plant or the machine stalled) is counted as an overrun and the schedule
//! restarts from now instead of running a burst of catch-up periods.
//!
//! Period jitter is `|(w_k − w_{k−1}) − dt|`, `w_k` the wake-up instants; it is reported as
//! p50 / p99 / max in µs ([`Jitter`]), beside the lateness `w_k − t_k`.
//!
//! The loop thread asks for real-time scheduling first ([`elevate`]: `SCHED_FIFO` at
//! priority 50 on Linux, which needs root or `CAP_SYS_NICE`); the policy it got is reported
//! with the jitter. On a loaded 2-core machine this is what keeps p99 under 1 ms: a
//! `SCHED_OTHER` thread competing with compilers wakes up to several ms late. The thread
//! sleeps for all but `spin` of each period, so it cannot starve the machine.
//!
//! A stop (Ctrl-C) is a guard of the loop: its trip row is logged, the actuator vented (one
//! period of [`PressureCommand::zero(softctl_core::chambers::Channels::THREE)`](softctl_core::PressureCommand::zero(softctl_core::chambers::Channels::THREE))) and the caller
//! flushes its log.

use std::time::{Duration, Instant};

use serde::Serialize;
use softctl_core::Plant;
use softctl_core::control::controller::TrackingController;
use softctl_core::runtime::closed_loop::{ClosedLoop, LoopRow, RunError, Status};

/// Asks for `SCHED_FIFO` priority 50 for the calling thread; returns the policy in effect
/// afterwards (`"fifo"` or `"normal"`, with the reason when the request was refused).
pub fn elevate() -> String {
    #[cfg(unix)]
    {
        use thread_priority::{
            RealtimeThreadSchedulePolicy, ThreadPriority, ThreadPriorityValue,
            ThreadSchedulePolicy, set_thread_priority_and_policy, thread_native_id,
        };
        let priority = match ThreadPriorityValue::try_from(50u8) {
            Ok(v) => ThreadPriority::Crossplatform(v),
            Err(e) => return format!("normal ({e:?})"),
        };
        match set_thread_priority_and_policy(
            thread_native_id(),
            priority,
            ThreadSchedulePolicy::Realtime(RealtimeThreadSchedulePolicy::Fifo),
        ) {
            Ok(()) => "fifo".into(),
            Err(e) => format!("normal (SCHED_FIFO refused: {e:?})"),
        }
    }
    #[cfg(not(unix))]
    {
        "normal".into()
    }
}

/// Paces a loop on absolute wall-clock deadlines and measures its jitter.
#[derive(Debug)]
pub struct Pacer {
    period: Duration,
    spin: Duration,
    next: Instant,
    last_wake: Option<Instant>,
    period_errors_us: Vec<f64>,
    lateness_us: Vec<f64>,
    overruns: usize,
}

impl Pacer {
    /// A pacer whose first deadline is now; `spin` is the busy-wait before each deadline.
    pub fn new(period: Duration, spin: Duration) -> Self {
        Self {
            period,
            spin: spin.min(period),
            next: Instant::now(),
            last_wake: None,
            period_errors_us: Vec::new(),
            lateness_us: Vec::new(),
            overruns: 0,
        }
    }

    /// Waits for the next deadline (sleep, then spin) and records the wake-up.
    pub fn wait(&mut self) {
        let deadline = self.next;
        let now = Instant::now();
        if deadline > now + self.spin {
            std::thread::sleep(deadline - now - self.spin);
        }
        while Instant::now() < deadline {
            std::hint::spin_loop();
        }
        let wake = Instant::now();
        self.lateness_us
            .push(wake.saturating_duration_since(deadline).as_secs_f64() * 1e6);
        if let Some(prev) = self.last_wake {
            let actual = wake.saturating_duration_since(prev).as_secs_f64();
            self.period_errors_us
                .push((actual - self.period.as_secs_f64()).abs() * 1e6);
        }
        self.last_wake = Some(wake);
        self.next = deadline + self.period;
        if wake > self.next {
            // more than a period late: count it and restart the schedule from now
            self.overruns += 1;
            self.next = wake + self.period;
        }
    }

    /// The jitter measured since the last call, and forgets it (a long-running loop
    /// reports windows instead of keeping every sample).
    pub fn take_window(&mut self) -> Jitter {
        let j = self.jitter();
        self.period_errors_us.clear();
        self.lateness_us.clear();
        self.overruns = 0;
        j
    }

    /// The jitter measured so far.
    pub fn jitter(&self) -> Jitter {
        Jitter::from_samples(
            self.period.as_secs_f64(),
            &self.period_errors_us,
            &self.lateness_us,
            self.overruns,
        )
    }
}

/// Period jitter of a real-time run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Jitter {
    /// Nominal period, s.
    pub period_s: f64,
    /// Periods measured.
    pub periods: usize,
    /// Median of `|period − dt|`, µs.
    pub p50_us: f64,
    /// 99th percentile of `|period − dt|`, µs.
    pub p99_us: f64,
    /// Largest `|period − dt|`, µs.
    pub max_us: f64,
    /// The period (0-based, in this window) where the largest error occurred.
    pub max_at: usize,
    /// 99th percentile of the wake-up's lateness after its deadline, µs.
    pub lateness_p99_us: f64,
    /// Deadlines missed by more than one period.
    pub overruns: usize,
    /// Scheduling policy of the loop thread ([`elevate`]); empty when not recorded.
    pub policy: String,
}

/// The `q`-quantile (0..=1) of `v` by the nearest-rank method; 0 for an empty slice.
fn quantile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return 0.0;
    }
    let rank = ((q * sorted.len() as f64).ceil() as usize).clamp(1, sorted.len());
    sorted[rank - 1]
}

impl Jitter {
    /// Statistics of the period errors and lateness samples (µs).
    pub fn from_samples(
        period_s: f64,
        errors_us: &[f64],
        lateness_us: &[f64],
        overruns: usize,
    ) -> Self {
        let sort = |v: &[f64]| {
            let mut s: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
            s.sort_by(f64::total_cmp);
            s
        };
        let max_at = errors_us
            .iter()
            .enumerate()
            .max_by(|a, b| a.1.total_cmp(b.1))
            .map_or(0, |(i, _)| i);
        let e = sort(errors_us);
        let l = sort(lateness_us);
        Self {
            period_s,
            periods: e.len(),
            p50_us: quantile(&e, 0.5),
            p99_us: quantile(&e, 0.99),
            max_us: e.last().copied().unwrap_or(0.0),
            max_at,
            lateness_p99_us: quantile(&l, 0.99),
            overruns,
            policy: String::new(),
        }
    }
}

/// How a real-time run ended.
#[derive(Debug)]
pub struct Outcome<E: std::error::Error + 'static> {
    /// The measured jitter.
    pub jitter: Jitter,
    /// The loop's end: `Ok` when it ran out of periods or a trip stopped it (the trip is
    /// in the loop's summary), the plant's or the log's failure otherwise (the row of the
    /// failing period was handed to the sink first).
    pub result: Result<(), RunError<E>>,
}

/// Runs `lp` on the wall clock for at most `steps` periods (`None`: until a trip, such as
/// the operator's stop, ends it), handing every row to `sink`. The stop flag, the
/// divergence guard and the supervisor act inside the loop ([`ClosedLoop::step`]), so a
/// stop is a logged trip with its vent. A failing log sink vents the actuator too.
pub fn run_realtime<C, P, E>(
    lp: &mut ClosedLoop<'_, C>,
    plant: &mut P,
    steps: Option<usize>,
    spin: Duration,
    sink: &mut dyn FnMut(&LoopRow) -> Result<(), E>,
) -> Outcome<E>
where
    C: TrackingController,
    P: Plant + ?Sized,
    E: std::error::Error + 'static,
{
    let policy = elevate();
    let period = Duration::try_from_secs_f64(lp.dt()).unwrap_or(Duration::from_millis(20));
    let mut pacer = Pacer::new(period, spin);
    let mut k = 0usize;
    let mut result = Ok(());
    while steps.is_none_or(|n| k < n) {
        pacer.wait();
        match lp.step(plant, sink) {
            Ok(Status::Running) => {}
            Ok(Status::Tripped(_)) => break,
            Err(e) => {
                if let RunError::Log(_) = &e {
                    let _ = lp.vent(plant);
                }
                result = Err(e);
                break;
            }
        }
        k += 1;
    }
    let mut jitter = pacer.jitter();
    jitter.policy = policy;
    Outcome { jitter, result }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_by_nearest_rank() {
        let v: Vec<f64> = (1..=100).map(f64::from).collect();
        let j = Jitter::from_samples(0.02, &v, &v, 0);
        assert!((j.p50_us - 50.0).abs() < 1e-12);
        assert!((j.p99_us - 99.0).abs() < 1e-12);
        assert!((j.max_us - 100.0).abs() < 1e-12);
        let e = Jitter::from_samples(0.02, &[], &[], 0);
        assert_eq!(e.periods, 0);
    }

    #[test]
    fn the_pacer_keeps_absolute_deadlines() {
        // no upper time bound here (a loaded machine may run late; the jitter is measured
        // by `track --realtime`, not asserted): the schedule itself is checked
        let period = Duration::from_millis(5);
        let mut p = Pacer::new(period, Duration::from_micros(500));
        let first = p.next;
        let t0 = Instant::now();
        for _ in 0..21 {
            p.wait();
        }
        // never early: the 21st wake is at least 20 periods after the first deadline
        assert!(t0.elapsed() >= period * 20 - Duration::from_micros(50));
        assert_eq!(p.jitter().periods, 20);
        if p.overruns == 0 {
            // absolute deadlines: a late wake does not push the schedule
            assert_eq!(p.next, first + period * 21);
        }
    }

    #[test]
    fn an_overrun_is_counted_and_restarts_the_schedule() {
        let period = Duration::from_millis(2);
        let mut p = Pacer::new(period, Duration::ZERO);
        p.wait();
        std::thread::sleep(period * 4);
        p.wait();
        assert!(p.overruns >= 1);
        let wake = p.last_wake.unwrap();
        assert_eq!(p.next, wake + period);
    }
}
