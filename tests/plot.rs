//! `teleopd plot`: (tests to come).
