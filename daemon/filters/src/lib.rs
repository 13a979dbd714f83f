//! teleopd-filters
