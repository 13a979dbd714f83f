//! teleopd-hand-spec
