//! The filter chain: validation, clamp, synergies, low-pass, rate limit, guard.

use core::fmt;

use crate::config::{FilterConfig, FilterError, JointLimits, LowPass, MAX_DT, MAX_JOINTS, Synergy};
use crate::stages::{RateLimiter, clamp};
use crate::timeline::{TimeBreak, TimeStep, Timeline};

/// Couplings are joint-disjoint, so there are at most `MAX_JOINTS / 2`.
const MAX_COUPLINGS: usize = MAX_JOINTS / 2;

/// Guard changes up to this (rad) are floating-point rounding, not corrections.
pub const GUARD_EPS: f64 = 1e-12;

/// Why a step was rejected. A rejected step holds the previous output.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum InputRejection {
    /// A NaN or infinity in any joint of the input.
    NonFinite,
    /// An input further than `reject_margin` outside `[lower, upper]`.
    OutOfRange,
    /// `dt` not finite or not in `(0, MAX_DT]`.
    BadTimeStep,
    /// `input` or `out` is not as long as the chain has joints.
    WrongLength,
}

impl fmt::Display for InputRejection {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            InputRejection::NonFinite => "input contains a non-finite value",
            InputRejection::OutOfRange => "input is beyond the reject margin of a joint limit",
            InputRejection::BadTimeStep => "time step is not finite or not in (0, 1] s",
            InputRejection::WrongLength => "input or output length does not match the joint count",
        })
    }
}

impl std::error::Error for InputRejection {}

/// Result of one [`FilterChain::step`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum StepOutcome {
    /// The input was filtered; `out` holds the new command.
    Accepted,
    /// The input was discarded; `out` holds the previous command (when `out`
    /// has the right length) and the commanded velocity is now zero.
    Rejected(InputRejection),
}

impl StepOutcome {
    /// `true` for [`StepOutcome::Accepted`].
    pub fn is_accepted(&self) -> bool {
        matches!(self, StepOutcome::Accepted)
    }
    /// `true` for [`StepOutcome::Rejected`].
    pub fn is_rejected(&self) -> bool {
        !self.is_accepted()
    }
}

/// Counts of accepted and rejected steps since construction.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Hash)]
pub struct RejectCounters {
    /// Steps accepted.
    pub accepted: u64,
    /// Rejected for [`InputRejection::NonFinite`].
    pub non_finite: u64,
    /// Rejected for [`InputRejection::OutOfRange`].
    pub out_of_range: u64,
    /// Rejected for [`InputRejection::BadTimeStep`].
    pub bad_time_step: u64,
    /// Rejected for [`InputRejection::WrongLength`].
    pub wrong_length: u64,
    /// Accepted steps in which the final guard changed the rate limiter's
    /// output by more than [`GUARD_EPS`] (a limit or coupling overrode the
    /// rate limits).
    pub guard_corrections: u64,
}

impl RejectCounters {
    /// Total rejected steps.
    pub fn rejected(&self) -> u64 {
        self.non_finite
            .saturating_add(self.out_of_range)
            .saturating_add(self.bad_time_step)
            .saturating_add(self.wrong_length)
    }

    /// Count for one reason.
    pub fn get(&self, reason: InputRejection) -> u64 {
        match reason {
            InputRejection::NonFinite => self.non_finite,
            InputRejection::OutOfRange => self.out_of_range,
            InputRejection::BadTimeStep => self.bad_time_step,
            InputRejection::WrongLength => self.wrong_length,
        }
    }

    fn count(&mut self, reason: InputRejection) {
        let c = match reason {
            InputRejection::NonFinite => &mut self.non_finite,
            InputRejection::OutOfRange => &mut self.out_of_range,
            InputRejection::BadTimeStep => &mut self.bad_time_step,
            InputRejection::WrongLength => &mut self.wrong_length,
        };
        *c = c.saturating_add(1);
    }
}

const NO_LIMITS: JointLimits = JointLimits {
    lower: 0.0,
    upper: 0.0,
    max_velocity: 0.0,
    max_acceleration: 0.0,
};

/// The safety filter chain. See the crate docs and `docs/FILTERS.md`.
#[derive(Debug, Clone)]
pub struct FilterChain {
    n: usize,
    limits: [JointLimits; MAX_JOINTS],
    /// Effective lower bound: `max(lower, floors)`.
    floor: [f64; MAX_JOINTS],
    /// `(distal, middle)` pairs, joint-disjoint.
    couplings: [(usize, usize); MAX_COUPLINGS],
    n_couplings: usize,
    config: FilterConfig,
    /// Low-pass state.
    filtered: [f64; MAX_JOINTS],
    /// Last output.
    y: [f64; MAX_JOINTS],
    /// Last commanded velocity (`|v| <= max_velocity`).
    v: [f64; MAX_JOINTS],
    counters: RejectCounters,
    timeline: Timeline,
}

/// What [`FilterChain::step_at`] did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TimedStep {
    pub outcome: StepOutcome,
    /// Set when the input's time broke and the chain resumed from its last command.
    pub time_break: Option<TimeBreak>,
}

impl FilterChain {
    /// Validates everything and starts at `initial` (clamped, floored and
    /// coupled) with zero velocity.
    ///
    /// Requirements: `1..=MAX_JOINTS` joints; limits finite with
    /// `lower < upper`, positive finite rates, and the margin-extended range
    /// `[lower - margin, upper + margin]` of finite width; synergy indices in
    /// range, couplings joint-disjoint with `distal != middle` and feasible
    /// (`effective lower(distal) <= upper(middle)`), floors finite and below
    /// `upper`; alpha in `(0, 1]`, cut-off finite and `> 0`; margin finite and
    /// `>= 0`; `initial` of the right length and finite.
    pub fn new(
        limits: &[JointLimits],
        synergies: &[Synergy],
        config: FilterConfig,
        initial: &[f64],
    ) -> Result<Self, FilterError> {
        let n = limits.len();
        if n == 0 || n > MAX_JOINTS {
            return Err(FilterError::JointCount(n));
        }
        let m = config.reject_margin;
        if !m.is_finite() || m < 0.0 {
            return Err(FilterError::InvalidRejectMargin(m));
        }
        match config.low_pass {
            LowPass::Off => {}
            LowPass::Alpha(a) => {
                if !(a > 0.0 && a <= 1.0) {
                    return Err(FilterError::InvalidLowPass("alpha must be in (0, 1]"));
                }
            }
            LowPass::CutoffHz(fc) => {
                if !(fc.is_finite() && fc > 0.0) {
                    return Err(FilterError::InvalidLowPass(
                        "cut-off must be finite and > 0 Hz",
                    ));
                }
            }
        }
        let mut chain = FilterChain {
            n,
            limits: [NO_LIMITS; MAX_JOINTS],
            floor: [0.0; MAX_JOINTS],
            couplings: [(0, 0); MAX_COUPLINGS],
            n_couplings: 0,
            config,
            filtered: [0.0; MAX_JOINTS],
            y: [0.0; MAX_JOINTS],
            v: [0.0; MAX_JOINTS],
            counters: RejectCounters::default(),
            timeline: Timeline::default(),
        };
        for (j, l) in limits.iter().enumerate() {
            let bad = |problem| Err(FilterError::InvalidLimits { joint: j, problem });
            if !(l.lower.is_finite() && l.upper.is_finite()) {
                return bad("position limits must be finite");
            }
            if l.lower >= l.upper {
                return bad("lower must be < upper");
            }
            if !((l.upper + m) - (l.lower - m)).is_finite() {
                return bad("range widened by reject_margin overflows");
            }
            if !(l.max_velocity.is_finite() && l.max_velocity > 0.0) {
                return bad("max_velocity must be finite and > 0");
            }
            if !(l.max_acceleration.is_finite() && l.max_acceleration > 0.0) {
                return bad("max_acceleration must be finite and > 0");
            }
            chain.limits[j] = *l;
            chain.floor[j] = l.lower;
        }
        // Floors first: coupling feasibility depends on them.
        for (index, s) in synergies.iter().enumerate() {
            if let Synergy::Floor { joint, min } = *s {
                let bad = |problem| Err(FilterError::InvalidSynergy { index, problem });
                if joint >= n {
                    return bad("floor joint index out of range");
                }
                if !min.is_finite() || min >= limits[joint].upper {
                    return bad("floor must be finite and below the upper limit");
                }
                chain.floor[joint] = chain.floor[joint].max(min);
            }
        }
        let mut used = [false; MAX_JOINTS];
        for (index, s) in synergies.iter().enumerate() {
            if let Synergy::CoupledDistal { distal, middle } = *s {
                let bad = |problem| Err(FilterError::InvalidSynergy { index, problem });
                if distal >= n || middle >= n {
                    return bad("coupled joint index out of range");
                }
                if distal == middle {
                    return bad("a joint cannot be coupled to itself");
                }
                if used[distal] || used[middle] {
                    return bad("a joint may be in at most one coupling");
                }
                if chain.floor[distal] > limits[middle].upper {
                    return bad("infeasible: distal lower bound above middle upper limit");
                }
                used[distal] = true;
                used[middle] = true;
                chain.couplings[chain.n_couplings] = (distal, middle);
                chain.n_couplings += 1;
            }
        }
        if initial.len() != n {
            return Err(FilterError::InitialLength {
                expected: n,
                got: initial.len(),
            });
        }
        if let Some(j) = initial.iter().position(|q| !q.is_finite()) {
            return Err(FilterError::InitialNonFinite(j));
        }
        chain.jump_to(initial);
        Ok(chain)
    }

    /// Filters one input vector taken `dt` seconds after the previous step.
    ///
    /// On acceptance `out` receives the new command. On rejection nothing but
    /// the counters and the velocity (set to zero: the held output is a stop)
    /// changes, and `out` receives the held previous command if it has the
    /// right length (it is left untouched otherwise).
    pub fn step(&mut self, input: &[f64], dt: f64, out: &mut [f64]) -> StepOutcome {
        if let Err(reason) = self.check(input, dt, out.len()) {
            return self.reject(reason, out);
        }
        self.advance(input, dt, out)
    }

    /// Continues after a break in the input's time (a gap, time running
    /// backwards): the hand was held at the last command meanwhile, so the
    /// chain restarts from that command with zero velocity (the low-pass
    /// state too) and takes one step of `dt` toward `input`. The rate limits
    /// therefore hold across the break: no jump, however long it was.
    /// Validation and rejection are as in [`FilterChain::step`].
    pub fn resume(&mut self, input: &[f64], dt: f64, out: &mut [f64]) -> StepOutcome {
        if let Err(reason) = self.check(input, dt, out.len()) {
            return self.reject(reason, out);
        }
        self.v = [0.0; MAX_JOINTS];
        self.filtered = self.y;
        self.advance(input, dt, out)
    }

    /// Filters one input captured at time `t` (seconds, any origin), keeping
    /// the time base itself ([`Timeline`]): the first input starts the chain
    /// at it (there is no command to limit against), a regular step filters
    /// over `dt = t - t_previous`, and a break in time
    /// ([`TimeBreak`]: a gap, time running backwards, a non-finite time)
    /// [`FilterChain::resume`]s with the stream's typical frame interval.
    /// A rejected input leaves the time base at the last command, so a run of
    /// rejections longer than a gap is itself a break: never a freeze.
    pub fn step_at(&mut self, input: &[f64], t: f64, out: &mut [f64]) -> TimedStep {
        let step = self.timeline.classify(t);
        let (outcome, time_break) = match step {
            TimeStep::First => {
                // The first input is judged like every other: one far
                // outside the limits is refused, not clamped into a jump.
                // A refused one is counted and the initial pose held.
                let outcome = if out.len() != self.n {
                    self.reject(InputRejection::WrongLength, out)
                } else if self.out_of_range(input) {
                    self.reject(InputRejection::OutOfRange, out)
                } else {
                    match self.reset(input) {
                        Ok(()) => {
                            out.copy_from_slice(&self.y[..self.n]);
                            StepOutcome::Accepted
                        }
                        Err(r) => self.reject(r, out),
                    }
                };
                (outcome, None)
            }
            TimeStep::Regular(dt) => (self.step(input, dt, out), None),
            TimeStep::Break(b) => (self.resume(input, self.timeline.nominal_dt(), out), Some(b)),
        };
        if outcome.is_accepted() {
            self.timeline.commit(t, step);
        }
        TimedStep {
            outcome,
            time_break,
        }
    }

    /// The time base [`FilterChain::step_at`] keeps.
    pub fn timeline(&self) -> &Timeline {
        &self.timeline
    }

    fn reject(&mut self, reason: InputRejection, out: &mut [f64]) -> StepOutcome {
        self.counters.count(reason);
        self.v = [0.0; MAX_JOINTS];
        if out.len() == self.n {
            out.copy_from_slice(&self.y[..self.n]);
        }
        StepOutcome::Rejected(reason)
    }

    /// Steps 1–5 on a validated input.
    fn advance(&mut self, input: &[f64], dt: f64, out: &mut [f64]) -> StepOutcome {
        let n = self.n;
        // 1. clamp, 2. synergies
        let mut x = [0.0; MAX_JOINTS];
        x[..n].copy_from_slice(input);
        if self.config.clamp {
            for (xj, l) in x[..n].iter_mut().zip(&self.limits) {
                *xj = clamp(*xj, l.lower, l.upper);
            }
        }
        if self.config.synergies {
            for (xj, &f) in x[..n].iter_mut().zip(&self.floor) {
                *xj = xj.max(f);
            }
            self.couple(&mut x);
        }

        // 3. low-pass
        let lp = self.config.low_pass;
        let mut filtered = self.filtered;
        for (f, &xj) in filtered[..n].iter_mut().zip(&x) {
            *f = lp.apply(*f, xj, dt);
        }

        // 4. rate limit
        let mut y = self.y;
        let mut v = self.v;
        if self.config.rate_limit {
            for j in 0..n {
                let l = &self.limits[j];
                let rl = RateLimiter {
                    max_velocity: l.max_velocity,
                    max_acceleration: l.max_acceleration,
                };
                (y[j], v[j]) = rl.step(self.y[j], self.v[j], filtered[j], dt);
            }
        } else {
            y = filtered;
        }

        // 5. final guard
        let raw = y;
        self.enforce(&mut y);
        let mut corrected = false;
        for j in 0..n {
            // Below GUARD_EPS a change is rounding (e.g. braking onto a limit
            // lands an ulp past it): clamped, but neither counted nor allowed
            // to disturb the commanded velocity.
            let material = (y[j] - raw[j]).abs() > GUARD_EPS;
            corrected |= material;
            if material || !self.config.rate_limit {
                // Velocity consistent with what was actually commanded.
                let vm = self.limits[j].max_velocity;
                v[j] = clamp((y[j] - self.y[j]) / dt, -vm, vm);
            }
        }
        debug_assert!(y[..n].iter().all(|q| q.is_finite()));
        debug_assert!(v[..n].iter().all(|q| q.is_finite()));

        self.filtered = filtered;
        self.y = y;
        self.v = v;
        self.counters.accepted = self.counters.accepted.saturating_add(1);
        if corrected {
            self.counters.guard_corrections = self.counters.guard_corrections.saturating_add(1);
        }
        out.copy_from_slice(&y[..n]);
        StepOutcome::Accepted
    }

    /// Jumps to pose `q` (clamped, floored, coupled) with zero velocity and
    /// the low-pass state set to it. Counters are kept. A pose of the wrong
    /// length or with a non-finite value is refused and nothing changes.
    pub fn reset(&mut self, q: &[f64]) -> Result<(), InputRejection> {
        if q.len() != self.n {
            return Err(InputRejection::WrongLength);
        }
        if q.iter().any(|x| !x.is_finite()) {
            return Err(InputRejection::NonFinite);
        }
        self.jump_to(q);
        Ok(())
    }

    /// The current (last output) command.
    pub fn current(&self) -> &[f64] {
        &self.y[..self.n]
    }

    /// The current commanded velocity (rad/s), zero after a rejection or reset.
    pub fn velocity(&self) -> &[f64] {
        &self.v[..self.n]
    }

    /// Accept/reject counts.
    pub fn counters(&self) -> &RejectCounters {
        &self.counters
    }

    /// Number of joints.
    pub fn num_joints(&self) -> usize {
        self.n
    }

    /// The joint limits as given.
    pub fn limits(&self) -> &[JointLimits] {
        &self.limits[..self.n]
    }

    /// Effective lower bound per joint (`lower` raised by any floor).
    pub fn effective_lower(&self) -> &[f64] {
        &self.floor[..self.n]
    }

    /// The `(distal, middle)` couplings.
    pub fn couplings(&self) -> &[(usize, usize)] {
        &self.couplings[..self.n_couplings]
    }

    /// The configuration.
    pub fn config(&self) -> &FilterConfig {
        &self.config
    }

    fn check(&self, input: &[f64], dt: f64, out_len: usize) -> Result<(), InputRejection> {
        if input.len() != self.n || out_len != self.n {
            return Err(InputRejection::WrongLength);
        }
        if !(dt.is_finite() && dt > 0.0 && dt <= MAX_DT) {
            return Err(InputRejection::BadTimeStep);
        }
        if input.iter().any(|x| !x.is_finite()) {
            return Err(InputRejection::NonFinite);
        }
        if self.out_of_range(input) {
            return Err(InputRejection::OutOfRange);
        }
        Ok(())
    }

    /// Whether a joint of `input` is beyond the reject margin of its limits.
    fn out_of_range(&self, input: &[f64]) -> bool {
        let m = self.config.reject_margin;
        input
            .iter()
            .zip(&self.limits)
            .any(|(&x, l)| x < l.lower - m || x > l.upper + m)
    }

    fn jump_to(&mut self, q: &[f64]) {
        let mut p = [0.0; MAX_JOINTS];
        p[..self.n].copy_from_slice(q);
        self.enforce(&mut p);
        self.filtered = p;
        self.y = p;
        self.v = [0.0; MAX_JOINTS];
    }

    /// Clamp to `[effective lower, upper]` and resolve couplings. Afterwards
    /// every joint is finite, inside its bounds and every coupling holds.
    fn enforce(&self, q: &mut [f64; MAX_JOINTS]) {
        let n = self.n;
        let bounds = self.floor[..n].iter().zip(&self.limits[..n]);
        for ((qj, &held), (&lo, l)) in q[..n].iter_mut().zip(&self.y[..n]).zip(bounds) {
            // A NaN cannot reach here (inputs are checked, the arithmetic is
            // NaN-free for validated configs); if one ever did, hold.
            let x = if qj.is_nan() { held } else { *qj };
            *qj = clamp(x, lo, l.upper);
        }
        self.couple(q);
    }

    /// Resolve `q[distal] <= q[middle]` violations: equal split of the sum,
    /// re-clamp to the effective bounds, and if a bound still forbids the
    /// coupling, move the free joint onto the bound one (always feasible
    /// because `floor[distal] <= upper[middle]` was validated).
    fn couple(&self, q: &mut [f64; MAX_JOINTS]) {
        for &(d, m) in &self.couplings[..self.n_couplings] {
            if q[d] > q[m] {
                let half = 0.5 * q[d] + 0.5 * q[m];
                let mut qd = clamp(half, self.floor[d], self.limits[d].upper);
                let mut qm = clamp(half, self.floor[m], self.limits[m].upper);
                if qd > qm {
                    if qd <= self.limits[m].upper {
                        qm = qd; // distal held up by its floor: lift middle
                    } else {
                        qd = qm; // middle held down by its limit: lower distal
                    }
                }
                q[d] = qd;
                q[m] = qm;
            }
        }
    }
}
