//! teleopd-retarget
