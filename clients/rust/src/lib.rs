//! Plug-in client for teleopd.
//!
//! The daemon's stages publish fixed-size `#[repr(C)]` messages
//! ([`teleopd_ipc_schemas`]) over iceoryx2 shared memory. A plug-in opens a
//! [`Client`] (one iceoryx2 node), subscribes to the streams it needs and
//! blocks until data arrives:
//!
//! ```no_run
//! use teleopd_client::prelude::*;
//!
//! let client = Client::new("my-plugin")?;
//! let state = client.subscribe_state("right", "shadow")?;
//! for s in state.iter() {
//!     // Ends on SIGINT/SIGTERM (or after the subscription's timeout).
//!     println!("seq {} first joint {:.3} rad", s.header.sequence, s.positions()[0]);
//! }
//! # Ok::<(), teleopd_client::ClientError>(())
//! ```
//!
//! Services are opened through [`teleopd_bus`] with the daemon's own
//! quality-of-service settings ([`teleopd_bus::QOS`]), so a client may start
//! before or after the daemon. Set `TELEOPD_IPC_PREFIX` ([`PREFIX_ENV`]) to
//! the daemon's value to reach an isolated instance.

use std::cell::Cell;
use std::fmt::Debug;
use std::rc::Rc;
use std::time::{Duration, Instant};

use teleopd_bus::{Bus, Inlet, Wake};

pub use teleopd_bus::{BusError, PREFIX_ENV, QOS, Qos, ZeroCopySend, monotonic_ns};
pub use teleopd_ipc_schemas as schemas;
pub use teleopd_ipc_schemas::{
    HandCommand, HandLandmarks, HandState, Header, JointTargets, LatencySummary, MAX_ACTUATORS,
    MAX_JOINTS, Name, Registers, SCHEMA_VERSION, StageStatus, WristPose, service,
};

mod joints;
pub use joints::{
    CommandExt, HandStateExt, JointMessage, JointTargetsExt, command_joint_names, hand_spec,
    state_joint_names,
};

/// Everything a plug-in usually needs.
pub mod prelude {
    pub use crate::{
        Client, ClientError, CommandExt, End, HandStateExt, JointMessage, JointTargetsExt,
        Subscription, command_joint_names, monotonic_ns, state_joint_names,
    };
    pub use teleopd_ipc_schemas::{
        HandCommand, HandLandmarks, HandState, Header, JointTargets, StageStatus, WristPose,
        service,
    };
}

#[derive(Debug, thiserror::Error)]
pub enum ClientError {
    #[error(transparent)]
    Bus(#[from] BusError),
    #[error("hand spec: {0}")]
    Spec(String),
}

/// A message type that can travel on the bus (every `teleopd_ipc_schemas` message).
pub trait Message: Debug + ZeroCopySend + Copy + 'static {}
impl<T: Debug + ZeroCopySend + Copy + 'static> Message for T {}

/// One plug-in's connection to the daemon's bus (an iceoryx2 node).
///
/// Not `Send`: create the client and its subscriptions on the thread that
/// reads them.
pub struct Client {
    bus: Rc<Bus>,
}

impl Client {
    /// Create the node `name` (letters, digits, `-`, `_`; shows in node listings).
    pub fn new(name: &str) -> Result<Self, ClientError> {
        Ok(Self {
            bus: Rc::new(Bus::new(name)?),
        })
    }

    pub fn name(&self) -> &str {
        self.bus.name()
    }

    /// Subscribe to any service carrying `T` (see [`service`] for the names).
    pub fn subscribe<T: Message>(&self, service: &str) -> Result<Subscription<T>, ClientError> {
        Ok(Subscription {
            inlet: self.bus.inlet::<T>(service)?,
            bus: Rc::clone(&self.bus),
            timeout: None,
            end: Cell::new(None),
        })
    }

    /// `teleop/<side>/<robot>/state`: measured joint state at the hand's rate.
    pub fn subscribe_state(
        &self,
        side: &str,
        robot: &str,
    ) -> Result<Subscription<HandState>, ClientError> {
        self.subscribe(&service::state(side, robot))
    }

    /// `teleop/<side>/<robot>/command`: what the daemon sends to the hand.
    pub fn subscribe_command(
        &self,
        side: &str,
        robot: &str,
    ) -> Result<Subscription<HandCommand>, ClientError> {
        self.subscribe(&service::command(side, robot))
    }

    /// `teleop/<side>/<robot>/targets`: retargeted, filtered joint targets.
    pub fn subscribe_targets(
        &self,
        side: &str,
        robot: &str,
    ) -> Result<Subscription<JointTargets>, ClientError> {
        self.subscribe(&service::targets(side, robot))
    }

    /// `teleop/<side>/landmarks`: canonical hand landmarks.
    pub fn subscribe_landmarks(
        &self,
        side: &str,
    ) -> Result<Subscription<HandLandmarks>, ClientError> {
        self.subscribe(&service::landmarks(side))
    }

    /// `teleop/<side>/wrist_pose`: the operator's wrist in the robot frame.
    pub fn subscribe_wrist_pose(&self, side: &str) -> Result<Subscription<WristPose>, ClientError> {
        self.subscribe(&service::wrist_pose(side))
    }

    /// `teleop/stage/<stage>/status`: a stage's periodic health report.
    pub fn subscribe_stage_status(
        &self,
        stage: &str,
    ) -> Result<Subscription<StageStatus>, ClientError> {
        self.subscribe(&service::stage_status(stage))
    }
}

/// Why a blocking iteration or [`Subscription::run`] ended.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum End {
    /// SIGINT or SIGTERM arrived.
    Signal,
    /// No message within the subscription's timeout.
    Timeout,
    /// The callback of [`Subscription::run_while`] returned `false`.
    Stopped,
    /// The bus reported an error (its text).
    Error(String),
}

/// What one blocking wait produced.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Next<T> {
    Message(T),
    Timeout,
    Signal,
}

/// A subscription to one stream; messages are read in publish order.
///
/// The subscriber buffers up to [`QOS`]`.buffer` (32) messages; a reader that
/// falls further behind loses the oldest ones (watch `header.sequence`).
pub struct Subscription<T: Message> {
    inlet: Inlet<T>,
    bus: Rc<Bus>,
    timeout: Option<Duration>,
    end: Cell<Option<End>>,
}

/// How long one WaitSet wait lasts at most when the subscription has no timeout.
const WAIT_SLICE: Duration = Duration::from_secs(1);

impl<T: Message> Subscription<T> {
    /// End blocking iteration and [`Subscription::run`] when no message
    /// arrives for `timeout` (default: wait forever, until a signal).
    pub fn with_timeout(mut self, timeout: Duration) -> Self {
        self.timeout = Some(timeout);
        self
    }

    pub fn set_timeout(&mut self, timeout: Option<Duration>) {
        self.timeout = timeout;
    }

    pub fn service(&self) -> &str {
        self.inlet.service()
    }

    /// The next buffered message (copied out of shared memory), without blocking.
    pub fn try_next(&self) -> Result<Option<T>, ClientError> {
        Ok(self.inlet.try_recv()?)
    }

    /// Visit the next buffered message in place (zero-copy), without blocking.
    pub fn try_next_with<R>(&self, f: impl FnOnce(&T) -> R) -> Result<Option<R>, ClientError> {
        Ok(self.inlet.recv_with(f)?)
    }

    /// Block (in a WaitSet on the paired event service) for the next message,
    /// at most `timeout` (`None`: until a message or a signal).
    pub fn next_timeout(&self, timeout: Option<Duration>) -> Result<Next<T>, ClientError> {
        self.wait_for(timeout, |inlet| inlet.try_recv())
    }

    /// Why the last blocking iteration or run ended (None while none has).
    pub fn end_reason(&self) -> Option<End> {
        let e = self.end.take();
        self.end.set(e.clone());
        e
    }

    /// Blocking iterator over messages (copies, a few hundred bytes each).
    /// Ends on SIGINT/SIGTERM, after the subscription's timeout without a
    /// message, or on a bus error; [`Subscription::end_reason`] says which.
    pub fn iter(&self) -> Iter<'_, T> {
        self.end.set(None);
        Iter {
            sub: self,
            done: false,
        }
    }

    /// Call `f` with every message, in place in shared memory (zero-copy),
    /// until a signal or the timeout; returns why it ended.
    pub fn run(&self, mut f: impl FnMut(&T)) -> End {
        self.run_while(|m| {
            f(m);
            true
        })
    }

    /// As [`Subscription::run`], also stopping when `f` returns `false`.
    pub fn run_while(&self, mut f: impl FnMut(&T) -> bool) -> End {
        let end = loop {
            let r = self.wait_for(self.timeout, |inlet| inlet.recv_with(&mut f));
            match r {
                Ok(Next::Message(true)) => continue,
                Ok(Next::Message(false)) => break End::Stopped,
                Ok(Next::Timeout) => break End::Timeout,
                Ok(Next::Signal) => break End::Signal,
                Err(e) => break End::Error(e.to_string()),
            }
        };
        self.end.set(Some(end.clone()));
        end
    }

    fn wait_for<R>(
        &self,
        timeout: Option<Duration>,
        mut take: impl FnMut(&Inlet<T>) -> Result<Option<R>, BusError>,
    ) -> Result<Next<R>, ClientError> {
        let deadline = timeout.map(|t| Instant::now() + t);
        loop {
            if let Some(r) = take(&self.inlet)? {
                return Ok(Next::Message(r));
            }
            let slice = match deadline {
                Some(d) => {
                    let now = Instant::now();
                    if now >= d {
                        return Ok(Next::Timeout);
                    }
                    (d - now).min(WAIT_SLICE)
                }
                None => WAIT_SLICE,
            };
            if self.bus.wait(&[&self.inlet], slice)? == Wake::Terminate {
                return Ok(Next::Signal);
            }
        }
    }
}

/// See [`Subscription::iter`].
pub struct Iter<'a, T: Message> {
    sub: &'a Subscription<T>,
    done: bool,
}

impl<T: Message> Iterator for Iter<'_, T> {
    type Item = T;

    fn next(&mut self) -> Option<T> {
        if self.done {
            return None;
        }
        let end = match self.sub.next_timeout(self.sub.timeout) {
            Ok(Next::Message(m)) => return Some(m),
            Ok(Next::Timeout) => End::Timeout,
            Ok(Next::Signal) => End::Signal,
            Err(e) => End::Error(e.to_string()),
        };
        self.sub.end.set(Some(end));
        self.done = true;
        None
    }
}

impl<'a, T: Message> IntoIterator for &'a Subscription<T> {
    type Item = T;
    type IntoIter = Iter<'a, T>;

    fn into_iter(self) -> Iter<'a, T> {
        self.iter()
    }
}
