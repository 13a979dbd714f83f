//! Real-time scheduling and timer precision for control loops.

/// Ask for SCHED_FIFO on the calling thread; logs and carries on without it.
pub fn request_fifo(stage: &str) {
    use thread_priority::{
        RealtimeThreadSchedulePolicy, ThreadPriority, ThreadSchedulePolicy,
        set_thread_priority_and_policy, thread_native_id,
    };
    let policy = ThreadSchedulePolicy::Realtime(RealtimeThreadSchedulePolicy::Fifo);
    let prio = ThreadPriority::Crossplatform(50u8.try_into().expect("50 is a valid priority"));
    match set_thread_priority_and_policy(thread_native_id(), prio, policy) {
        Ok(()) => tracing::info!(stage, "SCHED_FIFO priority 50"),
        Err(e) => tracing::warn!(
            stage,
            "SCHED_FIFO unavailable ({e:?}); needs CAP_SYS_NICE or LimitRTPRIO"
        ),
    }
}

/// Timer slack of 1 ns for the calling thread: Linux lets a normal thread's
/// timed waits end up to 50 µs late by default (to batch wake-ups), which a
/// 500 Hz control loop would see as lateness. Unprivileged; logs on failure.
pub fn tight_timers(stage: &str) {
    if let Err(e) = nix::sys::prctl::set_timerslack(1) {
        tracing::warn!(stage, "PR_SET_TIMERSLACK: {e}");
    }
}
