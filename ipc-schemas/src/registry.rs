//! The message registry: every message on the bus, listed once
//! ([`for_each_message!`]).
//!
//! A message is its `#[repr(C)]` struct, its field table ([`Fields`]) and
//! its line in the list. The rest follows from the list: the [`Message`]
//! impls, [`visit_messages`] (generic code over every message type: the
//! recorder's kinds, its dispatch, replay's outlets) and the layout table
//! the Python mirrors are checked against ([`crate::layouts`]). Code outside
//! this crate can carry its own message types (a plug-in's, a test's) the
//! same way: a struct, a field table and [`impl_message!`].

use crate::{Fields, Header};

/// A message type that travels on the bus: a field table with a
/// [`Header`] and a stable schema name.
pub trait Message: Fields + std::fmt::Debug + Default + Send + Sync {
    /// The MCAP schema name, which is also the iceoryx2 payload type name
    /// (`#[type_name(..)]` on the struct): `teleopd.<Type>`.
    const SCHEMA_NAME: &'static str;
    fn header(&self) -> &Header;
    fn header_mut(&mut self) -> &mut Header;
    /// An all-zero value (padding included): every message's `Default`.
    fn zeroed() -> Self {
        Self::default()
    }
}

/// `impl Message` for a struct whose first field is `header: Header`,
/// with its schema name (equal to its `#[type_name(..)]`):
/// `impl_message!(Ping, "teleopd_test.Ping")`.
#[macro_export]
macro_rules! impl_message {
    ($t:ty, $schema_name:expr) => {
        impl $crate::Message for $t {
            const SCHEMA_NAME: &'static str = $schema_name;
            fn header(&self) -> &$crate::Header {
                &self.header
            }
            fn header_mut(&mut self) -> &mut $crate::Header {
                &mut self.header
            }
        }
    };
}

/// The registry. Calls `$callback! { HandLandmarks, WristPose, ... }` with
/// every message type of this crate, in a fixed order, so other crates can
/// generate code from the one list (the recorder's `MessageKind` constants
/// do). Adding a message: its struct and field table in this crate, and
/// its name here.
#[macro_export]
macro_rules! for_each_message {
    ($callback:ident) => {
        $callback! {
            HandLandmarks,
            WristPose,
            JointTargets,
            HandCommand,
            HandState,
            StageStatus,
            HandImageLandmarks,
            JointPrediction,
        }
    };
}

/// Generic code run once per message type ([`visit_messages`]).
pub trait MessageVisitor {
    fn visit<T: Message>(&mut self);
}

macro_rules! registry {
    ($($t:ident),* $(,)?) => {
        $(impl_message!(crate::$t, concat!("teleopd.", stringify!($t)));)*

        /// Calls `v.visit::<T>()` for every registered message type, in
        /// registry order.
        pub fn visit_messages<V: MessageVisitor>(v: &mut V) {
            $(v.visit::<crate::$t>();)*
        }
    };
}

for_each_message!(registry);

#[cfg(test)]
mod tests {
    use super::*;

    struct Names(Vec<(&'static str, &'static str)>);

    impl MessageVisitor for Names {
        fn visit<T: Message>(&mut self) {
            self.0.push((T::NAME, T::SCHEMA_NAME));
        }
    }

    #[test]
    fn every_message_is_registered_once_with_its_schema_name() {
        let mut n = Names(Vec::new());
        visit_messages(&mut n);
        let names: Vec<&str> = n.0.iter().map(|(t, _)| *t).collect();
        assert_eq!(
            names,
            [
                "HandLandmarks",
                "WristPose",
                "JointTargets",
                "HandCommand",
                "HandState",
                "StageStatus",
                "HandImageLandmarks",
                "JointPrediction"
            ]
        );
        for (t, schema) in &n.0 {
            assert_eq!(*schema, format!("teleopd.{t}"));
        }
    }
}
