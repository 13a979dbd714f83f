//! teleopd's thin layer over iceoryx2.
//!
//! Every stream is a publish-subscribe service paired with an event service of
//! the same name: an [`Outlet`] sends a sample and then notifies, an [`Inlet`]
//! drains samples after its listener fires, so a stage sleeps (`ppoll` on the
//! listeners' sockets) until data arrives and uses no CPU while idle. [`Bus::wait`] blocks
//! on any number of inlets plus a timeout; `busy_poll` mode spins instead, for
//! the lowest latency at the cost of a core.
//!
//! All services are opened with the same quality-of-service settings
//! ([`Qos`]), so any stage, the recorder or a plug-in client can open them in
//! any order.

use std::fmt::Debug;
use std::time::Duration;

use iceoryx2::config::Config;
use iceoryx2::node::NodeState;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::static_config::messaging_pattern::MessagingPattern;

pub use iceoryx2::prelude::ZeroCopySend;

/// Environment variable naming an iceoryx2 resource prefix, so test runs and
/// several daemons on one machine do not see each other.
pub const PREFIX_ENV: &str = "TELEOPD_IPC_PREFIX";

#[derive(Debug, thiserror::Error)]
pub enum BusError {
    #[error("iceoryx2 node `{node}`: {message}")]
    Node { node: String, message: String },
    #[error("service `{service}`: {message}")]
    Service { service: String, message: String },
    #[error("waiting for data: {0}")]
    Wait(String),
}

fn service_err(service: &str, e: impl Debug) -> BusError {
    BusError::Service {
        service: service.to_string(),
        message: format!("{e:?}"),
    }
}

/// Quality of service shared by every teleopd stream.
#[derive(Debug, Clone, Copy)]
pub struct Qos {
    pub history: usize,
    pub buffer: usize,
    pub max_publishers: usize,
    pub max_subscribers: usize,
    pub max_nodes: usize,
}

/// Defaults: a 32-sample buffer per subscriber absorbs a 500 Hz stream for
/// 64 ms of subscriber stall; 16 subscribers leave room for the recorder and
/// plug-ins; 4 publishers allow a live source and a replay side by side.
pub const QOS: Qos = Qos {
    history: 0,
    buffer: 32,
    max_publishers: 4,
    max_subscribers: 16,
    max_nodes: 32,
};

type PubSub<T> =
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, ()>;
type EventService = iceoryx2::service::port_factory::event::PortFactory<ipc::Service>;

/// What a wait ended with.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Wake {
    /// Data (or a timeout): drain the inlets.
    Ready,
    /// SIGTERM or SIGINT: shut down.
    Terminate,
}

/// One process's connection to the bus.
pub struct Bus {
    node: Node<ipc::Service>,
    name: String,
    busy_poll: bool,
}

/// The iceoryx2 config teleopd uses (honours [`PREFIX_ENV`]).
pub fn config() -> Config {
    let mut cfg = Config::default();
    if let Ok(p) = std::env::var(PREFIX_ENV)
        && let Ok(name) = FileName::new(p.as_bytes())
    {
        cfg.global.prefix = name;
    }
    cfg
}

impl Bus {
    /// Create this process's node. Creating a node also removes the resources
    /// of dead nodes (crashed stages) left behind.
    pub fn new(name: &str) -> Result<Self, BusError> {
        let node_err = |e: &dyn Debug| BusError::Node {
            node: name.to_string(),
            message: format!("{e:?}"),
        };
        let node_name = NodeName::new(name).map_err(|e| node_err(&e))?;
        let node = NodeBuilder::new()
            .name(&node_name)
            .config(&config())
            .create::<ipc::Service>()
            .map_err(|e| node_err(&e))?;
        Ok(Self {
            node,
            name: name.to_string(),
            busy_poll: false,
        })
    }

    /// Spin instead of blocking in [`Bus::wait`] (lowest latency, burns a core).
    pub fn set_busy_poll(&mut self, on: bool) {
        self.busy_poll = on;
    }

    pub fn name(&self) -> &str {
        &self.name
    }

    pub fn node(&self) -> &Node<ipc::Service> {
        &self.node
    }

    /// Open (or create) a stream's pub-sub service and its paired event service, with [`QOS`].
    fn open<T: Debug + ZeroCopySend + Copy + 'static>(
        &self,
        service: &str,
    ) -> Result<(PubSub<T>, EventService), BusError> {
        let name = ServiceName::new(service).map_err(|e| service_err(service, e))?;
        let ps = self
            .node
            .service_builder(&name)
            .publish_subscribe::<T>()
            .history_size(QOS.history)
            .subscriber_max_buffer_size(QOS.buffer)
            .max_publishers(QOS.max_publishers)
            .max_subscribers(QOS.max_subscribers)
            .max_nodes(QOS.max_nodes)
            .open_or_create()
            .map_err(|e| service_err(service, e))?;
        let ev = self
            .node
            .service_builder(&name)
            .event()
            .max_nodes(QOS.max_nodes)
            .open_or_create()
            .map_err(|e| service_err(service, e))?;
        Ok((ps, ev))
    }

    pub fn outlet<T: Debug + ZeroCopySend + Copy + 'static>(
        &self,
        service: &str,
    ) -> Result<Outlet<T>, BusError> {
        let (ps, ev) = self.open::<T>(service)?;
        Ok(Outlet {
            publisher: ps
                .publisher_builder()
                .create()
                .map_err(|e| service_err(service, e))?,
            notifier: ev
                .notifier_builder()
                .create()
                .map_err(|e| service_err(service, e))?,
            service: service.to_string(),
        })
    }

    pub fn inlet<T: Debug + ZeroCopySend + Copy + 'static>(
        &self,
        service: &str,
    ) -> Result<Inlet<T>, BusError> {
        let (ps, ev) = self.open::<T>(service)?;
        Ok(Inlet {
            subscriber: ps
                .subscriber_builder()
                .create()
                .map_err(|e| service_err(service, e))?,
            listener: ev
                .listener_builder()
                .create()
                .map_err(|e| service_err(service, e))?,
            service: service.to_string(),
        })
    }

    /// Block until any inlet has data, `timeout` passes, or a termination signal arrives.
    pub fn wait(&self, inlets: &[&dyn Wakeable], timeout: Duration) -> Result<Wake, BusError> {
        if self.busy_poll {
            let start = std::time::Instant::now();
            loop {
                if self.node.wait(Duration::ZERO).is_err() {
                    return Ok(Wake::Terminate);
                }
                if inlets.iter().any(|i| i.has_data()) || start.elapsed() >= timeout {
                    for i in inlets {
                        i.drain_events();
                    }
                    return Ok(Wake::Ready);
                }
                std::hint::spin_loop();
            }
        }
        if inlets.is_empty() {
            return match self.node.wait(timeout) {
                Ok(()) => Ok(Wake::Ready),
                Err(_) => Ok(Wake::Terminate),
            };
        }
        // ppoll on the inlets' listener sockets rather than an iceoryx2
        // WaitSet: a nanosecond timeout (the WaitSet's epoll rounds up to whole
        // milliseconds, which made a 500 Hz loop wake ~0.5 ms late) and no
        // epoll set to build and tear down per call.
        if termination_requested() {
            return Ok(Wake::Terminate);
        }
        let interrupted = poll_listeners(inlets, timeout)?;
        if interrupted && termination_requested() {
            return Ok(Wake::Terminate);
        }
        for i in inlets {
            i.drain_events();
        }
        Ok(Wake::Ready)
    }

    /// Remove the resources of dead nodes (call after reaping a crashed child).
    pub fn cleanup_dead_nodes(&self) -> (u64, u64) {
        let s = self.node.try_cleanup_dead_nodes();
        (s.cleanups, s.failed_cleanups)
    }
}

/// Count the nodes of this prefix that are dead (crashed without cleanup).
pub fn dead_node_count() -> usize {
    let mut dead = 0;
    let _ = Node::<ipc::Service>::list(&config(), |state| {
        if let NodeState::Dead(_) = state {
            dead += 1;
        }
        CallbackProgression::Continue
    });
    dead
}

/// SIGTERM or SIGINT arrived (iceoryx2's handler, installed with the node,
/// records it; reading it consumes it, and the caller then stops).
fn termination_requested() -> bool {
    iceoryx2_bb_posix::signal::SignalHandler::termination_requested()
}

/// Block until a listener socket is readable or `timeout` passes; `true` when
/// a signal interrupted the wait.
#[allow(unsafe_code)]
fn poll_listeners(inlets: &[&dyn Wakeable], timeout: Duration) -> Result<bool, BusError> {
    use iceoryx2_bb_posix::file_descriptor::FileDescriptorBased;
    use nix::poll::{PollFd, PollFlags, ppoll};
    use std::os::fd::BorrowedFd;

    // SAFETY: the descriptors belong to listeners borrowed for this whole
    // call, so they stay open while `fds` exists.
    let fd = |i: &dyn Wakeable| unsafe {
        BorrowedFd::borrow_raw(i.listener().file_descriptor().native_handle())
    };
    const ON_STACK: usize = 16;
    let mut stack: [PollFd; ON_STACK];
    let mut heap: Vec<PollFd>;
    let fds: &mut [PollFd] = if inlets.len() <= ON_STACK {
        // Unused slots repeat the first descriptor; only `..len` is polled.
        stack = std::array::from_fn(|k| {
            PollFd::new(fd(inlets[k.min(inlets.len() - 1)]), PollFlags::POLLIN)
        });
        &mut stack[..inlets.len()]
    } else {
        heap = inlets
            .iter()
            .map(|i| PollFd::new(fd(*i), PollFlags::POLLIN))
            .collect();
        &mut heap
    };
    let ts = nix::sys::time::TimeSpec::from_duration(timeout);
    match ppoll(fds, Some(ts), None) {
        Ok(_) => Ok(false),
        Err(nix::errno::Errno::EINTR) => Ok(true),
        Err(e) => Err(BusError::Wait(format!("ppoll: {e}"))),
    }
}

/// A publish-subscribe service found on the bus.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StreamInfo {
    pub service: String,
    /// The payload's type name (`teleopd.<Type>` for ipc-schemas messages).
    pub type_name: String,
}

/// Every publish-subscribe service of this prefix that exists now (the paired
/// event services are left out). For the recorder, to pick up streams that
/// appear while it runs.
pub fn list_streams() -> Result<Vec<StreamInfo>, BusError> {
    let mut out = Vec::new();
    ipc::Service::list(&config(), |details| {
        let s = &details.static_details;
        if let MessagingPattern::PublishSubscribe(p) = s.messaging_pattern() {
            out.push(StreamInfo {
                service: s.name().to_string(),
                type_name: p.message_type_details().payload.type_name().to_string(),
            });
        }
        CallbackProgression::Continue
    })
    .map_err(|e| BusError::Service {
        service: "(listing services)".into(),
        message: format!("{e:?}"),
    })?;
    Ok(out)
}

/// Publishing end of a stream.
pub struct Outlet<T: Debug + ZeroCopySend + 'static> {
    publisher: Publisher<ipc::Service, T, ()>,
    notifier: Notifier<ipc::Service>,
    service: String,
}

impl<T: Debug + ZeroCopySend + Copy + 'static> Outlet<T> {
    /// Write `value` into shared memory, deliver it, and wake the subscribers.
    pub fn send(&self, value: &T) -> Result<(), BusError> {
        let sample = self
            .publisher
            .loan_uninit()
            .map_err(|e| service_err(&self.service, e))?;
        let sample = sample.write_payload(*value);
        sample.send().map_err(|e| service_err(&self.service, e))?;
        self.notifier
            .notify()
            .map_err(|e| service_err(&self.service, e))?;
        Ok(())
    }

    pub fn service(&self) -> &str {
        &self.service
    }
}

/// Receiving end of a stream.
pub struct Inlet<T: Debug + ZeroCopySend + 'static> {
    subscriber: Subscriber<ipc::Service, T, ()>,
    listener: Listener<ipc::Service>,
    service: String,
}

impl<T: Debug + ZeroCopySend + Copy + 'static> Inlet<T> {
    /// The next sample (copied out of shared memory), or None.
    pub fn try_recv(&self) -> Result<Option<T>, BusError> {
        match self
            .subscriber
            .receive()
            .map_err(|e| service_err(&self.service, e))?
        {
            Some(s) => Ok(Some(*s.payload())),
            None => Ok(None),
        }
    }

    /// Visit the next sample in place (zero-copy), returning whether there was one.
    pub fn recv_with<R>(&self, f: impl FnOnce(&T) -> R) -> Result<Option<R>, BusError> {
        match self
            .subscriber
            .receive()
            .map_err(|e| service_err(&self.service, e))?
        {
            Some(s) => Ok(Some(f(s.payload()))),
            None => Ok(None),
        }
    }

    pub fn service(&self) -> &str {
        &self.service
    }
}

/// Something [`Bus::wait`] can block on.
pub trait Wakeable {
    fn listener(&self) -> &Listener<ipc::Service>;
    fn has_data(&self) -> bool;
    fn drain_events(&self);
}

impl<T: Debug + ZeroCopySend + Copy + 'static> Wakeable for Inlet<T> {
    fn listener(&self) -> &Listener<ipc::Service> {
        &self.listener
    }
    fn has_data(&self) -> bool {
        self.subscriber.has_samples().unwrap_or(false)
    }
    fn drain_events(&self) {
        let _ = self.listener.try_wait(|_| {});
    }
}

/// CLOCK_MONOTONIC in nanoseconds: the time base of every header (the same
/// clock as Python's `time.monotonic_ns()`, so clients can compute latencies).
pub fn monotonic_ns() -> u64 {
    let ts = nix::time::clock_gettime(nix::time::ClockId::CLOCK_MONOTONIC)
        .expect("CLOCK_MONOTONIC is always available");
    ts.tv_sec() as u64 * 1_000_000_000 + ts.tv_nsec() as u64
}
