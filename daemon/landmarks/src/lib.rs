//! teleopd-landmarks
