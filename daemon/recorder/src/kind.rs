//! Message kinds and messages of any kind, for the code that handles every
//! message type alike: the recorder's subscriptions and writer, reading a
//! session back, replay's publishers.
//!
//! A [`MessageKind`] is a message type known at run time (the schema name
//! of a file's channel, the type name of a stream on the bus); a
//! [`BusMessage`] is a message of any kind, by value. Both are built by
//! generic code over `T: Message`, so any message type works: the
//! registry's ([`MessageKind::ALL`]) or one defined elsewhere
//! ([`MessageKind::of`]), with no list to extend here.

use std::any::Any;
use std::fmt;
use std::marker::PhantomData;

use serde_json::Value;
use teleopd_bus::{Bus, BusError, Inlet, Outlet};
use teleopd_ipc_schemas::{Header, Message};

use crate::codec::{self, DecodeError};
use crate::run::Drain;

/// A message type the recorder, `read_session` and replay can carry.
#[derive(Clone, Copy)]
pub struct MessageKind(&'static dyn KindOps);

/// What the kind-independent code needs of a message type (implemented once,
/// generically, for every `T: Message`).
trait KindOps: Sync {
    fn type_name(&self) -> &'static str;
    fn schema_name(&self) -> &'static str;
    fn json_schema(&self) -> Value;
    fn decode(&self, json: &[u8]) -> Result<BusMessage, DecodeError>;
    fn subscribe(
        &self,
        bus: &Bus,
        service: &str,
        buffer: usize,
    ) -> Result<Box<dyn Drain>, BusError>;
    fn publisher(&self, bus: &Bus, service: &str) -> Result<Box<dyn Republish>, BusError>;
}

struct Ops<T>(PhantomData<fn() -> T>);

impl<T: Message> KindOps for Ops<T> {
    fn type_name(&self) -> &'static str {
        T::NAME
    }
    fn schema_name(&self) -> &'static str {
        T::SCHEMA_NAME
    }
    fn json_schema(&self) -> Value {
        codec::json_schema::<T>()
    }
    fn decode(&self, json: &[u8]) -> Result<BusMessage, DecodeError> {
        codec::decode::<T>(json).map(BusMessage::new)
    }
    fn subscribe(
        &self,
        bus: &Bus,
        service: &str,
        buffer: usize,
    ) -> Result<Box<dyn Drain>, BusError> {
        Ok(Box::new(bus.inlet_with_buffer::<T>(service, buffer)?))
    }
    fn publisher(&self, bus: &Bus, service: &str) -> Result<Box<dyn Republish>, BusError> {
        Ok(Box::new(bus.outlet::<T>(service)?))
    }
}

impl MessageKind {
    /// The kind of `T`.
    pub const fn of<T: Message>() -> Self {
        MessageKind(&Ops::<T>(PhantomData))
    }

    /// The Rust type name (`HandLandmarks`, ...).
    pub fn type_name(self) -> &'static str {
        self.0.type_name()
    }

    /// The MCAP schema name, `teleopd.<Type>`; also the bus payload type name.
    pub fn schema_name(self) -> &'static str {
        self.0.schema_name()
    }

    /// Whether this is the kind of `T`.
    pub fn is<T: Message>(self) -> bool {
        self == Self::of::<T>()
    }

    /// The registry's kind whose bus payload type name (`#[type_name]`, the
    /// same as the schema name) is `name`.
    pub fn from_bus_type_name(name: &str) -> Option<Self> {
        Self::find(&Self::ALL, name)
    }

    /// The kind among `kinds` whose schema name is `name`.
    pub fn find(kinds: &[MessageKind], name: &str) -> Option<Self> {
        kinds.iter().copied().find(|k| k.schema_name() == name)
    }

    /// The JSON Schema of this kind's encoding.
    pub fn json_schema(self) -> Value {
        self.0.json_schema()
    }

    /// Decode this kind's JSON encoding.
    pub fn decode(self, json: &[u8]) -> Result<BusMessage, DecodeError> {
        self.0.decode(json)
    }

    /// Subscribe to `service` with a `buffer`-sample subscriber buffer.
    pub(crate) fn subscribe(
        self,
        bus: &Bus,
        service: &str,
        buffer: usize,
    ) -> Result<Box<dyn Drain>, BusError> {
        self.0.subscribe(bus, service, buffer)
    }

    pub(crate) fn publisher(
        self,
        bus: &Bus,
        service: &str,
    ) -> Result<Box<dyn Republish>, BusError> {
        self.0.publisher(bus, service)
    }
}

/// `MessageKind::ALL` and one constant per registered message, named like
/// its type (`MessageKind::HandState`), from the registry's one list.
macro_rules! registry_kinds {
    ($($t:ident),* $(,)?) => {
        #[allow(non_upper_case_globals)]
        impl MessageKind {
            /// Every message of the registry (`teleopd_ipc_schemas::for_each_message!`),
            /// in its order.
            pub const ALL: [MessageKind; [$(stringify!($t)),*].len()] =
                [$(MessageKind::of::<teleopd_ipc_schemas::$t>()),*];
            $(
                #[doc = concat!("The kind of [`teleopd_ipc_schemas::", stringify!($t), "`].")]
                pub const $t: MessageKind = MessageKind::of::<teleopd_ipc_schemas::$t>();
            )*
        }
    };
}
teleopd_ipc_schemas::for_each_message!(registry_kinds);

// One kind per schema name (the registry's names are unique, and a file or
// the bus tells types apart by them).
impl PartialEq for MessageKind {
    fn eq(&self, other: &Self) -> bool {
        self.schema_name() == other.schema_name()
    }
}
impl Eq for MessageKind {}
impl std::hash::Hash for MessageKind {
    fn hash<H: std::hash::Hasher>(&self, state: &mut H) {
        self.schema_name().hash(state);
    }
}
impl PartialOrd for MessageKind {
    fn partial_cmp(&self, other: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for MessageKind {
    fn cmp(&self, other: &Self) -> std::cmp::Ordering {
        self.schema_name().cmp(other.schema_name())
    }
}

impl fmt::Debug for MessageKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.type_name())
    }
}

/// A message of any kind, by value (boxed: the recorder's queue and a
/// decoded session hold many of mixed kinds).
pub struct BusMessage(Box<dyn Payload>);

/// What a [`BusMessage`] needs of its content.
pub(crate) trait Payload: Any + Send + Sync + fmt::Debug {
    fn kind(&self) -> MessageKind;
    fn header(&self) -> &Header;
    fn header_mut(&mut self) -> &mut Header;
    fn encode_into(&self, out: &mut Vec<u8>);
    fn boxed(&self) -> Box<dyn Payload>;
}

impl<T: Message> Payload for T {
    fn kind(&self) -> MessageKind {
        MessageKind::of::<T>()
    }
    fn header(&self) -> &Header {
        Message::header(self)
    }
    fn header_mut(&mut self) -> &mut Header {
        Message::header_mut(self)
    }
    fn encode_into(&self, out: &mut Vec<u8>) {
        codec::encode_into(self, out);
    }
    fn boxed(&self) -> Box<dyn Payload> {
        Box::new(*self)
    }
}

impl BusMessage {
    pub fn new<T: Message>(msg: T) -> Self {
        Self(Box::new(msg))
    }

    /// Decode `kind`'s JSON encoding.
    pub fn decode(kind: MessageKind, json: &[u8]) -> Result<Self, DecodeError> {
        kind.decode(json)
    }

    pub fn kind(&self) -> MessageKind {
        self.0.kind()
    }

    pub fn header(&self) -> &Header {
        self.0.header()
    }

    pub fn header_mut(&mut self) -> &mut Header {
        self.0.header_mut()
    }

    /// The message, if it is a `T`.
    pub fn get<T: Message>(&self) -> Option<&T> {
        let any: &dyn Any = self.0.as_ref();
        any.downcast_ref()
    }

    /// The message as JSON bytes (the MCAP `json` message encoding), into
    /// `out` (cleared first).
    pub fn encode_into(&self, out: &mut Vec<u8>) {
        self.0.encode_into(out);
    }

    pub(crate) fn payload(&self) -> &dyn Payload {
        self.0.as_ref()
    }
}

impl<T: Message> From<T> for BusMessage {
    fn from(msg: T) -> Self {
        Self::new(msg)
    }
}

impl Clone for BusMessage {
    fn clone(&self) -> Self {
        Self(self.0.boxed())
    }
}

impl fmt::Debug for BusMessage {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        self.0.fmt(f)
    }
}

/// A publisher of one kind, for messages of any kind (replay's outlets).
pub(crate) trait Republish {
    /// Send `msg` with `header`, if it is of this publisher's kind.
    fn republish(&self, msg: &BusMessage, header: Header) -> Result<bool, BusError>;
}

impl<T: Message> Republish for Outlet<T> {
    fn republish(&self, msg: &BusMessage, header: Header) -> Result<bool, BusError> {
        let Some(m) = msg.get::<T>() else {
            return Ok(false);
        };
        let mut m = *m;
        *m.header_mut() = header;
        self.send(&m)?;
        Ok(true)
    }
}

impl<T: Message> Drain for Inlet<T> {
    fn drain(&self, f: &mut dyn FnMut(BusMessage)) -> Result<(), BusError> {
        while let Some(m) = self.try_recv()? {
            f(BusMessage::new(m));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use teleopd_ipc_schemas::{HandState, JointTargets};

    #[test]
    fn kinds_compare_by_their_type_and_print_its_name() {
        assert_eq!(MessageKind::HandState, MessageKind::of::<HandState>());
        assert_ne!(MessageKind::HandState, MessageKind::JointTargets);
        assert!(MessageKind::HandState.is::<HandState>());
        assert_eq!(format!("{:?}", MessageKind::HandState), "HandState");
        assert_eq!(MessageKind::ALL.len(), 8);
        assert_eq!(
            MessageKind::from_bus_type_name("teleopd.JointTargets"),
            Some(MessageKind::JointTargets)
        );
        assert_eq!(MessageKind::from_bus_type_name("teleopd.Nothing"), None);
    }

    #[test]
    fn a_bus_message_is_its_value() {
        let mut t = JointTargets::zeroed();
        t.count = 3;
        t.header.sequence = 9;
        let m = BusMessage::new(t);
        assert_eq!(m.kind(), MessageKind::JointTargets);
        assert_eq!(m.header().sequence, 9);
        assert_eq!(m.get::<JointTargets>(), Some(&t));
        assert!(m.get::<HandState>().is_none());
        let c = m.clone();
        assert_eq!(c.get::<JointTargets>().unwrap().count, 3);
    }
}
